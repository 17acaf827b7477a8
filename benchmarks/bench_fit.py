"""Benchmark: wall time of `etid fit` for one trial and for the nine May 2024 trials.

Run from the repository root: ``python benchmarks/bench_fit.py`` (``--one-only`` skips the
batch). Fits go to a temporary folder (the committed ``fits/`` are untouched), with the default
options and ``--force`` semantics. Prints a markdown table and writes ``results/fit.txt``.
Targets (issue 3): one trial ≤ 60 s on 2 cores (aim 20 s), all nine ≤ 5 min.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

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
    args = ap.parse_args()

    from etid import __version__
    from etid.fitting.batch import fit_and_save, fit_many
    from etid.fitting.options import FitOptions
    from etid.parameter_sets import parameter_set
    from etid.simulate import simulate
    from etid.trials import load_trial

    simulate(parameter_set("demo"), t_end=0.1)  # numba: load or compile the kernel first
    lines = ["# fit benchmark", ""]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        trial = load_trial(args.trial)
        t0 = time.perf_counter()
        res, _, _ = fit_and_save(trial, FitOptions(), out_dir=out, force=True)
        one = time.perf_counter() - t0
        lines += [
            "| what | wall time [s] | target |",
            "| --- | ---: | --- |",
            f"| one trial ({args.trial}), fit + figure | {one:.1f} | ≤ 60 s (aim 20 s) |",
        ]
        print(f"one trial {args.trial}: {one:.1f} s (fit {res.wall_time_s:.1f} s)", flush=True)
        if not args.one_only:
            t0 = time.perf_counter()
            summary = fit_many(
                list(MAY), FitOptions(), out_dir=out / "batch", force=True, jobs=os.cpu_count()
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
    lines += [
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
