"""The flow-sensor gain figure (``etid report gain --out``): per-trial gains from the gas mass
balance beside the fits', and two trials' cumulative flows (:mod:`etid.analysis.flowgain`).

:func:`gain_panel` draws one campaign's gains and :func:`cumulative_panel` one trial's
cumulative flows, each on a given :class:`~matplotlib.axes.Axes`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from etid.analysis.flowgain import K_OVER_STANDARD, mass_balance_gain
from etid.report.figures.style import eng, finish_axes, legend_above, save_figure
from etid.trials import load_trial

CAMPAIGNS = {
    "2024-05": ("May 2024", ((0.1, "author's 0.1 (the ×10 hack)", "--"),)),
    "2024-07-23": (
        "July 2024 control",
        ((1.0, "1 (corrected logging)", "--"), (K_OVER_STANDARD, "K/101325 = 1.082", ":")),
    ),
}
"""Campaign → (name, reference gains drawn as (value, label, line style))."""


def gain_panel(
    ax: Axes, sub: pd.DataFrame, references: Sequence[tuple[float, str, str]] = ()
) -> Axes:
    """One campaign's gains: bootstrap error (thick), systematic range (thin), leak-free value."""
    x = np.arange(len(sub))
    low, high = sub["value"] - sub["systematic_low"], sub["systematic_high"] - sub["value"]
    ax.errorbar(
        x,
        sub["value"],
        yerr=[low, high],
        fmt="none",
        ecolor="0.6",
        elinewidth=1,
        capsize=6,
        label="systematic range",
    )
    ax.errorbar(
        x,
        sub["value"],
        yerr=sub["stderr"],
        fmt="o",
        color="tab:blue",
        elinewidth=3,
        capsize=0,
        label="g ± bootstrap standard error",
    )
    ax.plot(x, sub["g_no_leak"], "v", color="tab:red", ms=5, label="g without the leak")
    if len(sub) > 1:
        m, sd = sub["value"].mean(), sub["value"].std(ddof=1)
        ax.axhspan(
            m - sd, m + sd, color="tab:blue", alpha=0.12, label=f"mean ± sd {m:.4f} ± {sd:.4f}"
        )
    for y, label, ls in references:
        ax.axhline(y, ls=ls, color="k", lw=0.9, label=label)
    ax.set_xticks(x, sub["trial_id"], rotation=30, fontsize=8)
    ax.set_ylabel("g = logged / true source flow")
    legend_above(ax, ncols=2)
    return finish_axes(ax)


def cumulative_panel(ax: Axes, table: pd.DataFrame, tid: str, data_dir=None) -> Axes:
    """One trial's cumulative logged flow against g × the mass balance's [L, logged units]."""
    row = table[table["trial_id"] == tid].iloc[0]
    est = mass_balance_gain(
        load_trial(tid, data_dir), leak_G=float(row["leak_G"]), systematics=False
    )
    s, litre = est.series, 1e3
    ax.plot(s["t"], s["logged"] * litre, "-", color="k", label="∫ logged flow dt")
    ax.plot(
        s["t"],
        est.value * s["true"] * litre,
        "--",
        color="tab:blue",
        label=f"g · ∫ true flow dt, g = {est.value:.4f}",
    )
    ax.plot(
        s["t"],
        est.value * s["stored"] * litre,
        ":",
        color="tab:red",
        label="g · Δ(P·V)/K: the stored gas only, no leak",
    )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("cumulative flow [L, logged units]")
    legend_above(ax, ncols=1)
    return finish_axes(ax)


def gain_panels(
    table: pd.DataFrame,
    *,
    example: str = "tube1_t4",
    control_example: str = "jul23_ev_t3",
    data_dir: str | Path | None = None,
) -> Figure:
    """Per-trial gains with error bars (May, July) and two trials' cumulative flows.

    Panels: (a) May gains with the author's 0.1 and the campaign mean ± sd; (b) the July
    control with 1 and K/101325 = 1.082; (c), (d) cumulative logged flow against g × the
    cumulative true flow of ``example`` and ``control_example``, with the no-leak stored gas.
    """
    fig = Figure(figsize=(14.0, 10.0), layout="constrained")
    cells = fig.subfigures(2, 2)
    for cell, (camp, (name, refs)) in zip(cells[0], CAMPAIGNS.items(), strict=True):
        sub = table[table["campaign"] == camp].reset_index(drop=True)
        G = float(sub["leak_G"].iloc[0]) if len(sub) else math.nan
        gain_panel(cell.subplots(), sub, refs)
        cell.suptitle(f"{name}: flow-sensor gain (rig leak G = {eng(G, 'm³/(s·Pa)')})", fontsize=10)
    for cell, tid in zip(cells[1], (example, control_example), strict=True):
        if tid in set(table["trial_id"]):
            cumulative_panel(cell.subplots(), table, tid, data_dir)
            cell.suptitle(f"{tid}: cumulative flows", fontsize=10)
    fig.suptitle(
        "Flow-sensor gain from the gas mass balance (pressure and reel length only)", fontsize=12
    )
    return fig


def gain_figure(
    table: pd.DataFrame,
    path_stem: str | Path,
    *,
    example: str = "tube1_t4",
    control_example: str = "jul23_ev_t3",
    data_dir: str | Path | None = None,
) -> list[Path]:
    """PNG of :func:`gain_panels`."""
    fig = gain_panels(table, example=example, control_example=control_example, data_dir=data_dir)
    return save_figure(fig, path_stem, formats=("png",), close=True)
