"""J and exact-simulator RMSE of two saved fits' values on the first fit's problem.

    python scripts/compare_fits.py fits/tube1_t2.json old.json

e.g. with ``git show 72a427d:fits/tube1_t2.json > old.json`` (the shooting-only fit of
tube1_t2): the second fit's free and nuisance values are put into the first fit's problem
(same data, options and noise levels), and both are scored by the profiled likelihood J
(lower is better, :mod:`etid.fitting.objective`) at the fit's step and by the RMSE per signal.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from etid.fitting.objective import ExactObjective
from etid.fitting.problem import problem_from_result
from etid.fitting.result import FitResult
from etid.trials import load_trial


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fit", type=Path, help="the fit whose problem is used (JSON)")
    ap.add_argument("other", type=Path, help="the fit whose values are scored on it (JSON)")
    args = ap.parse_args(argv)
    first = FitResult.load(args.fit)
    problem = problem_from_result(first, load_trial(first.trial_id))
    base = {**first.parameters, **first.nuisance}
    obj = ExactObjective(problem, base)
    for path in (args.fit, args.other):
        res = FitResult.load(path)
        given = {**res.parameters, **res.nuisance}
        values = {**base, **{k: v for k, v in given.items() if k in obj.names}}
        J, full = obj.full_values(values)
        rmse = problem.exact_scores(full).as_dict()
        print(f"{path}: J {J:.2f}; RMSE " + ", ".join(f"{k} {v:.4g}" for k, v in rmse.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
