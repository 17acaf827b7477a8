"""The seed document's six-panel figure: a trial's data overlaid on simulated trajectories.

:func:`six_panel` draws the layout of the seed's figures 1, 3, 4 and 6 (3 × 2 panels):

==========================  ===============================================================
panel                       content
==========================  ===============================================================
[0, 0] phase plot           pressure [kPa gauge] against source flow [L/min], with direction
                            arrows and the source load line P = (Psource − Patm) − Rsource·f
[0, 1] flow                 source flow [L/min]; data divided by the flow-sensor gain
[1, 0] pressure             sensed pressure [kPa gauge], the other compartment, the switching
                            thresholds P_breakaway and P_stuck
[1, 1] length               everted length [mm] (data: reel length − L_offset), crumple L_c
[2, 0] volumes and mode     V_et, V_C2, V_C1 [L]; the combined mode (twin axis)
[2, 1] velocity             growth speed [mm/s]
==========================  ===============================================================

Data are mapped into model units with the nuisance parameters
(:func:`etid.sensors.data_in_model_units`: flow / ``flow_gain``, pressure − ``P_offset``,
length − ``L_offset``); time axes show the data's time (model time + ``t_start``).

The module uses matplotlib's object-oriented API only (:class:`matplotlib.figure.Figure`, no
pyplot state), so it works headless and never changes the backend.

>>> from etid.parameter_sets import parameter_set
>>> from etid.report.figures.six_panel import six_panel
>>> from etid.simulate import simulate
>>> params = parameter_set("baseline")
>>> fig, axes = six_panel(simulate(params, t_end=1.0), params=params)
>>> axes.shape
(3, 2)
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from etid._io import atomic_write_bytes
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
from etid.model.sensors import author_nuisance, data_in_model_units, nuisance_values
from etid.parameter_sets import ParameterSet

__all__ = ["MODE_LABELS", "save_figure", "six_panel"]

FIGSIZE = (13.0, 11.0)
SIM_COLOR = "tab:blue"
DATA_COLOR = "0.15"
EXTRA_COLORS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
OTHER_COMPARTMENT_COLOR = "tab:cyan"
BREAKAWAY_COLOR = "tab:green"
STUCK_COLOR = "tab:red"
LOAD_LINE_COLOR = "0.45"
MODE_COLOR = "tab:red"
LEGEND_FONTSIZE = 7
N_ARROWS = 4
ARROW_STEP = 0.015
"""Length of a direction arrow's shaft, as a fraction of the axes (normalised units)."""
CRUMPLE_TWIN_FRACTION = 0.05
"""A crumple length below this fraction of the largest length is drawn on a twin axis."""

MODE_LABELS: dict[int, str] = {int(m): m.name.replace("_", "+") for m in Mode}
"""Tick labels of the mode axis: ``{0: "GROWING+TAUT", 1: "GROWING+SLACK", ...}``."""

_KPA = 1.0e-3
_MM = 1.0e3
_LITRE = 1.0e3


# ---- small helpers -------------------------------------------------------------------------
def _param(params: ParameterSet | Mapping[str, float] | None, name: str) -> float | None:
    """A parameter's value from a set or mapping (registry default for a set; None if absent
    from a plain mapping that lacks it and has no default)."""
    if params is None:
        return None
    if isinstance(params, ParameterSet):
        return float(params[name])
    if name in params:
        return float(params[name])
    return None


def _patm(params: ParameterSet | Mapping[str, float] | None) -> float:
    value = _param(params, "Patm")
    return float(REGISTRY["Patm"].default) if value is None else value


def _set_name(params: ParameterSet | Mapping[str, float] | None) -> str | None:
    if isinstance(params, ParameterSet):
        return params.name
    return None


def _split(params: ParameterSet | Mapping[str, float] | None) -> str | None:
    """The compartment split the set was made for (None when unknown)."""
    if isinstance(params, ParameterSet):
        try:
            return params.options().split
        except EtidError:
            return None
    return None


def _compartment_names(split: str | None) -> dict[str, str]:
    if split == SPLIT_SUPPLY_LINE:
        return {"C1": "supply line", "C2": "housing + tube"}
    if split == SPLIT_HOUSING:
        return {"C1": "housing", "C2": "everted tube"}
    return {"C1": "compartment 1", "C2": "compartment 2"}


def _finite(*arrays: np.ndarray) -> np.ndarray:
    keep = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        keep &= np.isfinite(a)
    return keep


def _sim_time(sim: pd.DataFrame, t_start: float) -> np.ndarray:
    return sim["t"].to_numpy(dtype=float) + t_start


def _crop(df: pd.DataFrame, t: np.ndarray, t_max: float | None) -> tuple[pd.DataFrame, np.ndarray]:
    """Rows with data time ``t <= t_max`` (a new frame; the input is untouched)."""
    if t_max is None:
        return df, t
    keep = t <= t_max
    return df.loc[keep].reset_index(drop=True), t[keep]


def _check_sim(sim: pd.DataFrame, label: str) -> None:
    needed = (
        "t",
        "L",
        "L_dot",
        "Lc",
        "mode",
        "P_C1",
        "P_C2",
        "P_sensor",
        "f_source",
        "V_C1",
        "V_C2",
        "V_et",
        "P_breakaway",
        "P_stuck",
    )
    missing = [c for c in needed if c not in sim.columns]
    if missing:
        raise EtidError(
            f"six_panel: trajectory {label!r} lacks columns {missing} (expected "
            "the columns of etid.simulate)"
        )


def _two_compartment(sim: pd.DataFrame) -> str | None:
    """Which compartment column is *not* the sensed one (None for one-compartment runs)."""
    ps = sim["P_sensor"].to_numpy(dtype=float)
    for col in ("P_C1", "P_C2"):
        other = sim[col].to_numpy(dtype=float)
        if np.any(other > 0) and not np.allclose(other, ps, rtol=0.0, atol=1e-6):
            return col
    return None


def _smooth(a: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or len(a) < width:
        return a
    kernel = np.ones(width) / width
    pad = width // 2
    padded = np.concatenate([np.full(pad, a[0]), a, np.full(width - 1 - pad, a[-1])])
    return np.convolve(padded, kernel, mode="valid")


def _direction_arrows(
    ax: Axes, x: np.ndarray, y: np.ndarray, color: str, n: int = N_ARROWS, smooth: int = 1
) -> None:
    """Arrows along the curve (x, y) in its direction of travel, spaced evenly by arc length
    measured in axes-normalised coordinates (call after the axes limits are final)."""
    keep = _finite(x, y)
    x, y = x[keep], y[keep]
    if len(x) < 3:
        return
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    if x1 == x0 or y1 == y0:
        return
    u = _smooth((x - x0) / (x1 - x0), smooth)
    v = _smooth((y - y0) / (y1 - y0), smooth)
    inside = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(u), np.diff(v)))])
    total = s[-1]
    if not total > 0:
        return
    for k in range(n):
        s_head = total * (k + 0.5) / n
        s_tail = max(0.0, s_head - ARROW_STEP)
        i_head = min(int(np.searchsorted(s, s_head)), len(s) - 1)
        if not inside[i_head]:
            continue
        uh, vh = np.interp(s_head, s, u), np.interp(s_head, s, v)
        ut, vt = np.interp(s_tail, s, u), np.interp(s_tail, s, v)
        if np.hypot(uh - ut, vh - vt) < 1e-6:
            continue
        ax.annotate(
            "",
            xy=(uh, vh),
            xytext=(ut, vt),
            xycoords="axes fraction",
            textcoords="axes fraction",
            arrowprops={
                "arrowstyle": "-|>",
                "color": color,
                "lw": 1.2,
                "mutation_scale": 14,
                "shrinkA": 0,
                "shrinkB": 0,
            },
            annotation_clip=False,
        )


def _start_marker(ax: Axes, x: np.ndarray, y: np.ndarray, color: str) -> None:
    keep = _finite(x, y)
    if keep.any():
        i = int(np.argmax(keep))
        ax.plot([x[i]], [y[i]], "o", ms=5, mfc="none", mec=color, mew=1.2)


def _legend(ax: Axes, **kwargs: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    extra_handles = kwargs.pop("extra_handles", ())
    for h in extra_handles:
        handles.append(h)
        labels.append(h.get_label())
    if handles:
        ax.legend(
            handles, labels, fontsize=LEGEND_FONTSIZE, framealpha=0.85, **{"loc": "best", **kwargs}
        )


def _fmt_resistance(r: float) -> str:
    """``1.3e8`` → ``1.30×10⁸`` (for legends)."""
    if r == 0 or not np.isfinite(r):
        return f"{r:g}"
    exponent = int(np.floor(np.log10(abs(r))))
    mantissa = r / 10.0**exponent
    sup = str(exponent).translate(str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹"))
    return f"{mantissa:.2f}×10{sup}"


# ---- the figure ------------------------------------------------------------------------------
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
    """The seed's six panels: a trial's data overlaid on a simulated trajectory.

    Args:
        sim: trajectory of :func:`etid.simulate.simulate` (columns
            ``etid.constants.TRAJECTORY_COLUMNS``, SI, pressures absolute), or None (data only).
        trial: an :class:`etid.trials.Trial` (or any object with ``id``, ``data`` — the tidy
            trial table — and ``info.campaign``), or None (simulation only).
        params: the parameter set the simulation ran with; gives ``Patm`` (registry default
            when absent) and the load line's ``Psource`` and ``Rsource`` (no load line without
            them). A :class:`~etid.parameter_sets.ParameterSet` also names the set in the title
            and the compartments in the legends.
        nuisance: nuisance parameters (``flow_gain``, ``P_offset``, ``L_offset``, ``t_start``;
            missing ones take the registry defaults). None: the author's conventions for the
            trial's campaign (:func:`etid.sensors.author_nuisance`, e.g. flow gain 0.1 for
            May 2024), or the registry defaults without a trial.
        title: extra text for the figure title (e.g. RMSE values), after the trial id and the
            parameter set's name.
        t_max: last data time [s] shown on the time axes and in the phase plot (None: all).
        sim_label: legend label of ``sim``.
        extra_sims: further ``(label, trajectory)`` pairs (e.g. the hand-tuned reference),
            drawn in other colours on every panel.

    Returns:
        ``(figure, axes)`` with ``axes`` a 3 × 2 array of the main axes (twin axes — crumple
        length, mode — are in ``figure.axes`` only).

    The inputs are never modified.
    """
    if sim is None and trial is None and not extra_sims:
        raise EtidError("six_panel: nothing to plot (expected a trajectory, a trial or both)")
    P_atm = _patm(params)
    campaign = getattr(getattr(trial, "info", None), "campaign", None)
    if nuisance is None and trial is not None and campaign is not None:
        nu = author_nuisance(str(campaign), P_atm)
    else:
        nu = nuisance_values(nuisance)
    t0 = nu["t_start"]
    split = _split(params)
    cnames = _compartment_names(split)

    sims: list[tuple[str, pd.DataFrame, str, bool]] = []  # label, frame, colour, is_main
    if sim is not None:
        _check_sim(sim, sim_label)
        sims.append((sim_label, sim, SIM_COLOR, True))
    for k, (label, extra) in enumerate(extra_sims):
        _check_sim(extra, label)
        sims.append((label, extra, EXTRA_COLORS[k % len(EXTRA_COLORS)], False))

    # sim rows in data time, cropped to t_max
    cropped: list[tuple[str, pd.DataFrame, np.ndarray, str, bool]] = []
    for label, frame, color, main in sims:
        df, ts = _crop(frame, _sim_time(frame, t0), t_max)
        cropped.append((label, df, ts, color, main))

    data = None
    if trial is not None:
        raw = trial.data
        missing = [c for c in (T, P_GAUGE, FLOW, L_REEL) if c not in raw.columns]
        if missing:
            raise EtidError(
                f"six_panel: trial {trial.id!r} lacks columns {missing} (expected the tidy "
                "trial columns of etid.trials)"
            )
        td = raw[T].to_numpy(dtype=float)
        model = data_in_model_units(raw, nu, P_atm)
        velocity = (
            raw[L_DOT_REEL].to_numpy(dtype=float)
            if L_DOT_REEL in raw.columns
            else np.full(len(raw), np.nan)
        )
        data = pd.DataFrame(
            {
                "t": td,
                "P_gauge": model["P_sensor"].to_numpy() - P_atm,
                "f_source": model["f_source"].to_numpy(),
                "L": model["L"].to_numpy(),
                "L_dot": velocity,
            }
        )
        if t_max is not None:
            data = data.loc[td <= t_max].reset_index(drop=True)

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    axes = fig.subplots(3, 2)
    ax_pf, ax_f = axes[0, 0], axes[0, 1]
    ax_p, ax_l = axes[1, 0], axes[1, 1]
    ax_v, ax_u = axes[2, 0], axes[2, 1]
    time_axes = (ax_f, ax_p, ax_l, ax_v, ax_u)
    for ax in time_axes[1:]:
        ax.sharex(ax_f)

    data_kw = {"color": DATA_COLOR, "lw": 0.9, "alpha": 0.8, "label": "data"}
    data_label = f"data ({trial.id})" if trial is not None else "data"
    data_kw["label"] = data_label

    def sim_kw(label: str, color: str, main: bool) -> dict[str, Any]:
        return {
            "color": color,
            "lw": 1.4 if main else 1.1,
            "label": label,
            "alpha": 1.0 if main else 0.9,
            "ls": "-" if main else (0, (5, 1.5)),
        }

    # ---- [0,0] pressure–flow phase plot
    curves: list[tuple[np.ndarray, np.ndarray, str, int]] = []
    for label, df, _ts, color, main in cropped:
        x = df["f_source"].to_numpy(dtype=float) / M3_S_PER_LPM
        y = (df["P_sensor"].to_numpy(dtype=float) - P_atm) * _KPA
        ax_pf.plot(x, y, **sim_kw(label, color, main))
        curves.append((x, y, color, 1))
    if data is not None:
        x = data["f_source"].to_numpy() / M3_S_PER_LPM
        y = data["P_gauge"].to_numpy() * _KPA
        ax_pf.plot(x, y, **data_kw)
        curves.append((x, y, DATA_COLOR, 5))
    ax_pf.autoscale_view()
    xlo, xhi = ax_pf.get_xlim()
    ax_pf.set_xlim(min(0.0, xlo), xhi)
    ax_pf.set_ylim(*ax_pf.get_ylim())
    Ps, Rs = _param(params, "Psource"), _param(params, "Rsource")
    if Ps is not None and Rs is not None:
        fx = np.linspace(*ax_pf.get_xlim(), 50)
        fy = ((Ps - P_atm) - Rs * fx * M3_S_PER_LPM) * _KPA
        ax_pf.plot(
            fx,
            fy,
            color=LOAD_LINE_COLOR,
            ls="--",
            lw=1.1,
            zorder=1.8,
            label=f"source load line (Psource = {Ps * _KPA:.1f} kPa abs, "
            f"Rsource = {_fmt_resistance(Rs)} Pa·s/m³)",
        )
    for x, y, color, width in curves:
        _start_marker(ax_pf, x, y, color)
        _direction_arrows(ax_pf, x, y, color, smooth=width)
    ax_pf.set_xlabel("source flow [L/min]")
    ax_pf.set_ylabel("pressure [kPa gauge]")
    ax_pf.set_title("pressure–flow phase plot (○ start, arrows: direction of time)", fontsize=9)
    _legend(ax_pf)

    # ---- [0,1] flow vs time
    for label, df, ts, color, main in cropped:
        ax_f.plot(
            ts, df["f_source"].to_numpy(dtype=float) / M3_S_PER_LPM, **sim_kw(label, color, main)
        )
    if data is not None:
        ax_f.plot(data["t"], data["f_source"] / M3_S_PER_LPM, **data_kw)
    gain = nu["flow_gain"]
    flow_ylabel = "source flow [L/min]"
    if data is not None:
        flow_ylabel += f"\n(data ÷ flow gain g = {gain:.3g})"
    ax_f.set_ylabel(flow_ylabel)
    ax_f.set_title("source flow", fontsize=9)
    _legend(ax_f, loc="upper right")

    # ---- [1,0] pressure vs time
    reference_thresholds: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    for label, df, ts, color, main in cropped:
        ax_p.plot(
            ts, (df["P_sensor"].to_numpy(dtype=float) - P_atm) * _KPA, **sim_kw(label, color, main)
        )
        other = _two_compartment(df) if len(df) else None
        if other is not None and main:
            ax_p.plot(
                ts,
                (df[other].to_numpy(dtype=float) - P_atm) * _KPA,
                color=OTHER_COMPARTMENT_COLOR,
                lw=0.7,
                alpha=0.9,
                label=f"{other} ({cnames[other[2:]]})",
            )
        pba = (df["P_breakaway"].to_numpy(dtype=float) - P_atm) * _KPA
        pst = (df["P_stuck"].to_numpy(dtype=float) - P_atm) * _KPA
        if reference_thresholds is None:
            # the first trajectory's thresholds (the main simulation's when there is one)
            suffix = "" if main else f" ({label})"
            ax_p.plot(ts, pba, color=BREAKAWAY_COLOR, ls="--", lw=1.1, label=f"P_breakaway{suffix}")
            ax_p.plot(ts, pst, color=STUCK_COLOR, ls="--", lw=1.1, label=f"P_stuck{suffix}")
            reference_thresholds = (ts, pba, pst)
        else:
            # an extra trajectory's thresholds, only where they differ from the first ones
            rt, rba, rst = reference_thresholds
            same = (
                len(ts) == len(rt)
                and np.allclose(ts, rt)
                and np.allclose(pba, rba, atol=1e-3)
                and np.allclose(pst, rst, atol=1e-3)
            )
            if not same:
                ax_p.plot(ts, pba, color=color, ls=":", lw=1.0, label=f"thresholds ({label})")
                ax_p.plot(ts, pst, color=color, ls=":", lw=1.0)
    if data is not None:
        ax_p.plot(data["t"], data["P_gauge"] * _KPA, **data_kw)
    p_ylabel = "pressure [kPa gauge]"
    if data is not None and nu["P_offset"] != 0.0:
        p_ylabel += f"\n(data − P_offset = {nu['P_offset']:.0f} Pa)"
    ax_p.set_ylabel(p_ylabel)
    ax_p.set_title("sensed pressure and switching thresholds", fontsize=9)
    _legend(ax_p, loc="lower right", ncols=2)

    # ---- [1,1] length and crumple vs time
    for label, df, ts, color, main in cropped:
        ax_l.plot(ts, df["L"].to_numpy(dtype=float) * _MM, **sim_kw(label, color, main))
    if data is not None:
        l_label = f"{data_label}, reel encoder"
        if nu["L_offset"] != 0.0:
            l_label += f" − L_offset ({nu['L_offset'] * _MM:.1f} mm)"
        ax_l.plot(data["t"], data["L"] * _MM, **{**data_kw, "label": l_label})
    crumple_handles = []
    main_sims = [c for c in cropped if c[4]]
    if main_sims:
        label, df, ts, color, _ = main_sims[0]
        lc = df["Lc"].to_numpy(dtype=float) * _MM
        l_all = [
            np.nanmax(np.abs(c[1]["L"].to_numpy(dtype=float))) * _MM for c in cropped if len(c[1])
        ]
        if data is not None and len(data):
            l_all.append(float(np.nanmax(np.abs(data["L"].to_numpy()))) * _MM)
        lmax = max(l_all) if l_all else 0.0
        lc_max = float(np.nanmax(lc)) if len(lc) else 0.0
        if lc_max > 0 and lc_max < CRUMPLE_TWIN_FRACTION * lmax:
            ax_c = ax_l.twinx()
            (h,) = ax_c.plot(
                ts, lc, color="tab:gray", lw=0.9, ls=":", label="sim crumple L_c (right axis)"
            )
            ax_c.set_ylabel("crumple length L_c [mm]", fontsize=8)
            ax_c.set_ylim(bottom=0.0)
            crumple_handles.append(h)
        else:
            note = " (0 throughout)" if lc_max == 0 else ""
            ax_l.plot(ts, lc, color="tab:gray", lw=0.9, ls=":", label=f"sim crumple L_c{note}")
    ax_l.set_ylabel("length [mm]")
    ax_l.set_title("everted length and crumple", fontsize=9)
    _legend(ax_l, loc="upper left", extra_handles=crumple_handles)

    # ---- [2,0] volumes and mode: line style = quantity, colour = trajectory
    mode_drawn = False
    two_comp = False
    ax_m = ax_v.twinx()
    for _label, df, ts, color, main in cropped:
        lw = 1.4 if main else 1.0
        ax_v.plot(ts, df["V_et"].to_numpy(dtype=float) * _LITRE, color=color, lw=lw)
        if _two_compartment(df) is not None:
            two_comp = True
            ax_v.plot(ts, df["V_C2"].to_numpy(dtype=float) * _LITRE, color=color, lw=lw, ls="--")
        ax_v.plot(ts, df["V_C1"].to_numpy(dtype=float) * _LITRE, color=color, lw=lw, ls="-.")
        ax_m.step(
            ts,
            df["mode"].to_numpy(dtype=float),
            where="post",
            color=MODE_COLOR if main else color,
            lw=0.9 if main else 0.8,
            alpha=0.8 if main else 0.7,
            ls="-" if main else ":",
        )
        mode_drawn = True
    style_handles = [Line2D([], [], color="0.3", lw=1.4, label="V_et (everted tube)")]
    if two_comp:
        style_handles += [
            Line2D([], [], color="0.3", lw=1.4, ls="--", label=f"V_C2 ({cnames['C2']})"),
            Line2D([], [], color="0.3", lw=1.4, ls="-.", label=f"V_C1 ({cnames['C1']})"),
        ]
    else:
        style_handles.append(Line2D([], [], color="0.3", lw=1.4, ls="-.", label="V_C1 (housing)"))
    if mode_drawn:
        style_handles.append(
            Line2D(
                [], [], color=MODE_COLOR, lw=0.9, drawstyle="steps-post", label="mode (right axis)"
            )
        )
    if len(cropped) > 1:
        style_handles += [Line2D([], [], color=c[3], lw=3, label=c[0]) for c in cropped]
    ax_v.set_ylabel("volume [L]")
    v_top = ax_v.get_ylim()[1] if mode_drawn else 1.0
    ax_v.set_ylim(0.0, 1.4 * v_top)  # headroom for the legend
    ax_v.set_title("volumes (left axis) and mode (right axis, red steps)", fontsize=9)
    ax_m.set_ylim(-0.4, 4.6)
    ax_m.set_yticks(list(MODE_LABELS), [MODE_LABELS[k] for k in MODE_LABELS], fontsize=7)
    ax_m.set_ylabel("mode")
    if not mode_drawn:
        ax_m.text(
            0.5,
            0.5,
            "no simulation",
            transform=ax_m.transAxes,
            ha="center",
            va="center",
            color="0.5",
        )
    if mode_drawn:
        ax_m.legend(
            handles=style_handles,
            fontsize=LEGEND_FONTSIZE,
            framealpha=0.85,
            loc="upper center",
            ncols=2,
        )

    # ---- [2,1] velocity
    for label, df, ts, color, main in cropped:
        ax_u.plot(ts, df["L_dot"].to_numpy(dtype=float) * _MM, **sim_kw(label, color, main))
    if data is not None:
        ax_u.plot(
            data["t"], data["L_dot"] * _MM, **{**data_kw, "label": f"{data_label}, reel encoder"}
        )
    ax_u.set_ylabel("growth velocity [mm/s]")
    ax_u.set_title("growth velocity", fontsize=9)
    _legend(ax_u, loc="upper right")

    t_label = "time [s]" if t0 == 0 else f"data time [s] (model t + {t0:.3g} s)"
    for ax in time_axes:
        ax.set_xlabel(t_label)
    for ax in axes.flat:
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.tick_params(labelsize=8)
    if t_max is not None:
        lo = min(
            [float(c[2][0]) for c in cropped if len(c[2])]
            + ([float(data["t"].iloc[0])] if data is not None and len(data) else []),
            default=0.0,
        )
        ax_f.set_xlim(min(lo, 0.0), t_max)

    parts = []
    if trial is not None:
        parts.append(f"{trial.id}" + (f" ({campaign})" if campaign else ""))
    name = _set_name(params)
    if name:
        parts.append(f"parameter set {name}")
    if title:
        parts.append(title)
    if parts:
        fig.suptitle(" · ".join(parts), fontsize=11)
    return fig, axes


def save_figure(
    fig: Figure,
    path_stem: str | Path,
    formats: Sequence[str] = ("png", "svg"),
    dpi: int = 120,
    *,
    close: bool = False,
) -> list[Path]:
    """Write ``fig`` as ``<path_stem>.<format>`` for each format, each file atomically
    (rendered into memory, then :func:`etid.results.atomic_write_bytes`).

    ``close=True`` releases the figure's artists afterwards (``fig.clear()``); otherwise the
    figure is left as it was. Returns the paths written, in the order of ``formats``.
    """
    stem = Path(path_stem)
    written = []
    for fmt in formats:
        fmt = fmt.lower().lstrip(".")
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=dpi)
        path = stem.with_name(f"{stem.name}.{fmt}")
        atomic_write_bytes(path, buf.getvalue())
        written.append(path)
    if close:
        fig.clear()
    return written
