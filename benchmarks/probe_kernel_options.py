"""Probe: what the exact kernel would gain if it were compiled for one set of model options.

    python benchmarks/probe_kernel_options.py              # tube1_t4's options and start
    python benchmarks/probe_kernel_options.py --trial tube3_t1 --repeats 400

The kernel (:func:`etid.model.exact._run`) reads the model options at run time, so every
option's branch is taken or skipped at each step. Here the same code (its own bytecode, not a
copy) is compiled a second time with the options frozen as constants: numba inlines it into a
wrapper that passes the trial's :class:`~etid.model.options.OptionVector` as a global, which
the compiler folds. Both kernels run the trial's own start (``make_problem``'s base
parameters) over its window at 0.5 ms, the continued forced starts' step, recording at the
data's samples; printed: the median and the 10–90 % range of the time ratio
(specialised / generic, the two calls alternated so that the machine's drift cancels), and
whether the rows agree to the last bit. No timing target: it measures a lever of the batch's
speed (``benchmarks/bench_fit.py``), which the fits do not use yet.
"""

from __future__ import annotations

import argparse
import time
import types

import numba
import numpy as np

from etid.fitting.problem import make_problem
from etid.model import exact
from etid.simulate import n_steps_for
from etid.trials import load_trial

DT_S = 5e-4


def specialised_kernel(options: object) -> numba.core.registry.CPUDispatcher:
    """``exact._run`` compiled with ``options`` (an OptionVector) as a constant."""
    generic = exact._run.py_func
    inline = numba.njit(inline="always", fastmath=exact.FASTMATH, error_model="numpy")(
        types.FunctionType(generic.__code__, generic.__globals__, "_run_inline")
    )
    frozen = {"kernel": inline, "OPTIONS": options}

    def run(p, L_tab, R_tab, dt, n_steps, rec_steps, out, toggles, release):
        return kernel(p, OPTIONS, L_tab, R_tab, dt, n_steps, rec_steps, out, toggles, release)  # noqa: F821

    wrapper = types.FunctionType(run.__code__, {**globals(), **frozen}, "run_specialised")
    return numba.njit(fastmath=exact.FASTMATH, error_model="numpy")(wrapper)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trial", default="tube1_t4", help="a trial id (its options and start)")
    ap.add_argument("--repeats", type=int, default=300, help="alternated pairs of runs")
    args = ap.parse_args(argv)

    problem = make_problem(load_trial(args.trial))
    opts = problem.model_options
    o = opts.encoded()
    L_tab, R_tab = opts.radius_arrays()
    p = np.ascontiguousarray(problem.base.model_vector(), float)
    n = n_steps_for(float(problem.t[-1]), DT_S)
    rec = np.unique(np.round(problem.t / DT_S).astype(np.int64))
    none = exact.NO_SCHEDULE
    generic_rows = np.zeros((len(rec), exact.N_COLUMNS))
    special_rows = np.zeros_like(generic_rows)

    def generic() -> None:
        exact._run(p, o, L_tab, R_tab, DT_S, n, rec, generic_rows, none, 0)

    kernel = specialised_kernel(o)

    def special() -> None:
        kernel(p, L_tab, R_tab, DT_S, n, rec, special_rows, none, 0)

    generic()
    t0 = time.perf_counter()
    special()
    compile_s = time.perf_counter() - t0
    ratio = np.empty(args.repeats)
    for i in range(args.repeats):
        t0 = time.perf_counter()
        generic()
        t1 = time.perf_counter()
        special()
        ratio[i] = (time.perf_counter() - t1) / (t1 - t0)
    same = np.array_equal(generic_rows, special_rows, equal_nan=True)
    diff = np.nanmax(np.abs(generic_rows - special_rows) / (np.abs(generic_rows) + 1e-300))
    lo, hi = np.percentile(ratio, [10, 90])
    print(
        f"{args.trial} ({o.compartments} compartments), {n} steps at {DT_S * 1e3:g} ms, "
        f"{len(rec)} rows; specialised kernel compiled in {compile_s:.1f} s"
    )
    print(
        f"time specialised / generic: median {np.median(ratio):.3f} (10-90 %: {lo:.3f}-{hi:.3f}), "
        f"{args.repeats} alternated pairs"
    )
    print(
        "rows identical to the last bit"
        if same
        else f"rows differ (largest relative difference {diff:.1e}): the runs would change"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
