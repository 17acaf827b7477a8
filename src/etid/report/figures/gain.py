"""The flow-sensor gain figure (``etid report gain --out``): per-trial gains from the gas mass
balance beside the fits', and two trials' cumulative flows (:mod:`etid.analysis.flowgain`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from etid.analysis.flowgain import K_OVER_STANDARD, mass_balance_gain
from etid.report.figures.six_panel import save_figure
from etid.trials import load_trial


def gain_figure(
    table: pd.DataFrame,
    path_stem: str | Path,
    *,
    example: str = "tube1_t4",
    control_example: str = "jul23_ev_t3",
    data_dir: str | Path | None = None,
) -> list[Path]:
    """PNG: per-trial gains with error bars (May, July) and two trials' cumulative flows.

    Panels: (a) May gains — bootstrap error (thick) and systematic range (thin), the
    author's 0.1 and the campaign mean ± sd; (b) the July control with 1 and
    K/101325 = 1.082; (c) cumulative logged flow vs g × cumulative true flow of ``example``,
    with the no-leak stored gas; (d) the same for ``control_example``.
    """
    fig = Figure(figsize=(14.0, 9.5))
    axes = fig.subplots(2, 2)
    for ax, camp, refs in (
        (axes[0, 0], "2024-05", ((0.1, "author's 0.1 (×10 hack)"),)),
        (
            axes[0, 1],
            "2024-07-23",
            ((1.0, "1 (corrected logging)"), (K_OVER_STANDARD, "K/101325 = 1.082")),
        ),
    ):
        sub = table[table["campaign"] == camp].reset_index(drop=True)
        x = np.arange(len(sub))
        ax.errorbar(
            x,
            sub["value"],
            yerr=[sub["value"] - sub["systematic_low"], sub["systematic_high"] - sub["value"]],
            fmt="none",
            ecolor="0.6",
            elinewidth=1,
            capsize=6,
            label="systematic",
        )
        ax.errorbar(
            x,
            sub["value"],
            yerr=sub["stderr"],
            fmt="o",
            color="tab:blue",
            elinewidth=3,
            capsize=0,
            label="g ± bootstrap se",
        )
        ax.plot(x, sub["g_no_leak"], "v", color="tab:red", ms=5, label="g without leak")
        if len(sub) > 1:
            m, sd = sub["value"].mean(), sub["value"].std(ddof=1)
            ax.axhspan(
                m - sd, m + sd, color="tab:blue", alpha=0.12, label=f"mean ± sd {m:.4f} ± {sd:.4f}"
            )
        for y, lab in refs:
            ax.axhline(y, ls="--", color="k", lw=0.9)
            ax.text(len(sub) - 0.6, y, lab, fontsize=7, va="bottom", ha="right")
        ax.set_xticks(x, sub["trial_id"], rotation=30, fontsize=8)
        G = float(sub["leak_G"].iloc[0]) if len(sub) else math.nan
        ax.set_title(f"{camp}: flow-sensor gain (leak G = {G:.2g} m³/(s·Pa))", fontsize=10)
        ax.set_ylabel("g = logged / true source flow")
        lo_y, hi_y = ax.get_ylim()
        ax.set_ylim(lo_y, hi_y + 0.35 * (hi_y - lo_y))  # room for the legend
        ax.legend(fontsize=7, loc="upper left", ncol=2)
    for ax, tid in ((axes[1, 0], example), (axes[1, 1], control_example)):
        if tid not in set(table["trial_id"]):
            ax.set_visible(False)
            continue
        row = table[table["trial_id"] == tid].iloc[0]
        est = mass_balance_gain(
            load_trial(tid, data_dir), leak_G=float(row["leak_G"]), systematics=False
        )
        s = est.series
        lit = 1e3
        ax.plot(s["t"], s["logged"] * lit, "-", color="k", label="∫ logged flow dt")
        ax.plot(
            s["t"],
            est.value * s["true"] * lit,
            "--",
            color="tab:blue",
            label=f"g·∫ true flow dt, g = {est.value:.4f}",
        )
        ax.plot(
            s["t"],
            est.value * s["stored"] * lit,
            ":",
            color="tab:red",
            label="g·Δ(P·V)/K (stored gas only, no leak)",
        )
        ax.set_xlabel("time [s]")
        ax.set_ylabel("cumulative flow [L, logged units]")
        ax.set_title(f"{tid}: cumulative flows", fontsize=10)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(
        "Flow-sensor gain from the gas mass balance (pressure and reel length only)",
        fontsize=11,
    )
    fig.tight_layout()
    return save_figure(fig, path_stem, formats=("png",), close=True)
