"""The fixed-volume fills figure (``etid report fills --out``): data and fitted model, one column
per fill (:mod:`etid.analysis.fills`).

Each column is a fill; its rows are drawn by :func:`fill_pressure_panel` (gauge pressure),
:func:`fill_flow_panel` (logged flow, with the masked samples) and :func:`fill_plane_panel`
(the pressure–flow plane with the data's load line and the fitted source's line), each taking
an :class:`~matplotlib.axes.Axes` and returning it. The fitted values are in the legends, with
their units.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from etid.analysis.fills import FillFit, fit_fills, load_line
from etid.constants import FLOW, M3_S_PER_LPM, P_GAUGE, T
from etid.report.figures.style import (
    DATA_COLOR,
    MODEL_COLOR,
    eng,
    finish_axes,
    legend_above,
    save_figure,
)
from etid.trials import load_trial

_KPA, _LPM = 1e-3, 1.0 / M3_S_PER_LPM
SENSOR_RANGE_LPM = 20.0
"""The July flow sensor's full scale, L/min."""


def _note(text: str) -> Patch:
    return Patch(fc="none", ec="none", label=text)


def fill_pressure_panel(ax: Axes, ff: FillFit, trial: Any, t_max_s: float) -> Axes:
    """Gauge pressure [kPa] of the data and the fitted model against time."""
    d, v = trial.data, ff.values
    t = d[T].to_numpy()
    show = t <= t_max_s
    ax.plot(t[show], d[P_GAUGE].to_numpy()[show] * _KPA, ".", ms=3, color=DATA_COLOR, label="data")
    ax.plot(
        t[show],
        ff.P_model[show] * _KPA,
        "-",
        color=MODEL_COLOR,
        label=f"model (RMSE {ff.rmse[P_GAUGE]:.0f} Pa)",
    )
    handles, _ = ax.get_legend_handles_labels()
    handles += [
        _note(f"Psource − Patm = {v['Psource_gauge'] * _KPA:.2f} kPa"),
        _note(f"Rsource = {eng(v['Rsource'], 'Pa·s/m³')}"),
        _note(f"gas volume V = {v['V_total'] * 1e3:.3g} L"),
    ]
    ax.set_xlabel("t [s]")
    ax.set_ylabel("pressure [kPa gauge]")
    legend_above(ax, handles, ncols=2)
    return finish_axes(ax)


def fill_flow_panel(ax: Axes, ff: FillFit, trial: Any, t_max_s: float) -> Axes:
    """Logged flow [L/min] against time: used, clipped and zero-floor samples, the model."""
    d, m, v = trial.data, ff.masks, ff.values
    t, f = d[T].to_numpy(), d[FLOW].to_numpy() * _LPM
    show = t <= t_max_s
    used, sat, flo = m.flow & show, m.saturated & m.window & show, m.floor & m.window & show
    ax.plot(t[used], f[used], ".", ms=3, color=DATA_COLOR, label="data (used)")
    ax.plot(t[sat], f[sat], "x", ms=4, color="tab:blue", label="masked: clipped at full scale")
    if flo.any():
        ax.plot(t[flo], f[flo], "o", ms=4, mfc="none", color="tab:green", label="at zero (kept)")
    ax.plot(
        t[show],
        ff.flow_model[show] * _LPM,
        "-",
        color=MODEL_COLOR,
        label=f"model (RMSE {ff.rmse[FLOW] * _LPM:.2f} L/min)",
    )
    ax.axhline(SENSOR_RANGE_LPM, color="0.6", lw=0.8, ls=":", label="sensor full scale")
    handles, _ = ax.get_legend_handles_labels()
    handles += [
        _note(f"sensor delay {v['flow_delay_s'] * 1e3:.0f} ms, lag {v['flow_lag_s'] * 1e3:.0f} ms"),
        _note(f"leak G = {eng(v['G_leak'], 'm³/(s·Pa)')}"),
    ]
    ax.set_xlabel("t [s]")
    ax.set_ylabel("logged flow [L/min]")
    legend_above(ax, handles, ncols=2)
    return finish_axes(ax)


def fill_plane_panel(ax: Axes, ff: FillFit, trial: Any) -> Axes:
    """The pressure–flow plane: data, model, the data's load line, the fitted source's line."""
    d, m, v = trial.data, ff.masks, ff.values
    P, f = d[P_GAUGE].to_numpy() * _KPA, d[FLOW].to_numpy() * _LPM
    w = m.window
    ax.plot(f[w & m.flow], P[w & m.flow], ".", ms=3, color=DATA_COLOR, label="data")
    ax.plot(
        ff.flow_model[w] * _LPM,
        ff.P_model[w] * _KPA,
        "-",
        color=MODEL_COLOR,
        lw=1,
        label="model (as the sensors read it)",
    )
    fl = np.linspace(0.0, SENSOR_RANGE_LPM, 50)
    a, b, r2 = load_line(trial)
    ax.plot(
        fl,
        (a + b * fl * M3_S_PER_LPM) * _KPA,
        "--",
        color="tab:purple",
        label=f"data load line: {a * _KPA:.2f} kPa − {eng(-b, 'Pa·s/m³')} · f (r² {r2:.2f})",
    )
    ax.plot(
        fl,
        (v["Psource_gauge"] - v["Rsource"] * fl * M3_S_PER_LPM) * _KPA,
        "-.",
        color="tab:orange",
        label="fitted source: (Psource − Patm) − Rsource · f",
    )
    ax.set_ylim(0.0, max(P[w].max(), v["Psource_gauge"] * _KPA) * 1.08)
    ax.set_xlim(0.0, SENSOR_RANGE_LPM * 1.05)
    ax.set_xlabel("logged flow f [L/min]")
    ax.set_ylabel("pressure [kPa gauge]")
    legend_above(ax, ncols=1)
    return finish_axes(ax)


def fills_panels(
    results: Sequence[FillFit], *, data_dir: str | Path | None = None, t_max_s: float = 2.5
) -> Figure:
    """The fills figure: one column per fill (pressure, flow, pressure–flow plane)."""
    fig = Figure(figsize=(5.6 * len(results), 13.0), layout="constrained")
    columns = fig.subfigures(1, len(results), squeeze=False)[0]
    for col, ff in zip(columns, results, strict=True):
        trial = load_trial(ff.trial_id, data_dir)
        axes = col.subplots(3, 1)
        fill_pressure_panel(axes[0], ff, trial, t_max_s)
        fill_flow_panel(axes[1], ff, trial, t_max_s)
        fill_plane_panel(axes[2], ff, trial)
        axes[1].sharex(axes[0])
        col.suptitle(f"{ff.trial_id} · supply {trial.info.supply_psi:.3g} psi gauge", fontsize=11)
    fig.suptitle(
        "Fixed-volume fills, July 2024: closed vessel with a leak, flow sensor with a delay "
        "and a first-order lag (exact simulator)",
        fontsize=12,
    )
    return fig


def fills_figure(
    results: Sequence[FillFit] | None,
    path_stem: str | Path,
    *,
    data_dir: str | Path | None = None,
    t_max_s: float = 2.5,
) -> list[Path]:
    """PNG of :func:`fills_panels`: data and fitted model, one column per fill.

    Time axes end at ``t_max_s`` (the fill; the plateau continues). ``results``:
    :class:`FillFit` objects (fitted when None). Returns the written path(s).
    """
    if results is None:
        _, results = fit_fills(data_dir, return_fits=True)  # type: ignore[misc]
    assert results is not None
    fig = fills_panels(results, data_dir=data_dir, t_max_s=t_max_s)
    return save_figure(fig, path_stem, formats=("png",), close=True)
