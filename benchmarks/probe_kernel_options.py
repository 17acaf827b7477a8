"""Probe: what the exact kernel gains from being compiled for one set of model options.

    python benchmarks/probe_kernel_options.py              # tube1_t4's options and start
    python benchmarks/probe_kernel_options.py --trial tube3_t1 --repeats 400
    python benchmarks/probe_kernel_options.py --fit generic --out-dir a &
    python benchmarks/probe_kernel_options.py --fit specialised --out-dir b   # side by side

A fit's exact runs use the kernels compiled for its model options
(:func:`etid.model.exact._specialised`: :func:`~etid.model.exact._run`'s own bytecode with
the trial's :class:`~etid.model.options.OptionVector` frozen as a constant, which the
compiler folds). Here both kernels run the trial's own start (``make_problem``'s base
parameters) over its window at 0.5 ms, the continued forced starts' step, recording at the
data's samples; printed: the median and the 10–90 % range of the time ratio
(specialised / generic, the two calls alternated so that the machine's drift cancels), the
time the specialised kernel took to compile or load from numba's cache, and whether the rows
agree to the last bit.

With ``--fit``, one whole fit instead, ``etid fit --trial <trial> --jobs 1 --force`` in this
process, with the specialised kernels as etid uses them (``specialised``) or with the generic
ones in their place (``generic``, the code before they landed): printed, the fit's wall time
and the time inside each kernel. Run the two side by side on the 2 cores so that both see
the same machine, then compare the fits' J and exact RMSE
(``python scripts/compare_fits.py a/<trial>.json b/<trial>.json``). No timing target: the
batch's target is ``benchmarks/bench_fit.py``'s.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time
from typing import Any

import numpy as np

from etid.fitting.problem import make_problem
from etid.model import exact
from etid.simulate import n_steps_for
from etid.trials import load_trial

DT_S = 5e-4
KERNELS = ("run", "serial batch", "parallel batch")
"""The kernels :func:`etid.model.exact._specialised` returns, in its order."""


def _fit(trial: str, mode: str, out_dir: str) -> int:
    """One fit with the kernels specialised or generic (see the module docstring)."""
    from etid import cli

    inside: dict[str, float] = {}
    generic = (exact._run, exact._run_serial_each, exact._run_batch_each)
    specialised = exact._specialised

    def kernels(o: Any) -> tuple:
        chosen = specialised(o) if mode == "specialised" else generic
        return tuple(_timed(name, k, inside) for name, k in zip(KERNELS, chosen, strict=True))

    exact._specialised = kernels
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # the fit's summary: compare_fits.py
            rc = cli.main(
                ["fit", "--trial", trial, "--jobs", "1", "--force", "-q", "--out-dir", out_dir]
            )
    finally:
        exact._specialised = specialised
    wall = time.perf_counter() - t0
    times = ", ".join(f"{k} {v:.1f} s" for k, v in inside.items())
    print(f"{trial}, kernels {mode}: fit {wall:.1f} s; inside the kernels: {times}")
    return rc


def _timed(name: str, kernel: Any, inside: dict[str, float]) -> Any:
    """``kernel``, its wall time added to ``inside[name]``."""

    def timed(*args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return kernel(*args)
        finally:
            inside[name] = inside.get(name, 0.0) + time.perf_counter() - t0

    timed.py_func = kernel.py_func  # what exact's compile notice reads
    timed.signatures = kernel.signatures or [None]
    return timed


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

    kernel = exact._specialised(o)[0]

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
        f"{len(rec)} rows; specialised kernel compiled or loaded in {compile_s:.1f} s"
    )
    print(
        f"time specialised / generic: median {np.median(ratio):.3f} (10-90 %: {lo:.3f}-{hi:.3f}), "
        f"{args.repeats} alternated pairs"
    )
    print(
        "rows identical to the last bit"
        if same
        else f"rows differ from the generic kernel's (largest relative difference {diff:.1e})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
