"""Probe whether multiple shooting's first stage stops at iteration 0 because of its RK4 step.

    python benchmarks/probe_shooting_step.py benchmarks/out/recovery/rec_table_2024_04 \
        --split housing --steps 10 2.5

(a trial's files without suffix, as ``benchmarks/bench_recovery.py`` writes them). Builds the
fit's problem (two compartments, the split given), takes the fit's screened starts and solves
the first continuation stage from each, once per maximum RK4 step [ms]; prints IPOPT's status
and iterations per start. With the housing split the tube alone is a compartment whose gas
settles in a few milliseconds (ET_Res·V_et(L0)/P), which explicit RK4 steps of 10 ms may not
follow.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from etid.data import read_recording
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem
from etid.fitting.shooting import ShootingNLP, initial_states
from etid.fitting.starts import screen
from etid.model.smooth import Smoothing


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stem", type=Path, help="the trial's files without suffix (.csv, .toml)")
    ap.add_argument("--split", default="housing", choices=("housing", "supply_line"))
    ap.add_argument("--steps", type=float, nargs="+", default=[10.0, 2.5], help="[ms]")
    args = ap.parse_args(argv)
    trial = read_recording(args.stem.with_suffix(".csv"), rig=args.stem.with_suffix(".toml"))
    opts = FitOptions(compartments=2, split=args.split)
    problem = make_problem(trial, opts)
    starts = [v for _, v in screen(problem, np.random.default_rng(opts.seed))[: opts.n_starts]]
    smoothing, tau, _, iterations = opts.stages[0]
    for step_ms in args.steps:
        nlp = ShootingNLP(problem, Smoothing(smoothing, tau), step_ms * 1e-3, iterations)
        out = []
        for i, start in enumerate(starts):
            X0 = initial_states(problem, nlp.model, start, from_measurements=bool(i % 2))
            r = nlp.solve(start, X0)
            out.append(f"{r.status} in {r.iterations} it")
        print(f"{args.stem.name}, max RK4 step {step_ms:g} ms: " + "; ".join(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
