"""The known truth of a synthetic trial, scored like a fit (:mod:`etid.synthetic`)."""

from __future__ import annotations

from pathlib import Path

from etid.data import Trial
from etid.fitting.options import FitOptions
from etid.fitting.problem import FitProblem, base_parameter_set
from etid.fitting.result import Scores
from etid.model.registry import MODEL_INDEX
from etid.synthetic import read_truth


def truth_problem(
    trial: Trial, truth_path: str | Path, fit_options: FitOptions | None = None
) -> tuple[FitProblem, dict[str, float]]:
    """(problem, decision values) of the truth of a synthetic trial: the fit's window, sample
    grid and step ``dt_exact_s``, with the truth's own model options; the values are the
    truth's parameters and nuisance values."""
    ps, mo, nu = read_truth(truth_path)
    options = fit_options or FitOptions()
    problem = FitProblem(trial, options, mo, base_parameter_set(trial, mo))
    return problem, {**{n: float(ps[n]) for n in MODEL_INDEX}, **nu}


def truth_scores(
    trial: Trial, truth_path: str | Path, fit_options: FitOptions | None = None
) -> Scores:
    """Exact-simulator RMSE per signal of the truth on a synthetic trial's data, computed like
    a fit's (:meth:`~etid.fitting.problem.FitProblem.exact_scores`)."""
    problem, values = truth_problem(trial, truth_path, fit_options)
    return problem.exact_scores(values)
