"""The recovery benchmark's tables combined from runs of parts of it, and every trial's
worst ratio through the round's changes.

Run from the repository root::

    python scripts/recovery_combine.py

A change that touches only some kinds of trial (here: two compartments with the housing split)
was measured by rerunning those trials (``bench_recovery.py --only ...``), the other trials'
rows standing. For each bounds setting this reads the listed row files in order (a trial in
a later file replaces its row from an earlier one), checks that all 30 trials are there once,
writes ``benchmarks/results/recovery_<bounds>_combined.md`` and ``.csv`` (the README's search
D) and prints its summary: within 1.2× and 2× of the truth's RMSE on every signal, the
verdicts, wall times; then every trial's worst ratio at each commit of :data:`HISTORY`, the
last being all 30 trials rerun at one commit (the README's tables).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_recovery import summarise  # noqa: E402

PARTS = {
    "wide": ["recovery_wide_v7.csv", "recovery_wide_v10_housing.csv"],
    "table": [
        "recovery_table_v7a.csv",
        "recovery_table_v7.csv",
        "recovery_table_v10_housing.csv",
    ],
}
"""Row files of each bounds setting, oldest first: v7 = commit 3bd67bb's search (every trial),
v10 = the two-compartment housing-split trials rerun at commit a6afd7e (the multiple-shooting
bounds per compartment, the brief-stop events, the best runs refined by their own switching);
the other trials' fits do not pass through any of these. (Search D of the README.)"""
N_TRIALS = 30
RERUN = "recovery_{bounds}_v18.csv"
"""Every trial rerun at today's code (commit 7bd3eb2: the exact runs on the kernels compiled
for each trial's model options, equal to the generic kernel's to rounding); its own table is
``recovery_<bounds>_v18.md``, written by the benchmark. The reruns before it: at commit
5de2721 (the CMA-ES runs that continue a search stop once they stall,
:data:`etid.fitting.cmaes.STALL_J`), ``recovery_<bounds>_v15``; at commit 451aafc (the first
CMA-ES run of each continued forced start at 1 ms, the last search's end-stop start from four
seeds),
``recovery_<bounds>_v14``; at commit 0a54507 (the thresholds read also from the linear reading
without the crossover lock, the runs' starts in turn from each variant of the events, at least
three forced starts continued per variant), ``recovery_<bounds>_v12``; at commit 28c058a (the
multiple shooting's constraint Jacobian assembled per interval), ``recovery_<bounds>_v11``.
The reverted ``_v13`` (commit badd7bc) is not in the history."""

HISTORY = {
    bounds: [
        ("before (3bd67bb)", PARTS[bounds][:-1]),
        ("1+2 (3fa5a29)", [f"recovery_{bounds}_v8r_housing.csv"]),
        ("1+2+3 (a6afd7e)", [PARTS[bounds][-1]]),
        ("all rerun (28c058a)", [f"recovery_{bounds}_v11.csv"]),
        ("all rerun (0a54507)", [f"recovery_{bounds}_v12.csv"]),
        ("all rerun (451aafc)", [f"recovery_{bounds}_v14.csv"]),
        ("all rerun (5de2721)", [f"recovery_{bounds}_v15.csv"]),
        ("all rerun (today)", [RERUN.format(bounds=bounds)]),
    ]
    for bounds in PARTS
}
"""Every trial's worst ratio through this round's changes (README: the multiple-shooting
bounds per compartment, the brief-stop events, the own-switching refinement, each rerun on
the housing-split trials; then all trials at the commit of the per-interval constraint
Jacobian, at the commit of the threshold reading's linear start, at the commit of the 1 ms
first forced run and the end-stop seeds, at the commit of the stall rule, and at today's
code), each file run at the commit named."""


def rows_of(names: list[str]) -> dict[str, pd.Series]:
    """Rows by trial from the result files ``names`` in order (a later file's row replaces an
    earlier one's)."""
    rows: dict[str, pd.Series] = {}
    for name in names:
        for _, r in pd.read_csv(RESULTS / name).iterrows():
            rows[r["trial"]] = r
    return rows


def history(bounds: str) -> str:
    """Markdown table of the rerun trials' worst ratios at each version of :data:`HISTORY`."""
    versions = [(label, rows_of(names)) for label, names in HISTORY[bounds]]
    last = versions[-1][1]
    head = ["trial", "bursts", *(f"worst ratio {label}" for label, _ in versions)]
    head += ["verdict", "runs agreeing", "forced gap", "wall [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for trial, r in sorted(last.items()):
        cells = [trial[-2:], str(r["bursts"])]
        cells += [f"{v[trial]['worst_ratio']:.2f}" if trial in v else "" for _, v in versions]
        cells += [r["verdict"], r["n_agree"], f"{r['forced_gap']:.2f}", f"{r['wall_s']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def combine(bounds: str) -> pd.DataFrame:
    df = (
        pd.DataFrame(list(rows_of(PARTS[bounds]).values()))
        .sort_values("trial")
        .reset_index(drop=True)
    )
    if len(df) != N_TRIALS:
        raise SystemExit(f"{bounds}: {len(df)} trials in {PARTS[bounds]}, expected {N_TRIALS}")
    return df


def main() -> int:
    for bounds in PARTS:
        df = combine(bounds)
        args = argparse.Namespace(n=N_TRIALS, seed=2024, only=None, rescore=False, fit_args=[])
        text = summarise(df, bounds, args)
        head = (
            f"Combined by `python scripts/recovery_combine.py` from {', '.join(PARTS[bounds])} "
            "(a trial in a later file replaces its earlier row).\n\n"
        )
        out = RESULTS / f"recovery_{bounds}_combined"
        df.to_csv(out.with_suffix(".csv"), index=False)
        lines = text.splitlines(keepends=True)
        out.with_suffix(".md").write_text(lines[0] + "\n" + head + "".join(lines[2:]))
        print("\n".join(text.splitlines()[:10]))
        worst = df.sort_values("worst_ratio", ascending=False).head(5)
        print(
            "largest worst ratios:",
            ", ".join(
                f"{t[-2:]} {m} {w:.2f}"
                for t, m, w in zip(
                    worst["trial"], worst["model"], worst["worst_ratio"], strict=True
                )
            ),
        )
        print()
        if all((RESULTS / n).exists() for _, names in HISTORY[bounds] for n in names):
            print(f"{bounds} bounds, every trial through the round's changes:")
            print(history(bounds))
            print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
