"""The seed's six panels as live Bokeh figures, fed by three data sources.

The layout and content follow ``etid plot`` (the seed's figures 1, 3, 4 and 6):

==============  ==============================================================================
panel           content
==============  ==============================================================================
phase           pressure [kPa gauge] against source flow [L/min]; the source load line
                P = (Psource − Patm) − Rsource·f
flow            source flow [L/min] against time; data ÷ flow gain
pressure        sensed pressure [kPa gauge], the other compartment, the switching thresholds
                P_breakaway (green dashed) and P_stuck (red dashed); data − P_offset
length          everted length [mm] and crumple L_c; data: reel length − L_offset
volumes         V_et, V_C2, V_C1 [L] and the combined mode (right axis)
velocity        growth velocity [mm/s]; data: the reel encoder's
==============  ==============================================================================

The key to the lines is one HTML strip above the grid (:func:`key_html`), not a legend in
each figure: BokehJS re-positions every legend in the page on each repaint, and that slowed
the browser's redraw markedly (benchmarks/bench_tune.py). Time axes show data time (model
time + t_start). :class:`SixPanels` owns the sources:
``sim`` (the current run; every slider move replaces its data), ``start`` (the run at the
start values, faint), ``data`` (the trial mapped by the nuisance values) and ``load_line``.
"""

from __future__ import annotations

import html
from collections.abc import Mapping

import numpy as np
from bokeh.models import ColumnDataSource, FixedTicker, LinearAxis, Range1d
from bokeh.plotting import figure

from etid.tune._etid import FLOW_LPM_PER_M3_S, MODE_LABELS, Run
from etid.tune.steps import (
    PANEL_FLOW,
    PANEL_LENGTH,
    PANEL_PHASE,
    PANEL_PRESSURE,
    PANEL_VELOCITY,
    PANEL_VOLUMES,
    PANELS,
)

SIM_COLOR = "#1f77b4"
START_COLOR = "#ff9f40"
DATA_COLOR = "#262626"
OTHER_COMPARTMENT_COLOR = "#17becf"
BREAKAWAY_COLOR = "#2ca02c"
STUCK_COLOR = "#d62728"
LOAD_LINE_COLOR = "#737373"
MODE_COLOR = "#d62728"
CRUMPLE_COLOR = "#7f7f7f"
HIGHLIGHT_COLOR = "#e69f00"
HIGHLIGHT_FILL = "#fff4dc"
START_STYLE = {"line_color": START_COLOR, "line_width": 1.0, "line_dash": [6, 3], "line_alpha": 0.9}
LOAD_LINE_STYLE = {"line_color": LOAD_LINE_COLOR, "line_dash": "dashed", "line_width": 1.4}
OTHER_COMPARTMENT_STYLE = {"line_color": OTHER_COMPARTMENT_COLOR, "line_width": 0.8}
BREAKAWAY_STYLE = {"line_color": BREAKAWAY_COLOR, "line_dash": "dashed", "line_width": 1.2}
STUCK_STYLE = {"line_color": STUCK_COLOR, "line_dash": "dashed", "line_width": 1.2}
CRUMPLE_STYLE = {"line_color": CRUMPLE_COLOR, "line_dash": "dotted", "line_width": 1.2}
MODE_STYLE = {"line_color": MODE_COLOR, "line_width": 1.0, "line_alpha": 0.8}
LIVE = "overlay"
"""Bokeh level of everything a slider move redraws (the simulation, the load line): BokehJS
then repaints only its overlay layer, and the axes, grids, data and start lines stay as
drawn (a third less time per redraw, benchmarks/bench_tune.py). BokehJS does not clip
overlay glyphs to the plot frame by itself: :data:`CLIP_OVERLAYS_JS` makes it."""

CLIP_OVERLAYS_JS = """
export function render({ model }) {
  // Clip glyphs drawn on Bokeh's overlay layer to the plot frame, as glyph-level ones are
  // (etid.tune.panels.LIVE), then repaint the tuner's panels once.
  try {
    const { GlyphRendererView } = Bokeh.require("models/renderers/glyph_renderer")
    const proto = GlyphRendererView.prototype
    if (!Object.prototype.hasOwnProperty.call(proto, "needs_clip")) {
      Object.defineProperty(proto, "needs_clip", { get() { return true }, configurable: true })
    }
    // A repaint of overlay glyphs only (a slider move: new simulation data, same ranges)
    // cannot change the size of the axes: skip BokehJS's check of every side panel's size,
    // which measures every tick label and reads computed styles (most of the page's script
    // time per move, benchmarks/bench_tune.py).
    const { PlotView } = Bokeh.require("models/plots/plot_canvas")
    const { DataRange1d } = Bokeh.require("models/ranges/data_range1d")
    const plot = PlotView.prototype
    if (!plot._etid_repaint) {
      const repaint = plot.repaint
      plot._etid_repaint = repaint
      plot.repaint = function () {
        const painters = this._invalidated_painters
        const name = this.model.name
        if (typeof name === "string" && name.startsWith("tune-panel-") && !this._needs_layout &&
            !this._invalidate_all && painters.size > 0 &&
            [...painters].every((view) => view.model.level === "overlay")) {
          // the same goes for data ranges when the plot has none (the tuner's are Range1d)
          const { x_ranges, y_ranges } = this.frame
          if (![...x_ranges.values(), ...y_ranges.values()].some((r) => r instanceof DataRange1d)) {
            this._range_manager.invalidate_dataranges = false
          }
          this.paint()
        } else {
          repaint.call(this)
        }
      }
    }
    const collect = (view, found) => {
      if (view == null) { return }
      const name = view.model != null ? view.model.name : null
      if (typeof name === "string" && name.startsWith("tune-panel-")) { found.push(view) }
      for (const child of view.child_views ?? []) { collect(child, found) }
    }
    // the panels may be built after this component: repaint them once all six are there
    let tries = 0
    const timer = setInterval(() => {
      const found = []
      for (const root of Bokeh.index) { collect(root, found) }
      if (found.length >= 6 || ++tries > 150) {
        clearInterval(timer)
        for (const view of found) { view.request_paint() }
      }
    }, 200)
  } catch (error) {
    console.warn("etid tune: overlay glyphs not clipped to their frames", error)
  }
  return document.createElement("span")
}
"""
"""A Panel ``JSComponent`` body (see :mod:`etid.tune.app`) that patches BokehJS so that
renderers of every level are clipped to their frame (glyph renderers at the ``glyph``
level already are: nothing changes for them), and so that a tuner panel whose repaint is of
overlay glyphs only (a slider move: new data, same ranges) skips BokehJS's checks of every
axis's size (it measures every tick label and reads computed styles) and of data ranges the
panels do not have: those checks were two thirds of the page's script time per move
(benchmarks/bench_tune.py). Any other repaint (pan, zoom, new ranges, a layout) runs them
as before."""
PANEL_WIDTH = 500
PANEL_HEIGHT = 285
TOOLS = "pan,wheel_zoom,box_zoom,reset,save"

TITLES = {
    PANEL_PHASE: "pressure–flow phase plot, source load line",
    PANEL_FLOW: "source flow",
    PANEL_PRESSURE: "sensed pressure and switching thresholds",
    PANEL_LENGTH: "everted length and crumple",
    PANEL_VOLUMES: "volumes (left) and mode (right, red steps)",
    PANEL_VELOCITY: "growth velocity",
}
LAYOUT = (
    (PANEL_PHASE, PANEL_FLOW),
    (PANEL_PRESSURE, PANEL_LENGTH),
    (PANEL_VOLUMES, PANEL_VELOCITY),
)
"""Rows of the 3 × 2 grid, as ``etid plot`` and the seed's figures."""

_KPA = 1e-3
_MM = 1e3
_LITRE = 1e3
SIM_KEYS = (
    "t",
    "P",
    "P_other",
    "P_ba",
    "P_st",
    "flow",
    "L",
    "Lc",
    "v",
    "V_et",
    "V_C1",
    "V_C2",
    "mode",
)
DATA_KEYS = ("t", "P", "flow", "L", "v")


def _clean(a: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """Infinite values as NaN (a gap in the line)."""
    a = np.asarray(a, dtype=dtype)
    return np.where(np.isfinite(a), a, dtype(np.nan))


def sim_columns(run: Run, P_atm: float, sensed: str, two_compartments: bool) -> dict:
    """A run's columns in display units (kPa gauge, L/min, mm, mm/s, L), data time [s], as
    float32: ample for the screen, and half the bytes to send and decode on every move."""
    c = run.columns
    other = "P_C1" if sensed == "P_C2" else "P_C2"
    empty = np.full(len(run.t_s), np.nan)
    columns = {
        "t": run.t_s,
        "P": (c["P_sensor"] - P_atm) * _KPA,
        "P_other": (c[other] - P_atm) * _KPA if two_compartments else empty,
        "P_ba": (c["P_breakaway"] - P_atm) * _KPA,
        "P_st": (c["P_stuck"] - P_atm) * _KPA,
        "flow": c["f_source"] * FLOW_LPM_PER_M3_S,
        "L": c["L"] * _MM,
        "Lc": c["Lc"] * _MM,
        "v": c["L_dot"] * _MM,
        "V_et": c["V_et"] * _LITRE,
        "V_C1": c["V_C1"] * _LITRE,
        "V_C2": c["V_C2"] * _LITRE if two_compartments else empty,
        "mode": c["mode"],
    }
    return {k: _clean(v, np.float32) for k, v in columns.items()}


def data_columns(data: Mapping[str, np.ndarray]) -> dict:
    """The trial's samples (model units, see :meth:`Backend.data`) in display units."""
    return {
        "t": _clean(data["t_s"]),
        "P": _clean(data["P_gauge"] * _KPA),
        "flow": _clean(data["f_source"] * FLOW_LPM_PER_M3_S),
        "L": _clean(data["L"] * _MM),
        "v": _clean(data["L_dot"] * _MM),
    }


def load_line(x_lpm: tuple[float, float], Psource: float, Rsource: float, P_atm: float) -> dict:
    """The source load line (seed eq. 14) between two flows [L/min]: P = Ps − Patm − Rs·f."""
    x = np.asarray(x_lpm, dtype=float)
    y = ((Psource - P_atm) - Rsource * x / FLOW_LPM_PER_M3_S) * _KPA
    return {"x": x, "y": y}


def _span(*arrays: np.ndarray, pad: float = 0.06, zero: bool = False) -> tuple[float, float]:
    vals = np.concatenate([np.asarray(a, float).ravel() for a in arrays])
    vals = vals[np.isfinite(vals)]
    if zero:
        vals = np.append(vals, 0.0)
    if len(vals) == 0:
        return 0.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    if hi - lo <= 0:
        lo, hi = lo - 0.5, hi + 0.5
    d = pad * (hi - lo)
    return lo - d, hi + d


class SixPanels:
    """The six figures and their sources; ``update_*`` replace the sources' data."""

    def __init__(
        self,
        *,
        data: Mapping[str, np.ndarray],
        start: Run,
        P_atm: float,
        sensed: str,
        two_compartments: bool,
        compartment_names: Mapping[str, str],
        trial_label: str,
        t_range: tuple[float, float],
    ) -> None:
        self.P_atm = P_atm
        self.sensed = sensed
        self.two = two_compartments
        self.sim = ColumnDataSource(
            sim_columns(start, P_atm, sensed, two_compartments), name="tune-sim"
        )
        self.start = ColumnDataSource(
            sim_columns(start, P_atm, sensed, two_compartments), name="tune-start"
        )
        self.data = ColumnDataSource(data_columns(data), name="tune-data")
        self.load_line = ColumnDataSource({"x": [0.0, 1.0], "y": [np.nan, np.nan]})
        self.time_range = Range1d(*t_range)
        self.figures: dict[str, figure] = {}
        self._build(trial_label, compartment_names)
        self.key = key_html(trial_label, compartment_names, two_compartments, sensed)
        self.highlighted: str | None = None
        self.fit_ranges()

    # ---- construction -------------------------------------------------------------------------
    def _figure(self, key: str, x_label: str, y_label: str, *, time: bool = True) -> figure:
        kw = {"x_range": self.time_range} if time else {}
        f = figure(
            width=PANEL_WIDTH,
            height=PANEL_HEIGHT,
            title=TITLES[key],
            tools=TOOLS,
            toolbar_location="right",
            x_axis_label=x_label,
            y_axis_label=y_label,
            name=f"tune-panel-{key}",
            css_classes=[f"tune-panel-{key}"],
            output_backend="canvas",
            **kw,
        )
        f.title.text_font_size = "10pt"
        f.toolbar.autohide = True
        f.y_range = Range1d(0.0, 1.0)
        if not time:
            f.x_range = Range1d(0.0, 1.0)
        f.outline_line_width = 1
        f.min_border_right = 10
        self.figures[key] = f
        return f

    def _build(self, trial_label: str, cnames: Mapping[str, str]) -> None:
        t_label = "data time [s]"
        sim, start, data = self.sim, self.start, self.data
        data_kw = {"line_color": DATA_COLOR, "line_width": 1.1, "line_alpha": 0.85}
        sim_kw = {"line_color": SIM_COLOR, "line_width": 1.6}
        start_kw = {**START_STYLE}

        f = self._figure(PANEL_PHASE, "source flow [L/min]", "pressure [kPa gauge]", time=False)
        f.line("flow", "P", source=data, **data_kw)
        f.line("flow", "P", source=start, **start_kw)
        f.line("flow", "P", source=sim, **sim_kw, level=LIVE)
        f.line("x", "y", source=self.load_line, level=LIVE, **LOAD_LINE_STYLE)

        f = self._figure(PANEL_FLOW, t_label, "source flow [L/min] (data ÷ flow gain)")
        f.line("t", "flow", source=data, **data_kw)
        f.line("t", "flow", source=start, **start_kw)
        f.line("t", "flow", source=sim, **sim_kw, level=LIVE)

        f = self._figure(PANEL_PRESSURE, t_label, "pressure [kPa gauge] (data − P_offset)")
        f.line("t", "P", source=data, **data_kw)
        f.line("t", "P", source=start, **start_kw)
        if self.two:
            f.line("t", "P_other", source=sim, **OTHER_COMPARTMENT_STYLE, level=LIVE)
        f.line("t", "P", source=sim, **sim_kw, level=LIVE)
        f.line("t", "P_ba", source=sim, **BREAKAWAY_STYLE, level=LIVE)
        f.line("t", "P_st", source=sim, **STUCK_STYLE, level=LIVE)

        f = self._figure(PANEL_LENGTH, t_label, "length [mm] (data − L_offset)")
        f.line("t", "L", source=data, **data_kw)
        f.line("t", "L", source=start, **start_kw)
        f.line("t", "L", source=sim, **sim_kw, level=LIVE)
        f.line("t", "Lc", source=sim, **CRUMPLE_STYLE, level=LIVE)

        f = self._figure(PANEL_VOLUMES, t_label, "volume [L]")
        f.extra_y_ranges = {"mode": Range1d(-0.4, 4.6)}
        mode_axis = LinearAxis(y_range_name="mode", axis_label="mode")
        mode_axis.ticker = FixedTicker(ticks=list(MODE_LABELS))
        mode_axis.major_label_overrides = {k: v for k, v in MODE_LABELS.items()}
        mode_axis.major_label_text_font_size = "7pt"
        f.add_layout(mode_axis, "right")
        f.line("t", "V_et", source=sim, **sim_kw, level=LIVE)
        if self.two:
            f.line("t", "V_C2", source=sim, line_dash="dashed", **sim_kw, level=LIVE)
        f.line("t", "V_C1", source=sim, line_dash="dashdot", **sim_kw, level=LIVE)
        f.step("t", "mode", source=sim, mode="after", y_range_name="mode", **MODE_STYLE, level=LIVE)

        f = self._figure(PANEL_VELOCITY, t_label, "growth velocity [mm/s]")
        f.line("t", "v", source=data, **data_kw)
        f.line("t", "v", source=start, **start_kw)
        f.line("t", "v", source=sim, **sim_kw, level=LIVE)

    # ---- updates ------------------------------------------------------------------------------
    def update_run(self, run: Run) -> None:
        """The current simulation (every slider move): only the columns that changed are
        replaced, and sent to the browser (time, and a one-compartment model's empty
        columns, mostly stay as they were)."""
        new = sim_columns(run, self.P_atm, self.sensed, self.two)
        old = self.sim.data
        if set(new) != set(old) or any(len(new[k]) != len(old[k]) for k in new):
            self.sim.data = new
            return
        changed = {k: v for k, v in new.items() if not np.array_equal(v, old[k], equal_nan=True)}
        if changed:
            self.sim.data.update(changed)

    def update_start(self, run: Run) -> None:
        self.start.data = sim_columns(run, self.P_atm, self.sensed, self.two)

    def update_data(self, data: Mapping[str, np.ndarray]) -> None:
        """The trial mapped by new nuisance values; the axes follow the data."""
        self.data.data = data_columns(data)
        self.fit_ranges()

    def update_load_line(self, Psource: float, Rsource: float) -> None:
        r = self.figures[PANEL_PHASE].x_range
        self.load_line.data = load_line((r.start, r.end), Psource, Rsource, self.P_atm)

    def fit_ranges(self) -> None:
        """Axes that follow the data (and the start run), not every slider move: the view
        stays put while a slider moves the simulation."""
        d, s = self.data.data, self.start.data
        figs = self.figures
        fx = _span(d["flow"], s["flow"], zero=True)
        figs[PANEL_PHASE].x_range.update(start=fx[0], end=fx[1])
        figs[PANEL_PHASE].y_range.update(**_as_range(_span(d["P"], s["P"])))
        figs[PANEL_FLOW].y_range.update(**_as_range(_span(d["flow"], s["flow"], zero=True)))
        figs[PANEL_PRESSURE].y_range.update(
            **_as_range(_span(d["P"], s["P"], s["P_ba"], s["P_st"]))
        )
        figs[PANEL_LENGTH].y_range.update(**_as_range(_span(d["L"], s["L"], zero=True)))
        top = _span(s["V_et"], s["V_C1"], s["V_C2"], zero=True)[1]
        figs[PANEL_VOLUMES].y_range.update(start=0.0, end=1.45 * top)
        figs[PANEL_VELOCITY].y_range.update(**_as_range(_span(d["v"], s["v"], zero=True)))

    def highlight(self, panel: str | None) -> None:
        """Frame the panel a step of the procedure looks at (None: no frame)."""
        if panel is not None and panel not in PANELS:
            raise ValueError(f"panel {panel!r}: expected one of {PANELS}")
        for key, f in self.figures.items():
            on = key == panel
            f.outline_line_color = HIGHLIGHT_COLOR if on else "#e5e5e5"
            f.outline_line_width = 4 if on else 1
            f.border_fill_color = HIGHLIGHT_FILL if on else "white"
            f.title.text = ("▶ look here: " if on else "") + TITLES[key]
        self.highlighted = panel


def _swatch(color: str, dash: str = "", width: float = 2.0) -> str:
    """An inline SVG line sample for the key."""
    dash_attr = f' stroke-dasharray="{dash}"' if dash else ""
    return (
        '<svg width="26" height="8" style="vertical-align:middle">'
        f'<line x1="0" y1="4" x2="26" y2="4" stroke="{color}" stroke-width="{width}"'
        f"{dash_attr}/></svg>"
    )


def key_html(
    trial_label: str, cnames: Mapping[str, str], two_compartments: bool, sensed: str
) -> str:
    """The key to every panel's lines (one strip of HTML, drawn once)."""
    items = [
        (_swatch(DATA_COLOR), f"data {trial_label}"),
        (_swatch(SIM_COLOR), "exact simulation"),
        (_swatch(START_COLOR, "6,3", 1.5), "start"),
        (_swatch(LOAD_LINE_COLOR, "5,3"), "source load line (phase plot)"),
        (_swatch(BREAKAWAY_COLOR, "5,3"), "P_breakaway"),
        (_swatch(STUCK_COLOR, "5,3"), "P_stuck"),
    ]
    if two_compartments:
        other = "P_C1" if sensed == "P_C2" else "P_C2"
        items.append((_swatch(OTHER_COMPARTMENT_COLOR, "", 1.2), f"{other} ({cnames[other[2:]]})"))
    items.append((_swatch(CRUMPLE_COLOR, "2,2"), "crumple L_c"))
    volumes = [(_swatch(SIM_COLOR), "V_et (everted tube)")]
    if two_compartments:
        volumes.append((_swatch(SIM_COLOR, "5,3"), f"V_C2 ({cnames['C2']})"))
    volumes.append(
        (_swatch(SIM_COLOR, "6,2,1,2"), f"V_C1 ({cnames['C1'] if two_compartments else 'housing'})")
    )
    volumes.append((_swatch(MODE_COLOR, "", 1.2), "mode (right axis)"))

    def row(pairs: list[tuple[str, str]]) -> str:
        return "".join(
            f'<span style="margin-right:12px;white-space:nowrap">{sw} {html.escape(text)}</span>'
            for sw, text in pairs
        )

    return (
        f'<div style="font-size:11px;line-height:16px">{row(items)}<br>'
        f'<span style="color:#555;margin-right:6px">volumes panel:</span>{row(volumes)}</div>'
    )


def _as_range(span: tuple[float, float]) -> dict[str, float]:
    return {"start": span[0], "end": span[1]}
