"""Probe the global search's forced starts on one trial: the screen's step, and how far the
screen's ranking predicts where a continued forced fit ends.

    python benchmarks/probe_forced_starts.py tube1_t4
    python benchmarks/probe_forced_starts.py benchmarks/out/recovery/rec_wide_2024_01 \
        --fit benchmarks/out/recovery/fits_v12/one-wide/user-rec_wide_2024_01-98e3fac7.json

(a lab trial's id, or a recovery trial's files without suffix and its saved fit, whose options
are used). For each variant of the events (as read; without the last stop where there is one):
the forced screen (:func:`etid.fitting.events.forced_screen`) at
:data:`etid.fitting.optimum.COARSE_DT_S` and at :data:`etid.fitting.optimum.SCREEN_DT_S`, its
wall time, and its ends' J at its own step and at the coarse step, in the same order; then the
``--continue`` best ends of the coarse screen, each continued by
:func:`etid.fitting.events.forced_refine` at the search's budget, with the best J after 1000,
2000, 3000 and 5000 simulations and at the end, and the drag and brake they end at; then the
same continued with its first CMA-ES run at :data:`etid.fitting.optimum.SCREEN_DT_S` (as the
search does), its end J and both wall times.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from bench_recovery import load_recovery_trial

from etid.fitting import events as ev
from etid.fitting import optimum as om
from etid.fitting.objective import ExactObjective
from etid.fitting.options import FitOptions
from etid.fitting.problem import FitProblem, make_problem

CHECKPOINTS = (1000, 2000, 3000, 5000)


def _problem(trial: str, fit: Path | None) -> FitProblem:
    if fit is None:
        from etid.trials import load_trial

        return make_problem(load_trial(trial), FitOptions())
    return load_recovery_trial(Path(trial), fit)[0]


def _continued(obj: ExactObjective, quick: ExactObjective, u: np.ndarray, seed: int) -> str:
    """A screened end continued at the search's budget: best J at each checkpoint; then the
    same with the first run on ``quick``."""
    history: list[tuple[int, float]] = []
    batch, n0 = obj.batch, obj.nfev
    t0 = time.perf_counter()

    def recorded(U: np.ndarray) -> list[float]:
        J = batch(U)
        history.append((obj.nfev - n0, min(J)))
        return J

    obj.batch = recorded  # type: ignore[method-assign]
    try:
        J_end, u_end = ev.forced_refine(obj, u, om.DEFAULT_BUDGET["forced_fevals"], seed)
    finally:
        obj.batch = batch  # type: ignore[method-assign]
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    J_quick, _ = ev.forced_refine(obj, u, om.DEFAULT_BUDGET["forced_fevals"], seed, quick=quick)
    wall_quick = time.perf_counter() - t0
    n = np.array([h[0] for h in history])
    best = np.minimum.accumulate([h[1] for h in history])
    at = [f"{best[n <= k][-1]:.2f}" if np.any(n <= k) else "-" for k in CHECKPOINTS]
    v = obj.values(u_end)
    mech = ", ".join(f"{k} {v[k]:.2g}" for k in ("Kdrag", "K2drag", "Tau_coulomb") if k in v)
    return (
        f"{' '.join(at)} → {J_end:.2f} ({n[-1]} simulations, {wall:.1f} s; {mech}); "
        f"first run at {om.SCREEN_DT_S * 1e3:g} ms → {J_quick:.2f} ({wall_quick:.1f} s)"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trial", help="a lab trial's id, or a recovery trial's files without suffix")
    ap.add_argument("--fit", type=Path, help="the recovery trial's saved fit (its options)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--continue", dest="n_continue", type=int, default=6)
    args = ap.parse_args(argv)
    problem = _problem(args.trial, args.fit)
    budget = om.DEFAULT_BUDGET
    events = ev.find_events(problem)
    variants = [("as read", events)]
    if len(events) > 1 and events.kinds[-1] == ev.STOP:
        variants.append(("without the last stop", events.without_last()))
    base = problem.start_values()
    for name, e in variants:
        obj = ev.forced_objective(problem, base, e, om.COARSE_DT_S)
        print(f"events {name} ({len(e)}):")
        ends = {}
        for dt in (om.COARSE_DT_S, om.SCREEN_DT_S):
            screen_obj = ev.forced_objective(problem, base, e, dt)
            t0 = time.perf_counter()
            ends[dt] = ev.forced_screen(
                screen_obj, budget["screen_starts"], budget["screen_fevals"], args.seed
            )
            wall = time.perf_counter() - t0
            scored = obj.batch([u for _, u in ends[dt]])
            print(
                f"  screen at {dt * 1e3:g} ms ({wall:.1f} s), its ends best first: J at "
                f"{dt * 1e3:g} ms " + " ".join(f"{J:.2f}" for J, _ in ends[dt])
            )
            print(
                f"    the same ends at {om.COARSE_DT_S * 1e3:g} ms "
                + " ".join(f"{J:.2f}" for J in scored)
            )
        print(f"  continued (J at {', '.join(map(str, CHECKPOINTS))} simulations → end):")
        for i, (J, u) in enumerate(ends[om.COARSE_DT_S][: args.n_continue]):
            quick = ev.forced_objective(problem, base, e, om.SCREEN_DT_S)
            line = _continued(obj, quick, u, args.seed + 31 * i)
            print(f"    screen {J:.2f}: {line}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
