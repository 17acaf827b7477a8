"""The figure page of a diagnosis (``fits/<trial>.diagnose.png`` and
``fits/<trial>.diagnose-residuals.png``): the six panels before and after the selected
effects, the residuals over time coloured by the model's mode, and the pressure–flow plane
coloured by the residual."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from etid.diagnose.residuals import UNITS
from etid.diagnose.result import DiagnoseResult
from etid.fitting.problem import base_parameter_set
from etid.model.options import ModelOptions
from etid.model.registry import REGISTRY
from etid.model.sensors import nuisance_values, reexpress
from etid.report.figures.six_panel import save_figure, six_panel
from etid.simulate import simulate

MODE_COLORS = {
    "growing + taut": "tab:green",
    "growing + slack": "tab:olive",
    "stuck + taut": "tab:red",
    "stuck + slack": "tab:purple",
}
SIGNALS = ("pressure", "flow", "length")


def _model(res: DiagnoseResult, trial: Any, which: str):
    spec = res.baseline if which == "baseline" else res.final_model
    values = res.baseline_values if which == "baseline" else res.final_values
    options = ModelOptions.from_dict(spec["options"])
    base = base_parameter_set(trial, options)
    model = {k: v for k, v in {**spec["fixed"], **values}.items() if REGISTRY[k].in_model}
    nu = nuisance_values(
        {k: v for k, v in {**spec["fixed"], **values}.items() if not REGISTRY[k].in_model}
    )
    return base.with_values(name=f"diagnosis {which}", **model), options, nu


def diagnose_figure(res: DiagnoseResult, trial: Any, stem: Path) -> list[Path]:
    """Both figures of a diagnosis; returns the paths written."""
    return [*before_after(res, trial, stem), *residual_figure(res, Path(f"{stem}-residuals"))]


def before_after(res: DiagnoseResult, trial: Any, stem: Path) -> list[Path]:
    """The six panels of the final model, the baseline overlaid (in the final's conventions)."""
    ps_f, opt_f, nu_f = _model(res, trial, "final")
    ps_b, opt_b, nu_b = _model(res, trial, "baseline")
    t_end = res.settings.get("t_end_s", 8.0)
    sim_f = simulate(ps_f, t_end=t_end - nu_f["t_start"], options=opt_f)
    sim_b = simulate(ps_b, t_end=t_end - nu_b["t_start"], options=opt_b)
    extra = [("baseline", reexpress(sim_b, nu_b, nu_f, ps_b["Patm"]))]
    rb, rf = res.rmse["baseline"], res.rmse["final"]
    sel = ", ".join(s["effect"] for s in res.selected) or "nothing selected"
    title = (
        f"diagnosis: {res.verdict} ({sel}) · RMSE P {rb['pressure']:.2f}→{rf['pressure']:.2f} "
        f"kPa, flow {rb['flow']:.3f}→{rf['flow']:.3f} L/min, L {rb['length']:.1f}→"
        f"{rf['length']:.1f} mm"
    )
    fig, _ = six_panel(
        sim_f,
        trial,
        ps_f,
        nu_f,
        title=title,
        t_max=t_end,
        sim_label="final model (exact)",
        extra_sims=extra,
    )
    return save_figure(fig, stem, formats=("png",), close=True)


def residual_figure(res: DiagnoseResult, stem: Path) -> list[Path]:
    """Residuals over time coloured by mode (baseline and final, fitted and held-out samples),
    and the pressure–flow plane of the data coloured by the baseline's pressure residual."""
    fig, axes = plt.subplots(4, 2, figsize=(13, 12), constrained_layout=True)
    for col, which in enumerate(("baseline", "final")):
        f = res.frames.get(which)
        if f is None or not len(f):
            continue
        for row, s in enumerate(SIGNALS):
            ax = axes[row, col]
            unit, k = UNITS[s]
            for mode, part in f.groupby("mode"):
                fitted = part["fitted"].astype(bool)
                ax.plot(
                    part["t"][fitted],
                    part[f"{s}_resid"][fitted] * k,
                    ".",
                    ms=3,
                    color=MODE_COLORS.get(mode, "k"),
                    label=mode,
                )
                ax.plot(
                    part["t"][~fitted],
                    part[f"{s}_resid"][~fitted] * k,
                    "x",
                    ms=3,
                    color=MODE_COLORS.get(mode, "k"),
                )
            ax.axhline(0.0, color="0.6", lw=0.8)
            ax.set_ylabel(f"{s} residual, model − data [{unit}]")
            ax.set_title(f"{which}: {res.words[which][s]}", fontsize=7, wrap=True)
            if row == 0:
                ax.legend(fontsize=7, loc="best", title="mode (x: held out)", title_fontsize=7)
        axes[2, col].set_xlabel("data time [s]")
    for col, which in enumerate(("baseline", "final")):
        f = res.frames.get(which)
        ax = axes[3, col]
        if f is None or not len(f):
            continue
        kP, kf = UNITS["pressure"][1], UNITS["flow"][1]
        r = f["pressure_resid"].to_numpy() * kP
        lim = float(np.nanpercentile(np.abs(r), 98)) or 1.0
        sc = ax.scatter(
            f["pressure_data"] * kP,
            f["flow_data"] * kf,
            c=r,
            cmap="coolwarm",
            vmin=-lim,
            vmax=lim,
            s=8,
        )
        ax.plot(
            f["pressure_model"] * kP, f["flow_model"] * kf, "-", color="0.3", lw=0.6, label="model"
        )
        ax.set_xlabel("pressure, gauge [kPa]")
        ax.set_ylabel("flow as logged [L/min]")
        ax.set_title(f"{which}: pressure–flow plane, colour = pressure residual [kPa]", fontsize=8)
        ax.legend(fontsize=7)
        fig.colorbar(sc, ax=ax)
    fig.suptitle(f"{res.trial_id}: where the gap lies (verdict {res.verdict})", fontsize=11)
    return save_figure(fig, stem, formats=("png",), close=True)
