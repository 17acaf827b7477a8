"""Benchmark: wall time of `etid fit` for one trial and for the nine May 2024 trials.

Run from the repository root: ``python benchmarks/bench_fit.py`` (``--one-only`` skips the
batch). Fits go to a temporary folder (the committed ``fits/`` are untouched; ``--keep DIR``
keeps the batch's), with the default options and ``--force`` semantics. The one trial is the
user's command, ``etid fit --trial ID --force`` in a fresh process (start-up, fit, figure and
JSON), with its default ``--jobs`` (one worker process per core for the independent starts and
runs) and again with ``--jobs 1`` (all in one process; the same result). Prints a markdown
table and writes ``results/fit.txt``.
Targets (issue 3): one trial ≤ 60 s on 2 cores (aim 20 s), all nine ≤ 5 min.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_exact import kernel_ns_per_step

MAY = (
    "tube1_t1",
    "tube1_t2",
    "tube1_t3",
    "tube1_t4",
    "tube2_t1",
    "tube2_t2",
    "tube3_t1",
    "tube3_t2",
    "tube3_t3",
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trial", default="tube1_t2")
    ap.add_argument("--one-only", action="store_true")
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument(
        "--keep",
        type=Path,
        help="write the batch's fits into this folder (default: a temporary one, removed)",
    )
    args = ap.parse_args()

    from etid import __version__
    from etid.fitting.batch import fit_many
    from etid.fitting.options import FitOptions
    from etid.parameter_sets import parameter_set
    from etid.simulate import simulate

    simulate(parameter_set("demo"), t_end=0.1)  # numba: load or compile the kernel first
    gauge = [kernel_ns_per_step()]  # the machine's speed, before and after (bench_exact.py)
    lines = ["# fit benchmark", ""]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        lines += ["| what | wall time [s] | target |", "| --- | ---: | --- |"]
        for jobs, label in ((None, "default --jobs"), (1, "--jobs 1")):
            cmd = [sys.executable, "-m", "etid", "fit", "--trial", args.trial, "--force", "-q"]
            cmd += ["--out-dir", str(out / f"one{jobs or ''}")]
            cmd += [] if jobs is None else ["--jobs", str(jobs)]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            one = time.perf_counter() - t0
            lines.append(
                f"| one trial ({args.trial}), `etid fit --trial {args.trial} --force` "
                f"({label}): start-up, fit, figure | {one:.1f} | ≤ 60 s (aim 20 s) |"
            )
            print(f"one trial {args.trial} ({label}): {one:.1f} s", flush=True)
        if not args.one_only:
            t0 = time.perf_counter()
            summary = fit_many(
                list(MAY),
                FitOptions(),
                out_dir=args.keep or out / "batch",
                force=True,
                jobs=os.cpu_count(),
            )
            batch = time.perf_counter() - t0
            lines.append(
                f"| nine May trials, `etid fit` batch ({os.cpu_count()} processes) "
                f"| {batch:.1f} | ≤ 300 s |"
            )
            lines.append("")
            lines.append(
                "per trial (fit only, in the batch): "
                + ", ".join(f"{r.trial} {r.wall_time_s:.0f} s" for r in summary.itertuples())
            )
    gauge.append(kernel_ns_per_step())
    lines += [
        "",
        "machine speed: the exact kernel's time per step on the golden set (`bench_exact.py`'s "
        f"first row), {gauge[0]:.1f} ns before and {gauge[1]:.1f} ns after",
        "",
        f"environment: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} logical CPUs; Python {platform.python_version()}; "
        f"etid {__version__}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_save:
        path = Path(__file__).parent / "results" / "fit.txt"
        path.parent.mkdir(exist_ok=True)
        path.write_text(text)


if __name__ == "__main__":
    main()
