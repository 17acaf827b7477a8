"""The seed document's six-panel figure: a trial's data overlaid on simulated trajectories.

:func:`six_panel` prepares the data once (:func:`prepare`, a :class:`PanelData`) and draws the
seed's 3 × 2 layout (figures 1, 3, 4 and 6) with one function per panel, each taking an
:class:`~matplotlib.axes.Axes` and returning it, so a panel can be drawn on its own:

=======================  ==================================================================
panel                    content
=======================  ==================================================================
:func:`phase_panel`      pressure [kPa gauge] against source flow [L/min], direction arrows,
                         the source load line P − Patm = (Psource − Patm) − Rsource·f
:func:`flow_panel`       source flow [L/min]; data divided by the flow-sensor gain
:func:`pressure_panel`   sensed pressure [kPa gauge], the unsensed compartment, the two
                         switching thresholds (break-away green dashed, stuck red dotted)
:func:`length_panel`     everted length [mm] (data: reel length − L_offset), crumple L_c
:func:`volume_panel`     volumes V_et, V_C2, V_C1 [L] over the mode, drawn as shaded bands
:func:`velocity_panel`   growth speed [mm/s]
=======================  ==================================================================

Beneath the flow, pressure and length panels, :func:`residual_panel` draws data − model in
the panel's units (the model read through :func:`etid.model.sensors.sensed_at` at the data's
times). Every time axis is the data's time, ``t [s]`` (the model starts at ``t_start``).
The flow panel's range ignores the model's first :data:`FLOW_TRANSIENT_S` (the supply line
charging from atmosphere, a spike no sensor resolves) and says where the cut peak went; a
series that varies less than its physical resolution (``style.resolved``) is not drawn.

Data are mapped into model units with the nuisance parameters
(:func:`etid.model.sensors.data_in_model_units`: flow / ``flow_gain``, pressure − ``P_offset``,
length − ``L_offset``).

>>> from etid.parameter_sets import parameter_set
>>> from etid.report.figures.six_panel import six_panel
>>> from etid.simulate import simulate
>>> params = parameter_set("baseline")
>>> fig, axes = six_panel(simulate(params, t_end=1.0), params=params)
>>> axes.shape
(3, 2)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from etid.constants import (
    FLOW,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    SPLIT_HOUSING,
    SPLIT_SUPPLY_LINE,
    Mode,
    T,
)
from etid.errors import EtidError
from etid.model.registry import REGISTRY
from etid.model.sensors import author_nuisance, data_in_model_units, nuisance_values, sensed_at
from etid.parameter_sets import ParameterSet
from etid.report.figures.style import (
    DATA_COLOR,
    EXTRA_COLORS,
    LENGTH_RESOLUTION_M,
    PRESSURE_RESOLUTION_PA,
    SIM_COLOR,
    eng,
    finish_axes,
    legend_above,
    resolved,
    robust_range,
    save_figure,
)

__all__ = [
    "MODE_COLORS",
    "MODE_LABELS",
    "PanelData",
    "flow_panel",
    "length_panel",
    "phase_panel",
    "prepare",
    "pressure_panel",
    "residual_panel",
    "save_figure",
    "six_panel",
    "velocity_panel",
    "volume_panel",
]

FIGSIZE = (13.0, 13.5)
BREAKAWAY_STYLE = {"color": "tab:green", "ls": "--", "lw": 1.3}
STUCK_STYLE = {"color": "tab:red", "ls": ":", "lw": 1.6}
OTHER_COMPARTMENT_COLOR = "tab:cyan"
LOAD_LINE_COLOR = "0.45"
N_ARROWS = 4
ARROW_STEP = 0.015
"""Length of a direction arrow's shaft, as a fraction of the axes (normalised units)."""
CRUMPLE_TWIN_FRACTION = 0.05
"""A crumple length below this fraction of the largest length is drawn on a twin axis."""
FLOW_TRANSIENT_S = 0.25
"""The model's first 0.25 s (the supply line charging) do not set the flow range."""
RESIDUAL_SIGNALS = {"pressure": "kPa", "flow": "L/min", "length": "mm"}

MODE_LABELS: dict[int, str] = {int(m): m.name.replace("_", "+") for m in Mode}
"""``{0: "GROWING+TAUT", 1: "GROWING+SLACK", 2: "STUCK+TAUT", 3: "STUCK+SLACK"}``."""
MODE_COLORS = {0: "tab:green", 1: "tab:olive", 2: "0.55", 3: "tab:orange"}
"""Band colours of the modes in :func:`volume_panel`."""

_KPA, _MM, _LITRE, _LPM = 1.0e-3, 1.0e3, 1.0e3, 1.0 / M3_S_PER_LPM
_SIM_COLUMNS = (
    *("t", "L", "L_dot", "Lc", "mode", "P_C1", "P_C2", "P_sensor", "f_source"),
    *("V_C1", "V_C2", "V_et", "P_breakaway", "P_stuck"),
)


# ---- data preparation -------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One simulated trajectory: simulator columns (SI) at data times ``t`` [s]."""

    label: str
    color: str
    main: bool
    t: np.ndarray
    frame: pd.DataFrame


@dataclass(frozen=True)
class PanelData:
    """What the panels draw (built by :func:`prepare`; the inputs are never modified).

    Attributes:
        runs: the trajectories, the main one (if any) first.
        data: the trial in plot units, or None: ``t`` [s], ``P_kPa`` (gauge − P_offset),
            ``flow_Lmin`` (÷ flow gain), ``L_mm`` (− L_offset), ``L_dot_mm_s``.
        data_label: the data's legend entry.
        residuals: run label → data − model at the data's times: ``t``, ``pressure`` [kPa],
            ``flow`` [L/min, ÷ gain], ``length`` [mm].
        P_atm: the model's atmospheric pressure [Pa].
        nuisance: the sensor parameters the data were mapped with.
        load_line: (Psource − Patm [Pa], Rsource [Pa·s/m³]), or None.
        compartments: names of ``C1`` and ``C2``.
        flow_limits: the flow axis [L/min] (the initial transient ignored).
        t_limits: the time axis [s].
    """

    runs: tuple[Run, ...]
    data: pd.DataFrame | None
    data_label: str
    residuals: dict[str, pd.DataFrame]
    P_atm: float
    nuisance: dict[str, float]
    load_line: tuple[float, float] | None
    compartments: dict[str, str]
    flow_limits: tuple[float, float] | None
    t_limits: tuple[float, float]

    @property
    def main(self) -> Run | None:
        return self.runs[0] if self.runs and self.runs[0].main else None

    def rmse_text(self, label: str) -> str | None:
        """``RMSE 0.55 kPa, 0.88 L/min, 13.9 mm`` of a run's residuals as drawn (None
        without data)."""
        res = self.residuals.get(label)
        if res is None or not len(res):
            return None
        p, f, length = (float(np.sqrt(np.nanmean(res[c] ** 2))) for c in RESIDUAL_SIGNALS)
        return f"RMSE {p:.2f} kPa, {f:.2f} L/min, {length:.1f} mm"


def _param(params: ParameterSet | Mapping[str, float] | None, name: str) -> float | None:
    if isinstance(params, ParameterSet):
        return float(params[name])
    if params is not None and name in params:
        return float(params[name])
    return None


def _compartment_names(params: Any) -> dict[str, str]:
    split = None
    if isinstance(params, ParameterSet):
        try:
            split = params.options().split
        except EtidError:
            split = None
    if split == SPLIT_SUPPLY_LINE:
        return {"C1": "supply line", "C2": "housing + tube"}
    if split == SPLIT_HOUSING:
        return {"C1": "housing", "C2": "everted tube"}
    return {"C1": "compartment 1", "C2": "compartment 2"}


def _check_columns(frame: pd.DataFrame, needed: Sequence[str], what: str) -> None:
    missing = [c for c in needed if c not in frame.columns]
    if missing:
        raise EtidError(f"six_panel: {what} lacks columns {missing} (expected {needed})")


def _runs(sim, sim_label, extra_sims, t0: float, t_max: float | None) -> tuple[Run, ...]:
    pairs = ([(sim_label, sim, SIM_COLOR, True)] if sim is not None else []) + [
        (label, frame, EXTRA_COLORS[k % len(EXTRA_COLORS)], False)
        for k, (label, frame) in enumerate(extra_sims)
    ]
    runs = []
    for label, frame, color, main in pairs:
        _check_columns(frame, _SIM_COLUMNS, f"trajectory {label!r}")
        t = frame["t"].to_numpy(dtype=float) + t0
        keep = t <= t_max if t_max is not None else np.ones(len(t), bool)
        runs.append(Run(label, color, main, t[keep], frame.loc[keep].reset_index(drop=True)))
    return tuple(runs)


def _data_table(trial: Any, nu: Mapping[str, float], P_atm: float, t_max: float | None):
    raw = trial.data
    _check_columns(raw, (T, P_GAUGE, FLOW, L_REEL), f"trial {trial.id!r}")
    model = data_in_model_units(raw, nu, P_atm)
    speed = raw[L_DOT_REEL].to_numpy(float) if L_DOT_REEL in raw else np.full(len(raw), np.nan)
    data = pd.DataFrame(
        {
            "t": raw[T].to_numpy(dtype=float),
            "P_kPa": (model["P_sensor"].to_numpy() - P_atm) * _KPA,
            "flow_Lmin": model["f_source"].to_numpy() * _LPM,
            "L_mm": model["L"].to_numpy() * _MM,
            "L_dot_mm_s": speed * _MM,
        }
    )
    return data if t_max is None else data.loc[data["t"] <= t_max].reset_index(drop=True)


def _residuals(run: Run, raw: pd.DataFrame, nu: Mapping[str, float], P_atm: float, t_max):
    """Data − model readings at the data's times inside the run, in the panels' units."""
    t = raw[T].to_numpy(dtype=float)
    inside = (t >= run.t[0]) & (t <= (run.t[-1] if t_max is None else min(t_max, run.t[-1])))
    outputs = {c: run.frame[c].to_numpy(float) for c in ("P_sensor", "f_source", "L", "L_dot")}
    t_model = run.t - nu["t_start"]
    model = sensed_at(t[inside], t_model, outputs, nu, P_atm)
    d = raw.loc[inside]
    return pd.DataFrame(
        {
            "t": t[inside],
            "pressure": (d[P_GAUGE].to_numpy() - model["pressure"]) * _KPA,
            "flow": (d[FLOW].to_numpy() - model["flow"]) / nu["flow_gain"] * _LPM,
            "length": (d[L_REEL].to_numpy() - model["length"]) * _MM,
        }
    )


def prepare(
    sim: pd.DataFrame | None,
    trial: Any = None,
    params: ParameterSet | Mapping[str, float] | None = None,
    nuisance: Mapping[str, float] | None = None,
    *,
    t_max: float | None = None,
    sim_label: str = "exact simulation",
    extra_sims: Sequence[tuple[str, pd.DataFrame]] = (),
) -> PanelData:
    """Everything :func:`six_panel` draws, in plot units (arguments as there)."""
    if sim is None and trial is None and not extra_sims:
        raise EtidError("six_panel: nothing to plot (expected a trajectory, a trial or both)")
    P_atm = _param(params, "Patm") or float(REGISTRY["Patm"].default)
    campaign = getattr(getattr(trial, "info", None), "campaign", None)
    if nuisance is None and trial is not None and campaign is not None:
        nu = author_nuisance(str(campaign), P_atm)
    else:
        nu = nuisance_values(nuisance)
    runs = _runs(sim, sim_label, extra_sims, nu["t_start"], t_max)
    data = _data_table(trial, nu, P_atm, t_max) if trial is not None else None
    residuals = {}
    if trial is not None:
        residuals = {r.label: _residuals(r, trial.data, nu, P_atm, t_max) for r in runs if len(r.t)}
    flows = [
        r.frame["f_source"].to_numpy(float)[r.t - r.t[0] > FLOW_TRANSIENT_S] * _LPM
        for r in runs
        if len(r.t)
    ]
    flow_limits = robust_range([*flows, *([data["flow_Lmin"]] if data is not None else [])])
    if flow_limits is not None:
        flow_limits = (min(flow_limits[0], 0.0), flow_limits[1])
    times = [r.t for r in runs if len(r.t)] + ([data["t"].to_numpy()] if data is not None else [])
    t_lo = min(float(np.min(a)) for a in times if len(a)) if times else 0.0
    t_hi = t_max if t_max is not None else max(float(np.max(a)) for a in times if len(a))
    Ps, Rs = _param(params, "Psource"), _param(params, "Rsource")
    return PanelData(
        runs=runs,
        data=data,
        data_label=f"data ({trial.id})" if trial is not None else "data",
        residuals=residuals,
        P_atm=P_atm,
        nuisance=nu,
        load_line=(Ps - P_atm, Rs) if Ps is not None and Rs is not None else None,
        compartments=_compartment_names(params),
        flow_limits=flow_limits,
        t_limits=(min(t_lo, 0.0), t_hi),
    )


# ---- drawing helpers -------------------------------------------------------------------------
def _style(run: Run) -> dict[str, Any]:
    return {
        "color": run.color,
        "lw": 1.5 if run.main else 1.1,
        "ls": "-" if run.main else (0, (5, 1.5)),
        "label": run.label,
        "zorder": 2.5 if run.main else 2.2,
    }


def _data_style(d: PanelData) -> dict[str, Any]:
    return {"color": DATA_COLOR, "lw": 0.9, "alpha": 0.85, "label": d.data_label, "zorder": 2.0}


def _signed(value: float, decimals: int) -> str:
    return f"{value:.{decimals}f}".replace("-", "−")


def _note(text: str) -> Patch:
    """A legend entry that is text only (a convention or a remark, no line)."""
    return Patch(fc="none", ec="none", label=text)


def _gauge_kPa(d: PanelData, values: pd.Series) -> np.ndarray:
    return (values.to_numpy(dtype=float) - d.P_atm) * _KPA


def _direction_arrows(ax: Axes, x: np.ndarray, y: np.ndarray, color: str, smooth: int) -> None:
    """Arrows along (x, y) in its direction of travel, evenly spaced by arc length in axes
    coordinates (call once the limits are final); only inside the axes."""
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    if len(x) < 3 or x1 == x0 or y1 == y0:
        return
    kernel = np.ones(smooth) / smooth if 1 < smooth < len(x) else np.ones(1)
    u = np.convolve((x - x0) / (x1 - x0), kernel, mode="same")
    v = np.convolve((y - y0) / (y1 - y0), kernel, mode="same")
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(u), np.diff(v)))])
    for k in range(N_ARROWS):
        head = s[-1] * (k + 0.5) / N_ARROWS
        uh, vh = np.interp(head, s, u), np.interp(head, s, v)
        ut, vt = np.interp(head - ARROW_STEP, s, u), np.interp(head - ARROW_STEP, s, v)
        if not (0 <= uh <= 1 and 0 <= vh <= 1) or np.hypot(uh - ut, vh - vt) < 1e-6:
            continue
        ax.annotate(
            "",
            xy=(uh, vh),
            xytext=(ut, vt),
            xycoords="axes fraction",
            arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.2, "mutation_scale": 14},
        )


def _off_scale(ax: Axes, runs: Sequence[Run], column: str, top: float, scale: float) -> list:
    """Mark, at the top edge, each run's peak above ``top``; one legend entry for them."""
    peaks = []
    for r in runs:
        y = r.frame[column].to_numpy(float) * scale
        if len(y) and np.nanmax(y) > top:
            i = int(np.nanargmax(y))
            ax.plot(
                [r.t[i]],
                [1.0],
                "^",
                color=r.color,
                ms=6,
                clip_on=False,
                transform=ax.get_xaxis_transform(),
            )
            peaks.append(f"{y[i]:.3g}")
    if not peaks:
        return []
    marker = Line2D([], [], ls="none", marker="^", color="0.3")
    marker.set_label(
        f"off scale: model start peak{'s' if len(peaks) > 1 else ''} {', '.join(peaks)} L/min"
    )
    return [marker]


# ---- the panels ------------------------------------------------------------------------------
def phase_panel(ax: Axes, d: PanelData) -> Axes:
    """Pressure [kPa gauge] against source flow [L/min], with the source load line."""
    curves = []
    for r in d.runs:
        x, y = r.frame["f_source"].to_numpy(float) * _LPM, _gauge_kPa(d, r.frame["P_sensor"])
        ax.plot(x, y, **_style(r))
        curves.append((x, y, r.color, 1))
    if d.data is not None:
        x, y = d.data["flow_Lmin"].to_numpy(), d.data["P_kPa"].to_numpy()
        ax.plot(x, y, **_data_style(d))
        curves.append((x, y, DATA_COLOR, 5))
    if d.flow_limits is not None:
        ax.set_xlim(*d.flow_limits)
    ax.set_ylim(*ax.get_ylim())
    handles = []
    if d.load_line is not None:
        Ps_gauge, Rs = d.load_line
        fx = np.linspace(*ax.get_xlim(), 50)
        (ll,) = ax.plot(
            fx,
            (Ps_gauge - Rs * fx * M3_S_PER_LPM) * _KPA,
            color=LOAD_LINE_COLOR,
            ls="--",
            lw=1.1,
            zorder=1.8,
            label=f"load line: Psource − Patm = {Ps_gauge * _KPA:.1f} "
            f"kPa, Rsource = {eng(Rs, 'Pa·s/m³')}",
        )
        handles.append(ll)
    for x, y, color, smooth in curves:
        first = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
        if first.size:
            ax.plot(x[first[:1]], y[first[:1]], "o", ms=5, mfc="none", mec=color, mew=1.2)
        _direction_arrows(ax, x, y, color, smooth)
    handles.append(
        Line2D(
            [],
            [],
            ls="none",
            marker="o",
            mfc="none",
            mec="0.3",
            label="start; arrows: direction of time",
        )
    )
    if d.flow_limits is not None and any(
        np.nanmax(c[0]) > d.flow_limits[1] for c in curves if len(c[0])
    ):
        handles.append(_note("model start transient off scale"))
    ax.set_xlabel("source flow [L/min]")
    ax.set_ylabel("pressure [kPa gauge]")
    legend_above(ax, handles, ncols=1)
    return finish_axes(ax)


def _runs_and_data(
    ax: Axes, d: PanelData, model_value: Callable[[pd.DataFrame], np.ndarray], data_column: str
) -> None:
    """A time panel's curves: each run's ``model_value`` of its trajectory frame, then the
    data's ``data_column`` (in the same units) where there are data."""
    for r in d.runs:
        ax.plot(r.t, model_value(r.frame), **_style(r))
    if d.data is not None:
        ax.plot(d.data["t"], d.data[data_column], **_data_style(d))


def flow_panel(ax: Axes, d: PanelData) -> Axes:
    """Source flow [L/min] against time; data ÷ the flow gain; the initial spike off scale."""
    _runs_and_data(ax, d, lambda f: f["f_source"].to_numpy(float) * _LPM, "flow_Lmin")
    handles = []
    if d.flow_limits is not None:
        ax.set_ylim(*d.flow_limits)
        handles = _off_scale(ax, d.runs, "f_source", d.flow_limits[1], _LPM)
    if d.data is not None:
        handles.insert(0, _note(f"data: logged ÷ flow gain {d.nuisance['flow_gain']:.3g}"))
    ax.set_ylabel("source flow [L/min]")
    legend_above(ax, handles, ncols=1)
    return finish_axes(ax)


def pressure_panel(ax: Axes, d: PanelData) -> Axes:
    """Sensed pressure [kPa gauge], the unsensed compartment and the switching thresholds.

    The range is the pressures'; a threshold entirely outside it is named, not drawn to scale.
    """
    _runs_and_data(ax, d, lambda f: _gauge_kPa(d, f["P_sensor"]), "P_kPa")
    handles, main = [], d.main
    if main is not None and len(main.t):
        sensed = main.frame["P_sensor"].to_numpy(float)
        for col in ("P_C1", "P_C2"):
            other = main.frame[col].to_numpy(float)
            if np.any(other > 0) and resolved(other - sensed, PRESSURE_RESOLUTION_PA):
                handles += ax.plot(
                    main.t,
                    _gauge_kPa(d, main.frame[col]),
                    lw=0.8,
                    color=OTHER_COMPARTMENT_COLOR,
                    label=f"{col}, {d.compartments[col[2:]]} (not sensed)",
                )
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi)
        for col, style, label in (
            ("P_breakaway", BREAKAWAY_STYLE, "P_breakaway: starts growing above"),
            ("P_stuck", STUCK_STYLE, "P_stuck: stops below"),
        ):
            y = _gauge_kPa(d, main.frame[col])
            if np.all((y < lo) | (y > hi)):
                label += f" ({_signed(float(np.median(y)), 1)} kPa, off scale)"
            handles += ax.plot(main.t, y, **style, label=label)
    if d.data is not None and d.nuisance["P_offset"] != 0.0:
        offset = _signed(d.nuisance["P_offset"] * _KPA, 2)
        handles.append(_note(f"data: logged − P_offset ({offset} kPa)"))
    ax.set_ylabel("pressure [kPa gauge]")
    legend_above(ax, handles, ncols=2)
    return finish_axes(ax)


def length_panel(ax: Axes, d: PanelData) -> Axes:
    """Everted length [mm]; the crumple length where it is resolved (> 0.1 mm)."""
    _runs_and_data(ax, d, lambda f: f["L"].to_numpy(float) * _MM, "L_mm")
    handles, main = [], d.main
    if main is not None and len(main.t):
        lc = main.frame["Lc"].to_numpy(float)
        kw = {"color": "0.35", "lw": 0.9, "ls": "-."}
        if not resolved(lc, LENGTH_RESOLUTION_M):
            handles.append(_note("crumple L_c < 0.1 mm throughout"))
        elif np.nanmax(lc) < CRUMPLE_TWIN_FRACTION * np.nanmax(np.abs(ax.get_ylim())) / _MM:
            twin = ax.twinx()
            (h,) = twin.plot(main.t, lc * _MM, **kw, label="crumple L_c (right axis)")
            twin.set_ylabel("crumple length L_c [mm]", fontsize=8)
            twin.set_ylim(bottom=0.0)
            twin.tick_params(labelsize=8)
            handles.append(h)
        else:
            handles += ax.plot(main.t, lc * _MM, **kw, label="crumple L_c")
    if d.data is not None and d.nuisance["L_offset"] != 0.0:
        offset = _signed(d.nuisance["L_offset"] * _MM, 1)
        handles.insert(0, _note(f"data: reel length − L_offset ({offset} mm)"))
    ax.set_ylabel("everted length [mm]")
    legend_above(ax, handles, ncols=2)
    return finish_axes(ax)


def volume_panel(ax: Axes, d: PanelData) -> Axes:
    """The main run's volumes [L] over its mode, drawn as shaded bands."""
    main = d.main
    if main is None or not len(main.t):
        ax.text(0.5, 0.5, "no simulation", transform=ax.transAxes, ha="center", color="0.5")
        ax.set_ylabel("volume [L]")
        return finish_axes(ax)
    mode = main.frame["mode"].to_numpy(dtype=int)
    starts = np.flatnonzero(np.r_[True, np.diff(mode) != 0])
    ends = np.r_[starts[1:], len(mode) - 1]
    for i, j in zip(starts, ends, strict=True):
        ax.axvspan(main.t[i], main.t[j], color=MODE_COLORS[mode[i]], alpha=0.18, lw=0, zorder=0)
    handles = [
        Patch(color=MODE_COLORS[m], alpha=0.35, label=f"mode {MODE_LABELS[m]}")
        for m in sorted(set(mode))
    ]
    names = {"V_et": "everted tube", "V_C2": d.compartments["C2"], "V_C1": d.compartments["C1"]}
    two = resolved(main.frame["V_C2"].to_numpy(float) - main.frame["V_et"].to_numpy(float), 0.0)
    for col, ls in (("V_et", "-"), ("V_C2", "--"), ("V_C1", "-.")):
        if col == "V_C2" and not two:
            continue
        handles += ax.plot(
            main.t,
            main.frame[col].to_numpy(float) * _LITRE,
            color=main.color,
            ls=ls,
            lw=1.3,
            label=f"{col} ({names[col]})",
        )
    ax.set_ylim(0.0, ax.get_ylim()[1] * 1.05)
    ax.set_ylabel("volume [L]")
    legend_above(ax, handles, ncols=3)
    return finish_axes(ax)


def velocity_panel(ax: Axes, d: PanelData) -> Axes:
    """Growth speed [mm/s]: the model's L̇, the reel encoder's."""
    _runs_and_data(ax, d, lambda f: f["L_dot"].to_numpy(float) * _MM, "L_dot_mm_s")
    ax.set_ylabel("growth speed [mm/s]")
    return finish_axes(ax)


def residual_panel(ax: Axes, d: PanelData, signal: str) -> Axes:
    """Data − model of one signal (``pressure`` kPa, ``flow`` L/min ÷ gain, ``length`` mm)."""
    series = []
    for r in d.runs:
        res = d.residuals.get(r.label)
        if res is not None and len(res):
            ax.plot(
                res["t"],
                res[signal],
                color=r.color,
                lw=0.9 if r.main else 0.7,
                ls=_style(r)["ls"],
                label=f"{r.label}: data − model",
            )
            series.append(np.abs(res[signal].to_numpy()))
    ax.axhline(0.0, color="0.3", lw=0.7)
    big = [float(np.nanquantile(a, 0.98)) for a in series if np.isfinite(a).any()]
    if big and max(big) > 0:
        ax.set_ylim(-1.2 * max(big), 1.2 * max(big))
    ax.set_ylabel(f"data − model\n[{RESIDUAL_SIGNALS[signal]}]", fontsize=8)
    return finish_axes(ax)


# ---- the figure ------------------------------------------------------------------------------
def _layout(fig: Figure, residuals: bool) -> tuple[np.ndarray, dict[str, Axes]]:
    """The 3 × 2 panels and, beneath flow, pressure and length, a residual strip each."""
    grid = fig.add_gridspec(3, 2)
    axes = np.empty((3, 2), dtype=object)
    strips: dict[str, Axes] = {}
    cells = {(0, 1): "flow", (1, 0): "pressure", (1, 1): "length"}
    for (i, j), _ in np.ndenumerate(axes):
        if residuals and (i, j) in cells:
            sub = grid[i, j].subgridspec(2, 1, height_ratios=(3, 1), hspace=0.0)
            axes[i, j] = fig.add_subplot(sub[0])
            strips[cells[(i, j)]] = fig.add_subplot(sub[1])
        else:
            axes[i, j] = fig.add_subplot(grid[i, j])
    return axes, strips


def _time_axes(axes: np.ndarray, strips: dict[str, Axes], d: PanelData) -> None:
    """One shared time axis, ``t [s]``, labelled beneath each column's lowest panel."""
    time_axes = [axes[0, 1], axes[1, 0], axes[1, 1], axes[2, 0], axes[2, 1], *strips.values()]
    for ax in time_axes:
        if ax is not axes[0, 1]:
            ax.sharex(axes[0, 1])
        ax.set_xlim(*d.t_limits)
        ax.set_xlabel("t [s]")
    for signal, cell in (("flow", axes[0, 1]), ("pressure", axes[1, 0]), ("length", axes[1, 1])):
        if signal in strips:
            cell.tick_params(labelbottom=False)
            cell.set_xlabel("")


def _title_and_legend(fig: Figure, axes: np.ndarray, d: PanelData, title, trial, params) -> None:
    """The short title (trial · set · RMSE unless given) and one legend of the trajectories."""
    parts = (getattr(trial, "id", None), getattr(params, "name", None))
    fit_text = d.rmse_text(d.main.label) if d.main is not None else None
    default = " · ".join(x for x in (*parts, fit_text) if x)
    if title or default:
        fig.suptitle(title or default, fontsize=12)
    order = [d.data_label, *(r.label for r in d.runs)]
    lines = {h.get_label(): h for h in axes[1, 0].get_lines()}
    handles = [lines[name] for name in order if name in lines]
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=max(1, len(handles)),
        fontsize=9,
        frameon=False,
    )


def six_panel(
    sim: pd.DataFrame | None,
    trial: Any = None,
    params: ParameterSet | Mapping[str, float] | None = None,
    nuisance: Mapping[str, float] | None = None,
    *,
    title: str | None = None,
    t_max: float | None = None,
    sim_label: str = "exact simulation",
    extra_sims: Sequence[tuple[str, pd.DataFrame]] = (),
) -> tuple[Figure, np.ndarray]:
    """The seed's six panels: a trial's data overlaid on simulated trajectories.

    Args:
        sim: trajectory of :func:`etid.simulate.simulate` (columns
            ``etid.constants.TRAJECTORY_COLUMNS``, SI, pressures absolute), or None (data only).
        trial: an :class:`etid.data.Trial` (or any object with ``id``, ``data`` — the tidy
            trial table — and ``info.campaign``), or None (simulation only).
        params: the parameter set the simulation ran with; gives ``Patm`` (registry default
            when absent) and the load line's ``Psource`` and ``Rsource`` (no load line without
            them); a :class:`~etid.parameter_sets.ParameterSet` also names the compartments.
        nuisance: nuisance parameters (``flow_gain``, ``P_offset``, ``L_offset``, ``t_start``;
            missing ones take the registry defaults). None: the author's conventions for the
            trial's campaign (:func:`etid.model.sensors.author_nuisance`).
        title: the figure's title (default: the trial's id, the set's name and the main run's
            RMSE against the data as drawn).
        t_max: last data time [s] shown (None: everything).
        sim_label: legend label of ``sim``.
        extra_sims: further ``(label, trajectory)`` pairs (e.g. the hand-tuned set), drawn
            dashed in other colours on every panel but the volumes.

    Returns:
        ``(figure, axes)``: ``axes`` is the 3 × 2 array of the six panels; the residual strips
        and the crumple twin axis are in ``figure.axes`` too. The inputs are never modified.
    """
    d = prepare(
        sim, trial, params, nuisance, t_max=t_max, sim_label=sim_label, extra_sims=extra_sims
    )
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    axes, strips = _layout(fig, residuals=bool(d.residuals))
    phase_panel(axes[0, 0], d)
    flow_panel(axes[0, 1], d)
    pressure_panel(axes[1, 0], d)
    length_panel(axes[1, 1], d)
    volume_panel(axes[2, 0], d)
    velocity_panel(axes[2, 1], d)
    for signal, ax in strips.items():
        residual_panel(ax, d, signal)
    _time_axes(axes, strips, d)
    _title_and_legend(fig, axes, d, title, trial, params)
    return fig, axes
