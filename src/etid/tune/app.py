"""The tuner's page: sliders, the seed's six panels, the §5 guide, RMSE, fit, save, reset.

:class:`TuneApp` is one page (one browser session, or one notebook cell). Every slider move
re-runs the exact simulator (:meth:`etid.tune._etid.Backend.simulate`) and replaces the
panels' data; the RMSE read-out follows. Built with Panel on Bokeh; the same object serves
in a browser (``etid tune``, :func:`serve`) and displays in Jupyter::

    import panel as pn
    pn.extension()
    from etid.tune import TuneApp
    app = TuneApp.open(trial="tube1_t4")
    app.view()          # the page, live in the notebook

Programmatic use (what the tests do): ``app.set_values(Psource=1.25e5)`` moves sliders as a
user would; ``app.run`` is the current simulation and ``app.panels.sim.data`` what the
panels draw.
"""

from __future__ import annotations

import dataclasses
import html
import json
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import panel as pn
from bokeh.models import CustomJSTickFormatter

from etid.tune import scales
from etid.tune._etid import (
    FIT_FULL,
    FIT_KINDS,
    FIT_LOCAL,
    FIT_POLISH,
    Backend,
    EtidError,
    Run,
    SliderSpec,
    default_save_path,
    open_backend,
)
from etid.tune.fitjob import ERROR, FINISHED, RUNNING, STOPPED, FitJob
from etid.tune.panels import CLIP_OVERLAYS_JS, HIGHLIGHT_COLOR, HIGHLIGHT_FILL, LAYOUT, SixPanels
from etid.tune.steps import DONE, SEED_INTRO, SKIPPED, STEPS, Guide, Step

SIDEBAR_WIDTH = 390
POLL_PERIOD_MS = 250
DATA_NUISANCE = ("flow_gain", "P_offset", "L_offset")
"""Nuisance parameters that re-map the data (t_start moves the simulation instead)."""
LOAD_LINE_PARAMETERS = ("Psource", "Rsource")

RMSE_ROWS = (
    ("pressure_kPa", "pressure", "kPa"),
    ("flow_Lmin", "flow", "L/min"),
    ("length_mm", "length", "mm"),
    ("speed_mm_s", "speed", "mm/s"),
)
_HIGHLIGHT_STYLE = {
    "background": HIGHLIGHT_FILL,
    "border-left": f"4px solid {HIGHLIGHT_COLOR}",
    "border-radius": "4px",
}
_PLAIN_STYLE = {
    "background": "transparent",
    "border-left": "4px solid transparent",
    "border-radius": "4px",
}
RMSE_CSS = """
table { border-collapse: collapse; font-size: 12px; }
td, th { padding: 1px 6px; text-align: right; }
th { color: #555; font-weight: 600; }
.tune-better { color: #1a7f37; } .tune-worse { color: #b42318; }
"""


class ClipOverlays(pn.custom.JSComponent):
    """An invisible component whose JavaScript clips the panels' live lines to their frames
    and spares a slider move's repaint BokehJS's re-measuring of the axes
    (:data:`etid.tune.panels.CLIP_OVERLAYS_JS`)."""

    _esm = CLIP_OVERLAYS_JS


class LiveSlider(pn.widgets.FloatSlider):
    """A slider whose every move reaches the server at once.

    Panel waits 50 ms after a widget change before processing it (to merge bursts); a live
    tuner wants each move now. Moves that arrive while one is processed are still merged.
    A move does not mark the page busy either: Panel's busy counter is for callbacks that
    keep the user waiting, and its bookkeeping lay between the page's message and the
    re-simulation (``benchmarks/probe_tune_timeline.py`` times that stretch).
    """

    _debounce = 0
    _busy__ignore: ClassVar[list[str]] = ["value", "value_throttled"]


def guided_steps(available: set[str]) -> tuple[Step, ...]:
    """Seed §5's steps, each keeping only the sliders this page has."""
    return tuple(
        dataclasses.replace(s, sliders=tuple(n for n in s.sliders if n in available)) for s in STEPS
    )


class TuneApp:
    """One tuning page for a backend (see the module docstring)."""

    def __init__(self, backend: Backend, *, auto_poll: bool = True) -> None:
        self.backend = backend
        self.auto_poll = auto_poll
        self.specs: dict[str, SliderSpec] = dict(backend.specs)
        self.values: dict[str, float] = dict(backend.start_values)
        self.start_run: Run = backend.simulate(self.values)
        self.run: Run = self.start_run
        self.guide = Guide(guided_steps(set(self.specs)))
        self.fit_job: FitJob | None = None
        self.last_update_ms = math.nan
        self.last_simulate_ms = math.nan
        self._bulk = False
        self._poller: Any = None
        self._view: pn.viewable.Viewable | None = None

        t_data = backend.data(self.values)["t_s"]
        self.panels = SixPanels(
            data=backend.data(self.values),
            start=self.start_run,
            P_atm=backend.P_atm,
            sensed=backend.sensed_compartment,
            two_compartments=backend.two_compartments,
            compartment_names=backend.compartment_names,
            trial_label=f"({backend.trial_id})",
            t_range=(min(0.0, float(t_data[0])) - 0.1, float(t_data[-1]) + 0.05),
        )
        self.panels.update_load_line(self.value("Psource"), self.value("Rsource"))
        self._build_widgets()
        self._update_guide()
        self._update_rmse()

    @classmethod
    def open(cls, **options: Any) -> TuneApp:
        """A page from ``etid tune``'s options (:func:`etid.tune._etid.open_backend`)."""
        return cls(open_backend(**options))

    def value(self, name: str) -> float:
        """A parameter's value on the page: its slider's, else the start set's (SI)."""
        return float(self.values[name]) if name in self.values else float(self.backend.base[name])

    # ---- widgets ----------------------------------------------------------------------------
    def _slider(self, spec: SliderSpec) -> pn.widgets.FloatSlider:
        a, b = scales.position_range(spec)
        s = LiveSlider(
            label=scales.title(spec),
            start=a,
            end=b,
            step=scales.position_step(spec),
            value=min(b, max(a, scales.to_position(spec, self.values[spec.name]))),
            format=CustomJSTickFormatter(code=scales.js_formatter(spec)),
            css_classes=["tune-slider", f"tune-slider-{spec.name}"],
            width=SIDEBAR_WIDTH - 30,
            margin=(2, 8),
        )
        s.param.watch(lambda event, name=spec.name: self._on_slider(name, event.new), "value")
        return s

    def _interval_bar(self, spec: SliderSpec) -> pn.pane.HTML | None:
        iv = self.backend.intervals.get(spec.name)
        if iv is None:
            return None
        value, lo, hi = iv
        a, b, v = (100 * scales.fraction(spec, x) for x in (lo, hi, value))
        text = (
            f"95 % interval [{_open(lo, spec)}, {_open(hi, spec)}], profile optimum "
            f"{scales.label(spec, value)}"
        )
        bar = (
            f'<div title="{html.escape(text)}" style="position:relative;height:7px;'
            f'margin:0 14px;background:#eeeeee;border-radius:3px">'
            f'<div style="position:absolute;left:{a:.2f}%;width:{max(b - a, 0.4):.2f}%;'
            f'top:0;bottom:0;background:#9ecae1;border-radius:3px"></div>'
            f'<div style="position:absolute;left:{v:.2f}%;width:2px;top:-2px;bottom:-2px;'
            f'background:#08519c"></div></div>'
            f'<div style="font-size:10px;color:#31597a;margin:1px 14px 0">'
            f"{html.escape(text)}</div>"
        )
        return pn.pane.HTML(
            bar,
            css_classes=["tune-interval", f"tune-interval-{spec.name}"],
            sizing_mode="stretch_width",
            margin=(0, 0, 4, 0),
        )

    def _build_widgets(self) -> None:
        self.sliders: dict[str, pn.widgets.FloatSlider] = {}
        self.slider_rows: dict[str, pn.Column] = {}
        for name, spec in self.specs.items():
            slider = self._slider(spec)
            self.sliders[name] = slider
            parts: list[Any] = [slider]
            bar = self._interval_bar(spec)
            if bar is not None:
                parts.append(bar)
            self.slider_rows[name] = pn.Column(
                *parts, sizing_mode="stretch_width", styles=dict(_PLAIN_STYLE), margin=(1, 0)
            )
        # fixed sizes: a new read-out or slider label must not re-lay out the page
        self.rmse_pane = pn.pane.HTML(
            "",
            css_classes=["tune-rmse"],
            margin=(0, 8),
            width=480,
            height=172,
            stylesheets=[RMSE_CSS],  # once: a <style> in the content would restyle the page
        )
        self.guide_pane = pn.pane.HTML("", css_classes=["tune-guide"], sizing_mode="stretch_width")
        self.step_list = pn.pane.HTML("", css_classes=["tune-steps"], sizing_mode="stretch_width")
        self.back_button = pn.widgets.Button(label="◀ Back", width=80)
        self.done_button = pn.widgets.Button(label="Done ▶", color="primary", width=90)
        self.skip_button = pn.widgets.Button(label="Skip", width=70)
        self.restart_button = pn.widgets.Button(label="Start over", width=95)
        self.back_button.on_click(lambda _: self._guide_action(self.guide.back))
        self.done_button.on_click(lambda _: self._guide_action(self.guide.done))
        self.skip_button.on_click(lambda _: self._guide_action(self.guide.skip))
        self.restart_button.on_click(lambda _: self._guide_action(self.guide.restart))

        self.fit_kind = pn.widgets.RadioButtonGroup(
            options={"polish": FIT_POLISH, "quick fit": FIT_LOCAL, "full etid fit": FIT_FULL},
            value=FIT_POLISH,
            width=280,
        )
        self.fit_button = pn.widgets.Button(
            label="Fit from here", color="success", width=120, css_classes=["tune-fit"]
        )
        self.stop_button = pn.widgets.Button(label="Stop fit", disabled=True, width=80)
        self.fit_progress = pn.indicators.Progress(
            value=0, max=100, visible=False, width=230, height=14, bar_color="success"
        )
        self.fit_log = pn.pane.HTML("", css_classes=["tune-fit-log"], sizing_mode="stretch_width")
        self.save_path = pn.widgets.TextInput(
            value=str(default_save_path(self.backend.trial_id)), width=290, margin=(5, 5)
        )
        self.save_button = pn.widgets.Button(label="Save", width=70, css_classes=["tune-save"])
        self.reset_button = pn.widgets.Button(label="Reset", width=70, css_classes=["tune-reset"])
        self.offsets_button = pn.widgets.Button(label="Best offsets & gain", width=150)
        self.status = pn.pane.HTML("", css_classes=["tune-status"], sizing_mode="stretch_width")
        self.fit_kind.param.watch(lambda _: self._describe_fit(), "value")
        self._describe_fit()
        self.fit_button.on_click(lambda _: self.start_fit(self.fit_kind.value))
        self.stop_button.on_click(lambda _: self.stop_fit())
        self.save_button.on_click(lambda _: self.save(self.save_path.value))
        self.reset_button.on_click(lambda _: self.reset())
        self.offsets_button.on_click(lambda _: self.best_offsets())

    # ---- values -----------------------------------------------------------------------------
    def _on_slider(self, name: str, position: float) -> None:
        if self._bulk:
            return
        self.values[name] = scales.from_position(self.specs[name], position)
        self.refresh({name})

    def set_values(self, values: Mapping[str, float] | None = None, **kw: float) -> None:
        """Move sliders to values (SI) and redraw once, as a user moving them would."""
        new = {**(values or {}), **kw}
        for name in new:
            if name not in self.specs:
                raise EtidError(
                    f"parameter {name!r}: no slider (expected one of {list(self.specs)})"
                )
        self._bulk = True
        try:
            for name, value in new.items():
                value = float(value)
                self._ensure_in_range(name, value)
                self.values[name] = value
                self.sliders[name].value = scales.to_position(self.specs[name], value)
        finally:
            self._bulk = False
        self.refresh(set(new))

    def _ensure_in_range(self, name: str, value: float) -> None:
        """Widen a slider whose range does not hold a value (a fit's result, a reset)."""
        spec = self.specs[name]
        if spec.lo <= value <= spec.hi:
            return
        lo, hi = min(spec.lo, value), max(spec.hi, value)
        if spec.log and lo <= 0:
            return
        spec = dataclasses.replace(spec, lo=lo, hi=hi, widened=True)
        self.specs[name] = spec
        a, b = scales.position_range(spec)
        s = self.sliders[name]
        s.param.update(start=a, end=b, step=scales.position_step(spec), label=scales.title(spec))

    def refresh(self, changed: set[str] | frozenset[str] = frozenset()) -> None:
        """Re-simulate with the current values and redraw what depends on them: one message
        to the browser (the panels' data, the load line and the read-out together)."""
        with pn.io.hold():
            self._refresh(changed)

    def _refresh(self, changed: set[str] | frozenset[str]) -> None:
        t0 = time.perf_counter()
        run = self.backend.simulate(self.values)
        t1 = time.perf_counter()
        self.run = run
        data_moved = bool(set(changed) & set(DATA_NUISANCE))
        if data_moved:
            self.panels.update_data(self.backend.data(self.values))
        self.panels.update_run(run)
        if data_moved or set(changed) & set(LOAD_LINE_PARAMETERS):
            self.panels.update_load_line(self.value("Psource"), self.value("Rsource"))
        self.last_simulate_ms = 1e3 * (t1 - t0)
        self._update_rmse()
        self.last_update_ms = 1e3 * (time.perf_counter() - t0)

    def reset(self) -> None:
        """Every slider back to the start."""
        self.set_values(self.backend.start_values)
        self._say(f"reset to the start ({html.escape(self.backend.start_label)})")

    def best_offsets(self) -> None:
        """Flow gain and pressure and length offsets in closed form for the current values."""
        self.set_values(self.backend.best_offsets(self.values))
        self._say("flow gain and offsets set to their best values for these parameters")

    def save(self, path: str | Path) -> Path | None:
        """Write the values as an etid parameter file (``--params``); None on bad input."""
        try:
            out = self.backend.write_parameter_file(path, self.values)
        except (EtidError, OSError) as exc:
            self._say(f"not saved: {html.escape(str(exc))}", error=True)
            return None
        self._say(
            f"wrote {html.escape(str(out))} — load it with <code>etid tune --trial "
            f"{html.escape(self.backend.trial_id)} --params {html.escape(str(out))}</code>"
        )
        return out

    def _say(self, text: str, error: bool = False) -> None:
        color = "#b42318" if error else "#333"
        self.status.object = f'<div style="font-size:12px;color:{color}">{text}</div>'

    # ---- read-outs --------------------------------------------------------------------------
    def rmse_table(self) -> dict[str, tuple[float, float]]:
        """``{signal: (now, start)}`` of the RMSE read-out, plus ``cost``."""
        out = {k: (self.run.rmse[k], self.start_run.rmse[k]) for k, _, _ in RMSE_ROWS}
        out["cost"] = (self.run.cost, self.start_run.cost)
        return out

    def _update_rmse(self) -> None:
        rows = []
        table = self.rmse_table()
        labels = [(k, lbl, unit) for k, lbl, unit in RMSE_ROWS] + [("cost", "weighted cost", "")]
        for key, lbl, unit in labels:
            now, start = table[key]
            cls = ""
            if math.isfinite(now) and math.isfinite(start) and start > 0:
                if now < start * 0.999:
                    cls = "tune-better"
                elif now > start * 1.001:
                    cls = "tune-worse"
            rows.append(
                f'<tr><th style="text-align:left">{lbl}</th>'
                f'<td class="{cls}" data-signal="{key}">{_num(now)}</td>'
                f"<td>{_num(start)}</td><td style='text-align:left'>{unit}</td></tr>"
            )
        gain = self.backend.author_flow_gain
        flow_note = f" flow on the true scale (logged ÷ {gain:g})" if gain != 1 else ""
        timing = (
            f"exact simulator {self.last_simulate_ms:.1f} ms, update {self.last_update_ms:.1f} ms"
            if math.isfinite(self.last_update_ms)
            else ""
        )
        self.rmse_pane.object = (
            '<div style="font-size:12px;font-weight:600">RMSE against the data '
            '<span style="font-weight:400;color:#555">(as etid fit scores it)</span></div>'
            "<table><tr><th></th><th>now</th><th>start</th><th></th></tr>"
            + "".join(rows)
            + "</table>"
            f'<div style="font-size:10px;color:#666">exact simulator on the trial\'s samples, '
            f"0–{self.backend.problem.t[-1]:.1f} s;{flow_note}. {timing}</div>"
        )

    # ---- the §5 guide -----------------------------------------------------------------------
    def _guide_action(self, action: Callable[[], Guide]) -> None:
        action()
        self._update_guide()

    def _update_guide(self) -> None:
        g = self.guide
        step = g.current
        if step is None:
            body = (
                "<b>All five steps visited.</b> Go back and repeat the procedure "
                "(<i>Start over</i>), or let <i>Fit from here</i> refine your values."
            )
        else:
            names = ", ".join(f"<code>{n}</code>" for n in step.sliders) or "any"
            body = (
                f'<div style="font-size:13px;font-weight:600">Step {step.number} of '
                f"{len(g.steps)}: {html.escape(step.title)}</div>"
                f'<div style="font-size:12px;margin-top:3px"><b>Data Focus:</b> '
                f"{html.escape(step.focus)}</div>"
                f'<div style="font-size:12px;margin-top:3px"><b>Procedure:</b> '
                f"{html.escape(step.procedure)}</div>"
                f'<div style="font-size:11px;margin-top:3px;color:#555">sliders: {names}</div>'
            )
        self.guide_pane.object = (
            f'<div style="font-size:10px;color:#777">Seed §5: "{html.escape(SEED_INTRO)}"</div>'
            + body
        )
        marks = {DONE: "✓", SKIPPED: "–"}
        items = []
        for i, (s, st) in enumerate(zip(g.steps, g.status, strict=True)):
            mark = marks.get(st, "·")
            weight = "font-weight:600;" if i == g.index else ""
            items.append(
                f'<span style="{weight}margin-right:8px" data-status="{st}">'
                f"{mark} {s.number}</span>"
            )
        self.step_list.object = f'<div style="font-size:11px;color:#444">{"".join(items)}</div>'
        self.back_button.disabled = g.index == 0
        self.done_button.disabled = g.finished
        self.skip_button.disabled = g.finished
        self.panels.highlight(g.panel)
        focus = set(g.sliders)
        for name, row in self.slider_rows.items():
            row.styles = dict(_HIGHLIGHT_STYLE if name in focus else _PLAIN_STYLE)

    # ---- fits -------------------------------------------------------------------------------
    def start_fit(self, kind: str = FIT_POLISH) -> FitJob | None:
        """Start etid's fit from the current values in a worker process."""
        if self.fit_job is not None and self.fit_job.state == RUNNING:
            return self.fit_job
        try:
            spec = self.backend.fit_job(self.values, kind)
        except EtidError as exc:
            self._say(f"fit not started: {html.escape(str(exc))}", error=True)
            return None
        self.fit_job = FitJob(spec)
        self.fit_button.disabled = True
        self.stop_button.disabled = False
        self.fit_progress.visible = True
        self.fit_progress.value = 2
        self.fit_log.object = _fit_log(self.fit_job, FIT_KINDS[kind])
        if self.auto_poll:
            self._poller = pn.state.add_periodic_callback(self.poll_fit, period=POLL_PERIOD_MS)
        return self.fit_job

    def _describe_fit(self) -> None:
        if self.fit_job is None or self.fit_job.state != RUNNING:
            text = html.escape(FIT_KINDS[self.fit_kind.value])
            self.fit_log.object = f'<div style="font-size:11px;color:#555">{text}</div>'

    def end(self) -> None:
        """The page is gone: end its fit's worker, if any (nothing is redrawn)."""
        if self._poller is not None:
            self._poller.stop()
            self._poller = None
        if self.fit_job is not None:
            self.fit_job.stop()

    def stop_fit(self) -> None:
        if self.fit_job is not None:
            self.fit_job.stop()
            self.poll_fit()

    def poll_fit(self) -> str | None:
        """Collect the fit's progress; on its end, move the sliders to its result."""
        job = self.fit_job
        if job is None:
            return None
        state = job.poll()
        self.fit_progress.value = int(100 * job.fraction)
        self.fit_log.object = _fit_log(job, FIT_KINDS[job.spec.kind])
        if state == RUNNING:
            return state
        if self._poller is not None:
            self._poller.stop()
            self._poller = None
        self.fit_button.disabled = False
        self.stop_button.disabled = True
        self.fit_progress.visible = False
        if state == FINISHED and job.result is not None:
            self.set_values({k: v for k, v in job.result["values"].items() if k in self.specs})
            r = job.result["rmse"]
            self._say(
                f"fit finished in {job.elapsed_s:.1f} s: sliders moved to its result (RMSE "
                f"{r['pressure_kPa']:.2f} kPa, {r['flow_Lmin']:.2f} L/min, "
                f"{r['length_mm']:.1f} mm). <i>Reset</i> returns to the start."
            )
        elif state == ERROR:
            self._say(f"fit failed: {html.escape(job.error or '')}", error=True)
        elif state == STOPPED:
            self._say("fit stopped; the sliders are as they were")
        return state

    # ---- layout -----------------------------------------------------------------------------
    def view(self) -> pn.viewable.Viewable:
        """The page (a Panel layout; display it in Jupyter or serve it)."""
        if self._view is not None:
            return self._view
        b = self.backend
        header = pn.pane.HTML(
            f'<div style="font-size:18px;font-weight:600">etid tune — {html.escape(b.trial_id)}'
            f"</div><div style='font-size:11px;color:#555'>{html.escape(b.describe())}</div>",
            sizing_mode="stretch_width",
        )
        free = [self.slider_rows[n] for n in b.free]
        nuisance = [self.slider_rows[n] for n in b.nuisance]
        bounds = "Table 1 ranges" if b.bounds_kind == "table" else "wide ranges"
        iv_note = (
            f"<div style='font-size:10px;color:#31597a'>blue bars: 95 % intervals from "
            f"{html.escape(Path(b.intervals_source).name)}</div>"
            if b.intervals
            else ""
        )
        sidebar = pn.Column(
            header,
            pn.pane.HTML(
                f"<b>Free parameters</b> <span style='color:#666;font-size:11px'>({bounds})"
                f"</span>{iv_note}",
                margin=(8, 10, 0, 10),
            ),
            *free,
            pn.pane.HTML(
                "<b>Nuisance</b> <span style='color:#666;font-size:11px'>(sensors, per trial)"
                "</span>",
                margin=(8, 10, 0, 10),
            ),
            *nuisance,
            pn.Row(self.offsets_button),
            width=SIDEBAR_WIDTH,
        )
        guide = pn.Column(
            self.guide_pane,
            pn.Row(self.back_button, self.done_button, self.skip_button, self.restart_button),
            self.step_list,
            width=500,
            styles={"border": "1px solid #ddd", "border-radius": "6px", "padding": "4px"},
        )
        actions = pn.Column(
            self.rmse_pane,
            pn.Row(self.fit_button, self.fit_kind, self.stop_button),
            self.fit_progress,
            self.fit_log,
            pn.Row(self.save_path, self.save_button, self.reset_button),
            self.status,
            width=500,
        )
        grid = pn.Column(
            *[
                pn.Row(*[pn.pane.Bokeh(self.panels.figures[k]) for k in row], margin=0)
                for row in LAYOUT
            ],
            margin=0,
        )
        key = pn.pane.HTML(self.panels.key, width=1000, margin=(4, 10, 0, 10))
        clip = ClipOverlays(width=0, height=0, margin=0)
        self._view = pn.Row(sidebar, pn.Column(pn.Row(guide, actions), key, grid, clip))
        return self._view

    def _repr_mimebundle_(self, include: Any = None, exclude: Any = None) -> Any:
        return self.view()._repr_mimebundle_(include, exclude)


def _num(x: float) -> str:
    if not math.isfinite(x):
        return "—"
    return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"


def _open(x: float, spec: SliderSpec) -> str:
    if math.isinf(x):
        return "open"
    return scales.label(spec, x)


def _fit_log(job: FitJob, what: str) -> str:
    tail = "".join(f"<div>{html.escape(line)}</div>" for line in job.lines[-3:])
    state = {RUNNING: "running", FINISHED: "finished", ERROR: "failed", STOPPED: "stopped"}
    return (
        f'<div style="font-size:11px;color:#333"><b>{state[job.state]}</b> '
        f"({job.elapsed_s:.1f} s): {html.escape(what)}</div>"
        f'<div style="font-size:10px;color:#555;font-family:monospace">{tail}</div>'
    )


def _panel_ws_handler(handler: type | None) -> type:
    """The WebSocket handler class to patch: the one given, else Panel's ``WSHandler``."""
    if handler is not None:
        return handler
    from panel.io import server as panel_server

    return panel_server.WSHandler


def websocket_without_delay(handler: type | None = None) -> type:
    """Send the page's small WebSocket messages at once (``TCP_NODELAY``); returns the
    handler class (default: Panel's ``WSHandler``), whose ``open`` it wraps once.

    Bokeh sends a change as several small WebSocket frames (header, metadata, content, and a
    pair per binary buffer). With Nagle's algorithm on, the socket holds later frames until
    the browser acknowledges the first, and the browser delays its acknowledgement: Tornado's
    documentation names this interaction and its fix, ``set_nodelay(True)`` once the
    connection is open. Panel's handler does not call it; with it, the median round trip of
    a slider move fell from 80 to 64 ms (``benchmarks/bench_tune.py`` with and without
    ``--no-nodelay``, back to back)."""
    handler = _panel_ws_handler(handler)
    if getattr(handler, "_etid_nodelay", False):
        return handler
    opened = handler.open

    def open_without_delay(self: Any, *args: Any, **kwargs: Any) -> Any:
        self.set_nodelay(True)
        return opened(self, *args, **kwargs)

    handler.open = open_without_delay
    handler._etid_nodelay = True
    return handler


def websocket_whole_messages(handler: type | None = None) -> type:
    """Write each server message's frames in one step, holding the connection's write lock
    only while they are queued; returns the handler class (default: Panel's ``WSHandler``),
    whose ``send_message`` it replaces once.

    Bokeh's own ``send_message`` awaits each frame's write while holding the write lock: the
    acknowledgement of the page's slider message then keeps the lock across the event loop's
    turns in which the slider's callback re-simulates, and Panel, finding the lock taken
    when it sends the new panels, retries 10 ms later (``panel.io.document._dispatch_msgs``).
    Queued at once (as Panel's own dispatch queues its frames; Tornado's stream keeps their
    order), the lock is free again before any other callback runs. With it, a move's last
    frame left the server 22 ms after the move instead of 31 ms
    (``benchmarks/probe_tune_timeline.py``)."""
    handler = _panel_ws_handler(handler)
    if getattr(handler, "_etid_whole_messages", False):
        return handler
    from tornado.websocket import WebSocketClosedError, WebSocketHandler

    async def send_message(self: Any, message: Any) -> None:
        try:
            with await self.write_lock.acquire():
                frames = [message.header_json, message.metadata_json, message.content_json]
                writes = [WebSocketHandler.write_message(self, f) for f in frames]
                for buffer in message._buffers:
                    writes.append(WebSocketHandler.write_message(self, json.dumps(buffer.ref)))
                    writes.append(
                        WebSocketHandler.write_message(self, buffer.to_bytes(), binary=True)
                    )
            for write in writes:
                await write
        except WebSocketClosedError:
            pass  # the page went away; its session's end is handled by on_close

    handler.send_message = send_message
    handler._etid_whole_messages = True
    return handler


def serve(
    backend: Backend,
    *,
    port: int = 5006,
    show: bool = True,
    threaded: bool = False,
    nodelay: bool = True,
    whole_messages: bool = True,
) -> Any:
    """Serve the page on 127.0.0.1:port, one :class:`TuneApp` per browser session.

    With ``threaded=True`` returns the server thread (``.stop()`` ends it); otherwise blocks.
    ``nodelay=False`` leaves the WebSocket as Panel opens it (:func:`websocket_without_delay`;
    for the latency benchmark's comparison, in a process that has not served with it);
    ``whole_messages=False`` leaves Bokeh's frame-by-frame sending
    (:func:`websocket_whole_messages`), the same way.
    """
    pn.extension()
    if nodelay:
        websocket_without_delay()
    if whole_messages:
        websocket_whole_messages()

    def page() -> pn.viewable.Viewable:
        app = TuneApp(backend)
        # a closed tab ends its fit's worker too
        pn.state.on_session_destroyed(lambda _context: app.end())
        return app.view()

    return pn.serve(
        page,
        port=port,
        address="127.0.0.1",
        websocket_origin=[f"127.0.0.1:{port}", f"localhost:{port}"],
        show=show,
        title=f"etid tune — {backend.trial_id}",
        threaded=threaded,
        start=True,
        verbose=False,
    )


__all__ = [
    "ClipOverlays",
    "LiveSlider",
    "TuneApp",
    "guided_steps",
    "serve",
    "websocket_whole_messages",
    "websocket_without_delay",
]
