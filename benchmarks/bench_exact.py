"""Benchmark of the exact hybrid simulator (etid.model.exact, numba).

Run from the repository root, in the project's environment::

    . /work/venv/bin/activate
    python benchmarks/bench_exact.py              # 300 repeats, writes benchmarks/results/exact.txt
    python benchmarks/bench_exact.py --repeats 1000 --no-save

What it measures, on the golden set ``2comp_set8`` (``evtmod-reference/``; the built-in ``demo``
set when the lab's data is absent), 8 s of model time at dt = 2.5e-4 s (32 000 steps),
recording every 10th step like the golden files:

- wall time per run (median and 10th percentile over ``--repeats`` runs, after a warm-up that
  compiles or loads the kernels) of the bare kernel (``exact._run`` into a preallocated array),
  of ``exact.run`` (allocation and option encoding) and of ``etid.simulate`` (the DataFrame);
- the speed-up against the reference implementation's 0.13 s for the same run;
- batch throughput: ``simulate_batch`` of 64 parameter sets (numba ``prange`` over the sets)
  against 64 sequential ``simulate`` calls, in runs per second;
- memory: the Python-side peak of one ``simulate`` call (tracemalloc, which numpy reports to)
  and the process's peak resident set size (``resource``).

The output (a short markdown table and the environment) is printed and, unless ``--no-save``,
written to ``benchmarks/results/exact.txt`` (overwritten).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np
from _report import environment, publish

from etid.errors import DataNotFoundError
from etid.model import exact
from etid.model.registry import FREE_NAMES, REGISTRY
from etid.parameter_sets import ParameterSet, parameter_set, read_parameter_file
from etid.simulate import n_steps_for, recorded_steps, simulate, simulate_batch

T_END_S = 8.0
DT_S = 2.5e-4
RECORD_EVERY = 10
REFERENCE_S = 0.13  # the author's reference implementation, same run (as reported)
BATCH_SIZE = 64
RESULTS = Path(__file__).resolve().parent / "results" / "exact.txt"


def load_set() -> tuple[ParameterSet, str]:
    """The golden set 2comp_set8 (with its dt checked against index.json), else the demo."""
    from etid import paths

    try:
        ref = paths.reference_dir()
    except DataNotFoundError:
        return parameter_set("demo"), "demo (built-in; lab data not found)"
    index = json.loads((ref / "index.json").read_text())
    entry = index["2comp_set8"]
    assert entry["dt"] == DT_S and entry["every_nth_step"] == RECORD_EVERY
    return read_parameter_file(ref / "2comp_set8.params.json"), "2comp_set8 (golden)"


def time_runs(fn, repeats: int) -> np.ndarray:
    """Wall time of each call, s."""
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def kernel_call(ps: ParameterSet) -> tuple[Callable[[], int], int]:
    """One call of the kernel on ``ps`` as this benchmark times it (8 s at ``DT_S``, every
    ``RECORD_EVERY``-th step recorded), and its number of steps."""
    opts = ps.options("evtmod")
    n = n_steps_for(T_END_S, DT_S)
    rec = recorded_steps(n, DT_S, RECORD_EVERY)
    p = np.ascontiguousarray(ps.model_vector())
    o = opts.encoded()
    L_tab, R_tab = opts.radius_arrays()
    out = np.zeros((len(rec), exact.N_COLUMNS))
    return lambda: exact._run(p, o, L_tab, R_tab, DT_S, n, rec, out, exact.NO_SCHEDULE, 0), n


def kernel_ns_per_step(repeats: int = 200) -> float:
    """The kernel's median time per step [ns] on the golden set (the first row of this
    benchmark's table): a gauge of the machine's speed for the other benchmarks."""
    run, n = kernel_call(load_set()[0])
    run()
    return float(np.median(time_runs(run, repeats))) * 1e9 / n


def batch_sets(ps: ParameterSet, n: int, seed: int = 0) -> list[ParameterSet]:
    """n variants of ``ps``: free parameters drawn inside Table 1's bounds."""
    rng = np.random.default_rng(seed)
    sets = []
    for _ in range(n):
        vals = {k: float(rng.uniform(*REGISTRY[k].bounds)) for k in FREE_NAMES}
        sets.append(ps.with_values(**vals))
    return sets


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=300, help="timed runs per variant (≥ 200)")
    ap.add_argument("--batch-repeats", type=int, default=20)
    ap.add_argument("--no-save", action="store_true", help="print only")
    args = ap.parse_args(argv)
    if args.repeats < 200:
        ap.error("--repeats must be at least 200")

    ps, label = load_set()
    opts = ps.options("evtmod")
    kernel, n = kernel_call(ps)
    rec = recorded_steps(n, DT_S, RECORD_EVERY)
    p = np.ascontiguousarray(ps.model_vector())

    # warm-up: compile (or load from numba's cache) and touch every code path once
    t0 = time.perf_counter()
    kernel()
    first_s = time.perf_counter() - t0
    simulate(ps, t_end=T_END_S, dt=DT_S, record_every=RECORD_EVERY)
    sets = batch_sets(ps, BATCH_SIZE)
    simulate_batch(sets, t_end=T_END_S, dt=DT_S, record_every=RECORD_EVERY)

    timings = {
        "kernel (`exact._run`)": time_runs(kernel, args.repeats),
        "`exact.run`": time_runs(lambda: exact.run(p, opts, DT_S, n, rec), args.repeats),
        "`etid.simulate`": time_runs(
            lambda: simulate(ps, t_end=T_END_S, dt=DT_S, record_every=RECORD_EVERY),
            args.repeats,
        ),
    }
    batch = time_runs(
        lambda: simulate_batch(sets, t_end=T_END_S, dt=DT_S, record_every=RECORD_EVERY),
        args.batch_repeats,
    )
    sequential = time_runs(
        lambda: [simulate(s, t_end=T_END_S, dt=DT_S, record_every=RECORD_EVERY) for s in sets],
        max(3, args.batch_repeats // 4),
    )

    tracemalloc.start()
    simulate(ps, t_end=T_END_S, dt=DT_S, record_every=RECORD_EVERY)
    _, peak_one = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    simulate_batch(sets, t_end=T_END_S, dt=DT_S, record_every=RECORD_EVERY)
    _, peak_batch = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    maxrss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux

    lines = [
        "# exact simulator benchmark",
        "",
        f"set: {label}; preset evtmod; {T_END_S:g} s at dt = {DT_S:g} s ({n} steps), "
        f"every {RECORD_EVERY}th step recorded ({len(rec)} rows)",
        f"first call (compile or cache load): {first_s * 1e3:.0f} ms; "
        f"{args.repeats} timed runs each",
        "",
        "| variant | median [ms] | p10 [ms] | ns/step | speed-up vs 0.13 s |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for name, t in timings.items():
        med, p10 = np.median(t), np.percentile(t, 10)
        lines.append(
            f"| {name} | {med * 1e3:.3f} | {p10 * 1e3:.3f} | {med / n * 1e9:.0f} | "
            f"{REFERENCE_S / med:,.0f}× |"
        )
    b_med, s_med = np.median(batch), np.median(sequential)
    lines += [
        "",
        f"| batch of {BATCH_SIZE} sets | median [ms] | runs/s |",
        "| --- | ---: | ---: |",
        f"| `simulate_batch` ({numba.get_num_threads()} numba threads) | {b_med * 1e3:.1f} | "
        f"{BATCH_SIZE / b_med:,.0f} |",
        f"| {BATCH_SIZE} × `simulate`, sequential | {s_med * 1e3:.1f} | "
        f"{BATCH_SIZE / s_med:,.0f} |",
        "",
        "| memory | MiB |",
        "| --- | ---: |",
        f"| one `simulate`, Python-side peak (tracemalloc) | {peak_one / 2**20:.2f} |",
        f"| `simulate_batch` of {BATCH_SIZE}, Python-side peak (tracemalloc) | "
        f"{peak_batch / 2**20:.2f} |",
        f"| process peak RSS (resource) | {maxrss_mib:.0f} |",
        "",
        environment({"numba": numba.__version__}),
        "reference time 0.13 s: the author's implementation of the same 8 s run, as reported "
        "(not re-measured here)",
    ]
    return publish(lines, RESULTS, save=not args.no_save)


if __name__ == "__main__":
    main()
