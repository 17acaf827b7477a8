"""The figure of a saved fit (``fits/<trial>.png``): the six panels of the data against the
exact simulation of the fit, with the author's hand-tuned set overlaid and the residuals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
from matplotlib.figure import Figure

from etid.constants import KIND_EVERSION
from etid.errors import EtidError
from etid.fitting.result import FitResult, Scores
from etid.model.sensors import author_nuisance, reexpress
from etid.parameter_sets import parameter_set
from etid.report.figures.six_panel import save_figure, six_panel
from etid.simulate import simulate

COMPARTMENTS = {1: "one compartment", 2: "two compartments"}


def rmse_text(r: Scores) -> str:
    """``RMSE 0.55 kPa, 0.88 L/min, 13.9 mm`` (pressure, flow, length)."""
    return f"RMSE {r.pressure_kPa:.2f} kPa, {r.flow_Lmin:.2f} L/min, {r.length_mm:.1f} mm"


def _hand_tuned(
    res: FitResult, trial: Any, t_end: float, data_dir: str | Path | None
) -> list[tuple[str, pd.DataFrame]]:
    """The author's set for the trial, re-expressed in the fit's sensor conventions."""
    ref = trial.info.reference_set
    if ref is None or trial.info.kind != KIND_EVERSION:
        return []
    group = "2comp" if res.options().compartments == 2 else "1comp"
    try:
        hand = parameter_set(f"{group}/set{ref}", data_dir)
    except EtidError:
        return []
    hnu = author_nuisance(trial.info.campaign, hand["Patm"])
    hsim = simulate(hand, t_end=t_end - hnu["t_start"])
    label = f"hand-tuned {group}/set{ref}"
    if "hand_tuned" in res.rmse:
        label += f" ({rmse_text(res.rmse['hand_tuned'])})"
    return [(label, reexpress(hsim, hnu, res.nuisance, hand["Patm"]))]


def fit_panels(
    res: FitResult, trial: Any, data_dir: str | Path | None = None, t_end: float | None = None
) -> Figure:
    """The six panels of a saved fit: data, the fit in the exact simulator, the hand-tuned set.

    ``t_end``: last data time [s] shown (default: the end of the fit's window; later times
    are the fit's prediction, after the line marking the window's end).
    """
    ps, nu = res.parameter_set(), res.nuisance
    t_show = res.window_s[1] if t_end is None else t_end
    sim = simulate(ps, t_end=t_show + 0.01 - nu["t_start"], options=res.options())
    model = COMPARTMENTS.get(res.options().compartments, "")
    title = f"{res.trial_id} · etid fit, {model} · {rmse_text(res.rmse['exact'])}"
    if t_show > res.window_s[1] + 1e-9:
        title += f" (fit window to {res.window_s[1]:.1f} s)"
    fig, axes = six_panel(
        sim,
        trial,
        ps,
        nu,
        title=title,
        t_max=t_show,
        sim_label="etid fit (exact simulator)",
        extra_sims=_hand_tuned(res, trial, t_show + 0.01, data_dir),
    )
    if t_show > res.window_s[1] + 1e-9:
        for ax in fig.axes:
            if ax is not axes[0, 0] and ax.get_xlabel() in ("t [s]", ""):
                ax.axvline(res.window_s[1], color="0.4", lw=0.8, ls=(0, (1, 2)))
    return fig


def fit_figure(
    res: FitResult,
    trial: Any,
    stem: Path,
    data_dir: str | Path | None = None,
    t_end: float | None = None,
    formats: tuple[str, ...] = ("png",),
) -> list[Path]:
    """``<stem>.png`` of :func:`fit_panels` (``etid fit`` writes ``fits/<trial>.png``)."""
    return save_figure(fit_panels(res, trial, data_dir, t_end), stem, formats=formats, close=True)
