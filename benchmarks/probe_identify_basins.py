"""Probe why the identification's pointwise intervals miss the truth: where the profiles' inner
optimisation ends against what the truth's own basin holds.

    python benchmarks/probe_identify_basins.py --seeds 1000,1001,1002 --data-dt 2.5e-4

For each synthetic 6 s trial of ``benchmarks/bench_identify.py`` (same seeds, same truths,
same start and ``--reduced`` setting; ``--data-dt`` as there), runs the identification, then
for every free parameter θ_i compares, relative to the identification's reference χ²
(``chi2_ref``, the lowest it saw):

- ``profile``: the profile's Δχ² at θ_i = truth (linear interpolation of its points; empty
  when the profile does not reach the truth);
- ``from truth``: the conditional minimum at θ_i = truth with the other variables started at
  the truth (the same minimiser and budget as a profile point; ``--inner R,T,N`` gives it R
  rounds of T least-squares and N Nelder–Mead evaluations instead).

Where ``from truth`` is far below ``profile`` the profile's warm-started path left the basin
the truth lies in (the interval is too narrow because of the optimisation, not the noise
model); where both are above the corrected pointwise threshold the noise model is too
optimistic. Prints a table per trial and a summary; with ``--save`` writes
``results/identify_basins.txt`` (``--tag T``: ``identify_basinsT.txt``).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from _report import environment, publish
from bench_identify import PERTURB_FRACTION, identify_synthetic, make_trial, parse_inner

RESULTS = Path(__file__).resolve().parent / "results" / "identify_basins.txt"


def probe(
    seed: int, data_dt: float | None, folder: Path, inner: tuple[int, int, int] | None = None
) -> tuple[list[str], list[dict]]:
    from etid.fitting.options import FitOptions
    from etid.fitting.problem import make_problem
    from etid.identify.likelihood import Likelihood
    from etid.identify.result import IdentifyOptions
    from etid.identify.run import likelihood_problem
    from etid.synthetic import truth_values

    options = IdentifyOptions.reduced()
    trial, files = make_trial(folder, seed, 6.0, data_dt)
    res, scored, wall = identify_synthetic(trial, files, options, 2, seed, PERTURB_FRACTION)
    problem = likelihood_problem(make_problem(trial, FitOptions()), options)
    problem.sigma.update(res.sigma)
    truth = truth_values(files.truth)
    thr = res.thresholds
    prof = options.profile_options()
    rounds, trf_nfev, nm_maxfev = inner or (prof.rounds, prof.trf_nfev, prof.nm_maxfev)
    lines = [
        f"## seed {seed}: Δχ²(truth) {scored['_delta_chi2_truth']:.2f}; corrected thresholds "
        f"pointwise {thr['pointwise']:.2f}, simultaneous {thr['simultaneous']:.2f} "
        f"(τ̄ {res.noise['tau_pooled']:.2f}); identification {wall:.0f} s; from the truth: "
        f"{rounds} round(s), {trf_nfev} least-squares and {nm_maxfev} Nelder–Mead evaluations",
        "",
        "| parameter | interval covers truth | profile Δχ² at truth | from truth Δχ² |",
        "| --- | --- | ---: | ---: |",
    ]
    rows = []
    for row in res.parameters():
        name = row["name"]
        if name not in problem.free or name not in res.profiles:
            continue
        t = truth[name]
        lo, hi = row["ci95"]
        b0, b1 = row["bounds"]
        covered = (b0 if lo is None else lo) <= t <= (b1 if hi is None else hi)
        rec = res.profiles[name]
        x, y = np.asarray(rec.values), np.asarray(rec.chi2)
        at_truth = float(np.interp(t, x, y)) - res.chi2_ref if x[0] <= t <= x[-1] else None
        start = {n: truth[n] for n in problem.decision_names}
        m = Likelihood(problem, held=(name,)).minimise(start, rounds, trf_nfev, nm_maxfev)
        from_truth = m.chi2 - res.chi2_ref
        rows.append(
            {
                "seed": seed,
                "parameter": name,
                "covered": covered,
                "profile": at_truth,
                "from_truth": from_truth,
                "pointwise": thr["pointwise"],
            }
        )
        p = "" if at_truth is None else f"{at_truth:.2f}"
        lines.append(f"| {name} | {'yes' if covered else 'no'} | {p} | {from_truth:.2f} |")
    return [*lines, ""], rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1000,1001,1002")
    ap.add_argument("--data-dt", type=float, help="step of the simulator that makes the data, s")
    ap.add_argument(
        "--inner", help="R,T,N: the from-truth minimiser's budget (default: a profile's)"
    )
    ap.add_argument("--tag", default="", help="with --save: results/identify_basins<tag>.txt")
    ap.add_argument("--save", action="store_true")
    args = ap.parse_args(argv)
    inner = parse_inner(args.inner) if args.inner else None
    seeds = [int(s) for s in args.seeds.split(",")]
    lines = [
        "# identify probe: the profiles' inner optimisation against the truth's basin",
        "",
        f"Command: `python benchmarks/probe_identify_basins.py --seeds {args.seeds}"
        + (f" --data-dt {args.data_dt:g}" if args.data_dt else "")
        + (f" --inner {args.inner}" if args.inner else "")
        + (f" --tag {args.tag}" if args.tag else "")
        + (" --save`" if args.save else "`"),
        "",
    ]
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="etid-basins-") as tmp:
        for seed in seeds:
            text, got = probe(seed, args.data_dt, Path(tmp), inner)
            lines += text
            rows += got
    missed = [r for r in rows if not r["covered"]]
    below = [r for r in missed if r["from_truth"] <= r["pointwise"]]
    under_ref = [r for r in rows if r["from_truth"] < 0]
    lines += [
        f"Summary: {len(missed)} of {len(rows)} intervals miss the truth; for {len(below)} of "
        f"them the conditional minimum started at the truth is inside the corrected pointwise "
        f"threshold (the profile's path left the truth's basin). On {len(under_ref)} of "
        f"{len(rows)} the minimum started at the truth is below the identification's reference "
        "χ² (its optimum is not the floor of the truth's basin).",
        "",
        environment({}),
    ]
    out = RESULTS.with_name(f"identify_basins{args.tag}.txt")
    publish(lines, out, save=args.save)


if __name__ == "__main__":
    main()
