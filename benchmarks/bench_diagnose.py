"""Benchmark: the diagnosis checked on synthetic trials whose effect is withheld.

Run from the repository root: ``python benchmarks/bench_diagnose.py [--seed N] [--fast]``.
The same as ``etid diagnose --benchmark``: every benchmarked library effect once at a random
plausible magnitude, controls with no effect, and effects outside the library (a sinusoidal
supply disturbance, a pressure-sensor non-linearity, a length error once per reel turn), each
written in the lab's CSV format and diagnosed through ``--data``/``--rig``. Cases go to a
folder (default a temporary one; resumable with ``--folder``); the summary — confusion matrix,
top-1 accuracy, false alarms, outside effects ``unexplained``, magnitude error, shrink, wall
time — is printed and written to ``results/diagnose.md``. Targets (issue 9): top-1 ≥ 90 % in
the library, ≤ 10 % false alarms, ≥ 75 % of outside effects ``unexplained``; one trial
≤ 3 min on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import pandas as pd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fast", action="store_true", help="the quick-look search settings")
    ap.add_argument("--folder", help="where the cases go (resumable)")
    ap.add_argument("--controls", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument(
        "--rounds", type=int, default=None, help="selection rounds (1: only the verdict's)"
    )
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument(
        "--only", help="comma-separated case names (e.g. leak_0,control_1): a subset, same seeds"
    )
    ap.add_argument("--out", default="diagnose.md", help="results file name in benchmarks/results/")
    ap.add_argument(
        "--rescore",
        action="store_true",
        help="saved cases (--folder) get the current verdict rule's verdict, without refitting",
    )
    args = ap.parse_args()

    from etid import __version__
    from etid.diagnose.benchmark import DURATION_S, run_benchmark
    from etid.diagnose.run import Settings

    kw = {"t_end_s": DURATION_S, "transfer": False, "seed": args.seed, "jobs": args.jobs}
    if args.rounds:
        kw["max_rounds"] = args.rounds
    settings = Settings.fast(**kw) if args.fast else Settings(**kw)
    folder = Path(args.folder) if args.folder else Path(tempfile.mkdtemp(prefix="etid-bench-"))
    t0 = time.perf_counter()
    only = args.only.split(",") if args.only else None
    out = run_benchmark(
        folder,
        args.seed,
        settings,
        controls=args.controls,
        progress=print,
        only=only,
        rescore=args.rescore,
    )
    wall = time.perf_counter() - t0
    text = results_markdown(out, args, wall, __version__)
    print(text)
    if not args.no_save:
        path = Path(__file__).parent / "results" / args.out
        path.write_text(text)
        print(f"wrote {path}")


def results_markdown(out: dict, args, wall: float, version: str) -> str:
    from etid.diagnose.cli import benchmark_text

    cases = pd.DataFrame(out["cases"])
    cols = ["case", "kind", "effect", "named", "correct", "wall_time_s"]
    table = cases[cols].sort_values(["kind", "effect"])
    mag = cases[["case", "magnitude_error"]]
    lines = [
        "# Diagnosis benchmark (withheld effects)",
        "",
        f"`python benchmarks/bench_diagnose.py --seed {args.seed}"
        + (" --fast" if args.fast else "")
        + (f" --rounds {args.rounds}" if args.rounds else "")
        + (f" --only {args.only}" if args.only else "")
        + (" --rescore" if args.rescore else "")
        + f"`: etid {version}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, total wall {wall / 60:.0f} min.",
        "",
        "```",
        benchmark_text(out["summary"]),
        "```",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
        *("| " + " | ".join(str(v) for v in row) + " |" for row in table.itertuples(index=False)),
        "",
        "Magnitude errors (fitted − true)/true of the named effect's parameters:",
        "",
        *(
            f"- {r.case}: {r.magnitude_error}"
            for r in mag.itertuples(index=False)
            if r.magnitude_error
        ),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
