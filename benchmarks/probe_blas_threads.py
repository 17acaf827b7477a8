"""Probe: what BLAS threads cost two fits side by side (the reason for
:func:`etid._pool.serial_blas`).

    python benchmarks/probe_blas_threads.py

One continued forced start of tube1_t4 (:func:`etid.fitting.events.forced_refine`, 3000
simulations in its first CMA-ES run) timed alone, then in two processes side by side, each
with OpenBLAS's default threads and with one thread (``threadpoolctl``); the J of each run
(the same in every case).
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context


def refine(one_blas_thread: bool) -> tuple[float, float]:
    """(wall time [s], J) of the forced fit, with BLAS limited to one thread or not."""
    from contextlib import nullcontext

    from etid._pool import serial_blas
    from etid.fitting import events as ev
    from etid.fitting import optimum as om
    from etid.fitting.options import FitOptions
    from etid.fitting.problem import make_problem
    from etid.trials import load_trial

    problem = make_problem(load_trial("tube1_t4"), FitOptions())
    events = ev.find_events(problem)
    base = problem.start_values()
    obj = ev.forced_objective(problem, base, events, om.COARSE_DT_S)
    quick = ev.forced_objective(problem, base, events, om.SCREEN_DT_S)
    u = ev.forced_screen(quick, 1, 100, 0)[0][1]
    with serial_blas() if one_blas_thread else nullcontext():
        t0 = time.perf_counter()
        J, _ = ev.forced_refine(obj, u, 3000, 1)
        return time.perf_counter() - t0, J


def main() -> int:
    ctx = get_context("spawn")
    for one in (False, True):
        label = "one BLAS thread" if one else "default BLAS threads"
        with ProcessPoolExecutor(1, mp_context=ctx) as pool:
            wall, J = pool.submit(refine, one).result()
        print(f"{label}, alone: {wall:.1f} s (J {J:.6f})")
        with ProcessPoolExecutor(2, mp_context=ctx) as pool:
            runs = [f.result() for f in [pool.submit(refine, one) for _ in range(2)]]
        walls = ", ".join(f"{w:.1f} s" for w, _ in runs)
        print(f"{label}, two side by side: {walls} (J {runs[0][1]:.6f}, {runs[1][1]:.6f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
