"""The known truth of a synthetic trial, scored like a fit (:mod:`etid.synthetic`)."""

from __future__ import annotations

from pathlib import Path

from etid.data import Trial
from etid.fitting.options import FitOptions
from etid.fitting.problem import FitProblem, base_parameter_set
from etid.fitting.result import Scores
from etid.model.registry import MODEL_INDEX
from etid.synthetic import read_truth


def truth_scores(
    trial: Trial, truth_path: str | Path, fit_options: FitOptions | None = None
) -> Scores:
    """Exact-simulator RMSE per signal of the truth on a synthetic trial's data, computed like
    a fit's (:meth:`~etid.fitting.problem.FitProblem.exact_scores`: the fit's window, sample
    grid and step ``dt_exact_s``), with the truth's own model options and nuisance values."""
    ps, mo, nu = read_truth(truth_path)
    options = fit_options or FitOptions()
    base = base_parameter_set(trial, mo)
    problem = FitProblem(trial, options, mo, base)
    return problem.exact_scores({**{n: float(ps[n]) for n in MODEL_INDEX}, **nu})
