"""Probe the likelihood landscape of one recovery-benchmark trial where the fit missed the truth.

    python benchmarks/probe_recovery_trial.py benchmarks/out/recovery/rec_wide_2024_08 \
        benchmarks/out/recovery/fits_v7/housing-wide/user-rec_wide_2024_08-03f30fb0.json

(the trial's files and its saved fit, as ``benchmarks/bench_recovery.py`` writes them). Prints:
J (free-running, at the fit's step) of the truth and of the fit; the forced J of the truth
under the events read off the reel, and where a forced fit continued from the truth ends;
CMA-ES from the fit with large steps; the fit with groups of the truth's values put in, then
a local search.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench_recovery import load_recovery_trial

from etid.fitting import events as ev
from etid.fitting.cmaes import cmaes, local_search
from etid.fitting.objective import ExactObjective
from etid.fitting.optimum import COARSE_DT_S

SWAPS = (
    ("Lmax",),
    ("threshold_taper",),
    ("Tau_coulomb",),
    ("Lmax", "threshold_taper", "Tau_coulomb"),
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "stem", type=Path, help="the trial's files without suffix (.csv, .toml, .truth.json)"
    )
    ap.add_argument("fit", type=Path, help="the trial's saved fit (JSON)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    problem, truth, res = load_recovery_trial(args.stem, args.fit)
    fit = {**truth, **res.parameters, **res.nuisance}
    fine = ExactObjective(problem, truth)
    J_truth, _ = fine.full_values(truth)
    J_fit, _ = fine.full_values(fit)
    print(f"J free-running at the fit's step: truth {J_truth:.3f}, fit {J_fit:.3f}")

    events = ev.find_events(problem)
    print(
        "events read off the reel:",
        ", ".join(f"{k} {t:.3f} s" for t, k in zip(events.times, events.kinds, strict=True)),
    )
    forced = ev.forced_objective(problem, truth, events, COARSE_DT_S)
    u = forced.z_of(truth)
    J0 = forced(u)
    J1, u1 = ev.forced_refine(forced, u, 5000, args.seed)
    moved = forced.values(u1)
    ratios = ", ".join(f"{n} {moved[n] / truth[n]:.2g}×" for n in forced.names if truth[n])
    print(f"forced J of the truth {J0:.3f}; forced fit from the truth ends at {J1:.3f} ({ratios})")

    coarse = ExactObjective(problem, fit, dt=COARSE_DT_S)
    for k, sigma in enumerate((0.1, 0.2, 0.3)):
        Jc, uc = cmaes(coarse, coarse.z_of(fit), sigma, 3000, args.seed + k)
        v = coarse.values(uc)
        local = ExactObjective(problem, v)
        Jl = local_search(local, local.z_of(v), 3000, args.seed + 5)
        print(
            f"CMA-ES from the fit, step {sigma:g}: J {Jc:.3f} (coarse step), "
            f"{Jl:.3f} after the local search"
        )
    for names in SWAPS:
        v = {**fit, **{n: truth[n] for n in names}}
        Jv, _ = fine.full_values(v)
        local = ExactObjective(problem, v)
        Jl = local_search(local, local.z_of(v), 3000, args.seed + 5)
        print(
            f"fit with the truth's {', '.join(names)}: J {Jv:.3f}, {Jl:.3f} after the local search"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
