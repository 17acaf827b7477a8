"""Probe: what the exact kernel would gain if it were compiled for one set of model options.

    python benchmarks/probe_kernel_options.py              # tube1_t4's options and start
    python benchmarks/probe_kernel_options.py --trial tube3_t1 --repeats 400
    python benchmarks/probe_kernel_options.py --fit generic --out-dir a &
    python benchmarks/probe_kernel_options.py --fit specialised --out-dir b   # side by side

The kernel (:func:`etid.model.exact._run`) reads the model options at run time, so every
option's branch is taken or skipped at each step. Here the same code (its own bytecode, not a
copy) is compiled a second time with the options frozen as constants: numba inlines it into a
wrapper that passes the trial's :class:`~etid.model.options.OptionVector` as a global, which
the compiler folds. Both kernels run the trial's own start (``make_problem``'s base
parameters) over its window at 0.5 ms, the continued forced starts' step, recording at the
data's samples; printed: the median and the 10–90 % range of the time ratio
(specialised / generic, the two calls alternated so that the machine's drift cancels), and
whether the rows agree to the last bit.

With ``--fit``, one whole fit instead, ``etid fit --trial <trial> --jobs 1 --force`` in this
process, with the exact kernels as they are (``generic``) or replaced, for the trial's
options, by specialised ones (``specialised``; the batch kernels' own bytecode calling the
specialised single run; compiled before the fit starts, not cached): printed, the fit's
wall time, the compile time and the time inside each kernel. Run the two side by side on the
2 cores so that both see the same machine, then compare the fits' J and exact RMSE
(``python scripts/compare_fits.py a/<trial>.json b/<trial>.json``). No timing target: it
measures a lever of the batch's speed (``benchmarks/bench_fit.py``), which the fits do not use
yet.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time
import types
from typing import Any

import numba
import numpy as np

from etid.fitting.problem import make_problem
from etid.model import exact
from etid.simulate import n_steps_for
from etid.trials import load_trial

DT_S = 5e-4


def _jit(f: types.FunctionType, parallel: bool = False) -> Any:
    return numba.njit(parallel=parallel, fastmath=exact.FASTMATH, error_model="numpy")(f)


def specialised_kernel(options: object) -> Any:
    """``exact._run`` compiled with ``options`` (an OptionVector) as a constant; called like
    ``exact._run`` (its ``o`` argument is ignored)."""
    generic = exact._run.py_func
    inline = numba.njit(inline="always", fastmath=exact.FASTMATH, error_model="numpy")(
        types.FunctionType(generic.__code__, generic.__globals__, "_run_inline")
    )
    frozen = {"kernel": inline, "OPTIONS": options}

    def run(p, o, L_tab, R_tab, dt, n_steps, rec_steps, out, toggles, release):
        return kernel(p, OPTIONS, L_tab, R_tab, dt, n_steps, rec_steps, out, toggles, release)  # noqa: F821

    return _jit(types.FunctionType(run.__code__, {**globals(), **frozen}, "run_specialised"))


BATCH_KERNELS = {"_run_batch": True, "_run_batch_each": True, "_run_serial_each": False}
"""exact's batch kernels (name: parallel), rebuilt on the specialised single run."""


def specialised_kernels(options: object) -> dict[str, Any]:
    """``exact``'s kernels for ``options``: the single run and the batch kernels, their own
    bytecode with ``_run`` bound to the specialised run."""
    one = specialised_kernel(options)
    kernels = {"_run": one}
    for name, parallel in BATCH_KERNELS.items():
        f = getattr(exact, name).py_func
        g = {**f.__globals__, "_run": one}
        kernels[name] = _jit(types.FunctionType(f.__code__, g, name), parallel)
    return kernels


def _fit(trial: str, mode: str, out_dir: str) -> int:
    """One fit with the kernels generic or specialised (see the module docstring)."""
    from etid import cli

    options = make_problem(load_trial(trial)).model_options
    o = options.encoded()
    inside: dict[str, float] = {}
    t_compile = 0.0
    special = specialised_kernels(o) if mode == "specialised" else {}
    if special:
        t0 = time.perf_counter()
        _warm_up(special, options)
        t_compile = time.perf_counter() - t0
    for name in ("_run", *BATCH_KERNELS):
        generic = getattr(exact, name)
        setattr(exact, name, _timed(name, generic, special.get(name), o, inside))
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):  # the fit's summary: compare_fits.py
        rc = cli.main(
            ["fit", "--trial", trial, "--jobs", "1", "--force", "-q", "--out-dir", out_dir]
        )
    wall = time.perf_counter() - t0
    kernels = ", ".join(f"{k.lstrip('_')} {v:.1f} s" for k, v in inside.items())
    extra = f" (compiled before it in {t_compile:.0f} s)" if special else ""
    print(f"{trial}, kernels {mode}: fit {wall:.1f} s{extra}; inside the kernels: {kernels}")
    return rc


def _timed(name: str, generic: Any, special: Any, o: object, inside: dict[str, float]) -> Any:
    """A stand-in for kernel ``name``: the specialised kernel for the options ``o`` (if
    any), else the generic one, its wall time added to ``inside[name]``."""

    def kernel(*args: Any) -> Any:
        f = special if special is not None and args[1] == o else generic
        t0 = time.perf_counter()
        try:
            return f(*args)
        finally:
            inside[name] = inside.get(name, 0.0) + time.perf_counter() - t0

    kernel.__name__ = name
    kernel.signatures = generic.signatures or [None]  # exact's compile notice: not needed
    return kernel


def _warm_up(kernels: dict[str, Any], options: Any) -> None:
    """Compile each specialised kernel for the argument types ``exact`` passes."""
    o = options.encoded()
    L_tab, R_tab = options.radius_arrays()
    from etid.parameter_sets import parameter_set

    p = np.ascontiguousarray(parameter_set("demo").model_vector(), float)
    P = np.ascontiguousarray(np.vstack([p, p]))
    rec = np.zeros((2, 3), np.int64)
    n = np.full(2, 5, np.int64)
    out = np.zeros((2, 3, exact.N_COLUMNS))
    T = np.zeros((2, 0), np.int64)
    R = np.zeros(2, np.int64)
    kernels["_run"](p, o, L_tab, R_tab, 1e-3, 5, rec[0], out[0], exact.NO_SCHEDULE, 0)
    kernels["_run_serial_each"](P, o, L_tab, R_tab, 1e-3, n, rec, out, T, R)
    kernels["_run_batch_each"](P, o, L_tab, R_tab, 1e-3, n, rec, out, T, R)
    kernels["_run_batch"](P, o, L_tab, R_tab, 1e-3, 5, np.ascontiguousarray(rec[0]), out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trial", default="tube1_t4", help="a trial id (its options and start)")
    ap.add_argument("--repeats", type=int, default=300, help="alternated pairs of runs")
    ap.add_argument("--fit", choices=("generic", "specialised"), help="time a whole fit")
    ap.add_argument("--out-dir", default="probe-kernel-fits", help="the fit's folder (--fit)")
    args = ap.parse_args(argv)
    if args.fit:
        return _fit(args.trial, args.fit, args.out_dir)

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
        kernel(p, o, L_tab, R_tab, DT_S, n, rec, special_rows, none, 0)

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
