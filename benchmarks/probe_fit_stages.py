"""Where one fit's time goes: the wall time of each stage of ``etid fit`` in one process.

    python benchmarks/probe_fit_stages.py tube1_t4

runs ``etid fit --trial <trial> --jobs 1 --force -q`` into a temporary folder with the
stages' functions wrapped by a timer and prints, for each, its calls and total wall time
[s] (inclusive: a stage that calls another counts its time too; the forced starts' continued
runs, ``forced_refine``, include those a run continues itself), then the fit's own total. One
process, so the stages add up to the fit; with ``--jobs 2`` the independent ones overlap.
Also timed: CMA-ES's own bookkeeping (``cma``'s ask and tell, one call each per generation)
and J's computation from the simulator's rows. Then the exact simulator's runs
(``exact.run_batch``) by the innermost stage that asked for them and by step: simulations,
and the wall time inside the simulator [s].
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import cma

from etid import cli
from etid.fitting import events, objective, optimum, shooting
from etid.model import exact

STAGES: tuple[tuple[Any, str, str], ...] = (
    (shooting.ShootingNLP, "__init__", "multiple shooting: build the NLPs"),
    (shooting.ShootingNLP, "solve", "multiple shooting: IPOPT"),
    (events, "forced_screen", "forced screen (short runs at 1 ms)"),
    (events, "forced_refine", "continued forced starts"),
    (optimum, "_free_screen", "free-running screen"),
    (optimum, "one_run", "runs (forced and free-running)"),
    (optimum, "own_switching_refine", "runs refined by their own switching"),
    (optimum, "unseen_search", "thresholds and Lmax searches (runs and last)"),
    (optimum, "local_search", "local searches (runs and last)"),
    (cma.CMAEvolutionStrategy, "ask", "CMA-ES bookkeeping: ask (all runs)"),
    (cma.CMAEvolutionStrategy, "tell", "CMA-ES bookkeeping: tell (all runs)"),
    (objective, "profiled_J", "J from the simulator's rows (objective.profiled_J)"),
)


def _timed(
    f: Callable[..., Any], label: str, wall: Counter, calls: Counter, active: list[str]
) -> Callable[..., Any]:
    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        active.append(label)
        try:
            return f(*args, **kwargs)
        finally:
            active.pop()
            wall[label] += time.perf_counter() - t0
            calls[label] += 1

    return timed


def _counted(
    f: Callable[..., Any], sims: Counter, kernel: Counter, active: list[str]
) -> Callable[..., Any]:
    """``exact.run_batch`` counting its simulations and time by (innermost stage, step)."""

    def counted(P: Any, options: Any, dt: float, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return f(P, options, dt, *args, **kwargs)
        finally:
            key = (active[-1] if active else "other (validation, figure, proposals)", dt)
            sims[key] += len(P)
            kernel[key] += time.perf_counter() - t0

    return counted


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trial", help="a trial id, e.g. tube1_t4")
    args = ap.parse_args(argv)
    wall: Counter = Counter()
    calls: Counter = Counter()
    sims: Counter = Counter()
    kernel: Counter = Counter()
    active: list[str] = []
    for owner, name, label in STAGES:
        setattr(owner, name, _timed(getattr(owner, name), label, wall, calls, active))
    exact.run_batch = _counted(exact.run_batch, sims, kernel, active)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # the fit's summary: not needed here
            rc = cli.main(
                ["fit", "--trial", args.trial, "--jobs", "1", "--force", "-q", "--out-dir", out]
            )
        total = time.perf_counter() - t0
    if rc != 0:
        return rc
    print(f"etid fit --trial {args.trial} --jobs 1: {total:.1f} s (start-up, fit, figure)")
    for _, _, label in STAGES:
        if calls[label]:
            print(f"  {label}: {wall[label]:.1f} s ({calls[label]} calls)")
    print("exact simulator runs by the stage that asked for them:")
    for (label, dt), n in sorted(sims.items(), key=lambda kv: -kernel[kv[0]]):
        print(f"  {label}, step {dt * 1e3:g} ms: {n} simulations, {kernel[label, dt]:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
