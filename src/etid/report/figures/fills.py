"""The fixed-volume fills figure (``etid report fills --out``): data and fitted model, one column
per fill (:mod:`etid.analysis.fills`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from etid.analysis.fills import FillFit, fit_fills, load_line
from etid.constants import FLOW, M3_S_PER_LPM, P_GAUGE, T
from etid.report.figures.six_panel import save_figure
from etid.trials import load_trial


def fills_figure(
    results: Sequence[FillFit] | None,
    path_stem: str | Path,
    *,
    data_dir: str | Path | None = None,
    t_max_s: float = 2.5,
) -> list[Path]:
    """PNG of the fills: data and fitted model, one column per fill.

    Rows: gauge pressure vs time, logged flow vs time (masked samples marked), and the
    pressure–flow plane with the data's load line (:func:`load_line`) and the fitted
    Thevenin line P = Psource − Rsource·f. Time axes end at ``t_max_s`` (the fill; the
    plateau continues). ``results``: :class:`FillFit` objects (fitted when None).
    Returns the written path(s).
    """
    if results is None:
        _, results = fit_fills(data_dir, return_fits=True)  # type: ignore[misc]
    assert results is not None
    n = len(results)
    fig = Figure(figsize=(5.2 * n, 11.5))
    axes = fig.subplots(3, n, squeeze=False)
    kpa, lpm = 1e-3, 1.0 / M3_S_PER_LPM
    for j, ff in enumerate(results):
        trial = load_trial(ff.trial_id, data_dir)
        d = trial.data
        t, P, f = d[T].to_numpy(), d[P_GAUGE].to_numpy(), d[FLOW].to_numpy()
        m = ff.masks
        v = ff.values
        show = t <= t_max_s
        ax = axes[0, j]
        ax.plot(t[show], P[show] * kpa, ".", ms=3, color="0.15", label="data")
        ax.plot(t[show], ff.P_model[show] * kpa, "-", color="tab:red", label="model")
        ax.set_title(
            f"{ff.trial_id}  (supply_psi {trial.info.supply_psi:.3g})\n"
            f"Ps {v['Psource_gauge'] / 1e3:.2f} kPa g, Rs {v['Rsource']:.3g}, "
            f"V {v['V_total'] * 1e3:.3g} L, rmse {ff.rmse[P_GAUGE]:.0f} Pa",
            fontsize=9,
        )
        ax.set_xlabel("time [s]")
        ax.set_ylabel("pressure [kPa gauge]")
        ax.legend(fontsize=7, loc="lower right")
        ax = axes[1, j]
        used = m.flow & show
        ax.plot(t[used], f[used] * lpm, ".", ms=3, color="0.15", label="data (used)")
        sat = m.saturated & m.window & show
        ax.plot(t[sat], f[sat] * lpm, "x", ms=4, color="tab:blue", label="masked: clipped")
        flo = m.floor & m.window & show
        if flo.any():
            ax.plot(
                t[flo],
                f[flo] * lpm,
                "o",
                ms=4,
                mfc="none",
                color="tab:green",
                label="at zero (kept)",
            )
        ax.plot(
            t[show],
            ff.flow_model[show] * lpm,
            "-",
            color="tab:red",
            label=f"model (delay {v['flow_delay_s']:.3f} s, lag {v['flow_lag_s']:.3f} s)",
        )
        ax.axhline(20.0, color="0.6", lw=0.8, ls=":")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("logged flow [L/min]")
        ax.set_title(
            f"leak G {v['G_leak']:.3g} m³/(s·Pa), rmse {ff.rmse[FLOW] * lpm:.2f} L/min",
            fontsize=9,
        )
        ax.legend(fontsize=7, loc="upper right")
        ax = axes[2, j]
        w = m.window
        ax.plot(f[w & m.flow] * lpm, P[w & m.flow] * kpa, ".", ms=3, color="0.15", label="data")
        ax.plot(
            ff.flow_model[w] * lpm,
            ff.P_model[w] * kpa,
            "-",
            color="tab:red",
            lw=1,
            label="model (logged)",
        )
        fl = np.linspace(0.0, 20.0, 50)
        a, b, r2 = load_line(trial)
        ax.plot(
            fl,
            (a + b * fl * M3_S_PER_LPM) * kpa,
            "--",
            color="tab:purple",
            label=f"data load line: {a / 1e3:.2f} kPa, {b:.3g} Pa·s/m³ (r² {r2:.2f})",
        )
        ax.plot(
            fl,
            (v["Psource_gauge"] - v["Rsource"] * fl * M3_S_PER_LPM) * kpa,
            "-.",
            color="tab:orange",
            label="fitted Thevenin line",
        )
        ax.set_ylim(0.0, max(P[w].max(), v["Psource_gauge"]) * kpa * 1.08)
        ax.set_xlim(0.0, 21.0)
        ax.set_xlabel("logged flow [L/min]")
        ax.set_ylabel("pressure [kPa gauge]")
        ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(
        "Fixed-volume fills (July 2024): closed vessel + leak, exact simulator; "
        "flow sensor = delay + first-order lag",
        fontsize=11,
    )
    fig.tight_layout()
    return save_figure(fig, path_stem, formats=("png",), close=True)
