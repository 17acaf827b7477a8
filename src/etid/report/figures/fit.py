"""The figure of a saved fit (``fits/<trial>.png``): the six panels of the data against the
exact simulation of the fit, with the author's hand-tuned set overlaid."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from etid.constants import KIND_EVERSION
from etid.errors import EtidError
from etid.fitting.result import FitResult
from etid.model.sensors import author_nuisance, reexpress
from etid.parameter_sets import parameter_set
from etid.report.figures.six_panel import save_figure, six_panel
from etid.simulate import simulate


def fit_figure(res: FitResult, trial: Any, stem: Path, data_dir: str | Path | None = None) -> list:
    """``fits/<trial>.png`` (and .svg): data against the exact simulation of the fit, with the
    author's hand-tuned set overlaid (re-expressed in the fit's sensor conventions)."""

    ps = res.parameter_set()
    nu = res.nuisance
    t_end = res.window_s[1] + 0.01
    sim = simulate(ps, t_end=t_end - nu["t_start"], options=res.options())
    extra = []
    ref = trial.info.reference_set
    if ref is not None and trial.info.kind == KIND_EVERSION:
        group = "2comp" if res.options().compartments == 2 else "1comp"
        try:
            hand = parameter_set(f"{group}/set{ref}", data_dir)
            hsim = simulate(hand, t_end=t_end)
            hnu = author_nuisance(trial.info.campaign, hand["Patm"])
            extra.append((f"hand-tuned {group}/set{ref}", reexpress(hsim, hnu, nu, hand["Patm"])))
        except EtidError:
            pass
    r = res.rmse["exact"]
    title = (
        f"etid fit, exact simulator: RMSE P {r.pressure_kPa:.2f} kPa, flow "
        f"{r.flow_Lmin:.2f} L/min, L {r.length_mm:.1f} mm"
    )
    if "hand_tuned" in res.rmse:
        h = res.rmse["hand_tuned"]
        title += f"  (hand-tuned {h.pressure_kPa:.2f}, {h.flow_Lmin:.2f}, {h.length_mm:.1f})"
    fig, _ = six_panel(
        sim,
        trial,
        ps,
        nu,
        title=title,
        t_max=res.window_s[1],
        sim_label="etid fit (exact)",
        extra_sims=extra,
    )
    return save_figure(fig, stem, formats=("png",), close=True)
