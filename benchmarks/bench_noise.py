"""How far above the data's point-to-point noise a fit at the truth is, on lab-like data.

The lab's files are smoothed before they are logged, and the sensor noise is correlated in
time: the point-to-point noise of a recording (``FitProblem.data_noise``, the MAD of second
differences) understates what even the true model leaves. This benchmark draws the recovery
benchmark's synthetic trials (same generator and seed: ``bench_recovery.draw_trial``), writes
them in the lab's CSV format, reads them back like a user's file, and measures the truth's
exact residual RMS over the point-to-point noise per signal. It calibrates the
``*_x_noise`` columns of ``etid report noise``: a real fit whose ratio lies in the truth's
range is as good as the data allow.

    python benchmarks/bench_noise.py [--n 30] [--seed 2024]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from _report import environment, publish
from bench_recovery import OUT, draw_trial

from etid.data import read_recording
from etid.fitting.truth import truth_problem
from etid.synthetic import write_trial

RESULTS = Path(__file__).resolve().parent / "results" / "noise.md"
SIGNALS = ("pressure_kPa", "flow_Lmin", "length_mm")


def truth_over_noise(stem: Path) -> dict[str, float]:
    """Truth RMSE and point-to-point noise per signal of one written synthetic trial."""
    trial = read_recording(stem.with_suffix(".csv"), rig=stem.with_suffix(".toml"))
    problem, values = truth_problem(trial, stem.with_suffix(".truth.json"))
    rmse = problem.exact_scores(values).as_dict()
    noise = problem.in_report_units(problem.data_noise()).as_dict()
    row = {"trial": stem.name}
    for s in SIGNALS:
        row[f"truth_{s}"] = rmse[s]
        row[f"noise_{s}"] = noise[s]
        row[f"x_{s}"] = rmse[s] / noise[s]
    return row


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args(argv)
    out = OUT / "noise"
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    rows = []
    for i in range(args.n):
        spec, _ = draw_trial(rng, "wide", i)
        stem = out / f"rec_wide_{args.seed}_{i:02d}"
        write_trial(spec, stem)
        rows.append(truth_over_noise(stem))
    df = pd.DataFrame(rows)
    lines = [
        "# The truth's residual over the data's point-to-point noise (lab-like synthetic data)",
        "",
        f"`python benchmarks/bench_noise.py --n {args.n} --seed {args.seed}`: the recovery "
        "benchmark's trials (wide bounds), each signal's exact RMSE of the truth divided by "
        "the point-to-point noise of the written data.",
        "",
        "| signal | median | 10 % | 90 % | min | max |",
        "|---|---|---|---|---|---|",
    ]
    for s in SIGNALS:
        x = df[f"x_{s}"].to_numpy(float)
        q = np.quantile(x, [0.5, 0.1, 0.9])
        lines.append(
            f"| {s} | {q[0]:.2f} | {q[1]:.2f} | {q[2]:.2f} | {x.min():.2f} | {x.max():.2f} |"
        )
    lines += ["", environment({"pandas": pd.__version__})]
    return publish(lines, RESULTS, save=not args.no_save)


if __name__ == "__main__":
    main()
