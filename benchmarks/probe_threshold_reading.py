"""Probe where a recovery trial's runs lose the threshold basin: the forced fit, the
thresholds read from it, and the runs of each variant of the events.

    python benchmarks/probe_threshold_reading.py benchmarks/out/recovery/rec_wide_2024_01 \
        benchmarks/out/recovery/fits_v11/one-wide/user-rec_wide_2024_01-98e3fac7.json --seed 11

(the trial's files and its saved fit, as ``benchmarks/bench_recovery.py`` writes them). Prints:
the truth's free-running J; a forced fit continued from the truth, the thresholds read from its
drive pressure (:func:`etid.fitting.events.thresholds_at_events`) and the search of what a
forced run does not see (:func:`etid.fitting.optimum.unseen_search`), each with its J; then,
for each variant of the events (as read, and without the last stop, which may be the end
stop), the search's continued forced starts from ``--seed`` and the run from each of the two
best (:func:`etid.fitting.optimum.one_run`: J after each of its stages), with the mechanics
they end at beside the truth's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench_recovery import load_recovery_trial

from etid.fitting import events as ev
from etid.fitting import optimum as om
from etid.fitting.objective import ExactObjective

MECHANICS = ("Psource", "Kdrag", "K2drag", "Tau_coulomb", "Lmax", "t_start")


def _show(values: dict[str, float]) -> str:
    return ", ".join(f"{n} {values[n]:.4g}" for n in MECHANICS if n in values)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "stem", type=Path, help="the trial's files without suffix (.csv, .toml, .truth.json)"
    )
    ap.add_argument("fit", type=Path, help="the trial's saved fit (JSON): its options are used")
    ap.add_argument("--seed", type=int, default=11, help="seed of the forced starts and runs")
    args = ap.parse_args(argv)
    problem, truth, _ = load_recovery_trial(args.stem, args.fit)
    J_truth, _ = ExactObjective(problem, truth).full_values(truth)
    print(f"truth: free-running J {J_truth:.3f} at the fit's step; {_show(truth)}")

    events = ev.find_events(problem)
    dt = om.COARSE_DT_S
    obj = ev.forced_objective(problem, truth, events, dt)
    J_forced, u = ev.forced_refine(obj, obj.z_of(truth), om.DEFAULT_BUDGET["forced_fevals"], 1)
    v = {**truth, **obj.values(u)}
    read = ev.thresholds_at_events(problem, v, ev.Events(obj.event_times(u), events.kinds), dt)
    coarse = ExactObjective(problem, truth, dt=dt)
    J_read, _ = coarse.full_values({**v, **read})
    J_unseen, _ = om.unseen_search(
        problem, {**v, **read}, om.DEFAULT_BUDGET["unseen_fevals"], 1, dt
    )
    print(
        f"forced fit from the truth: forced J {J_forced:.3f}; thresholds read from it: "
        f"free-running J {J_read:.3f}; after the unseen search {J_unseen:.3f} (coarse step)"
    )

    base = problem.start_values()
    variants = {"as read": events}
    if len(events) > 1 and events.kinds[-1] == ev.STOP:
        variants["without the last stop"] = events.without_last()
    for name, e in variants.items():
        _, refined, _ = om._variant_starts(problem, base, e, om.DEFAULT_BUDGET, args.seed)
        vobj = ev.forced_objective(problem, base, e, dt)
        print(
            f"events {name} ({len(e)}): continued forced starts J "
            + ", ".join(f"{J:.3f}" for J, _ in refined)
        )
        for J, u in sorted(refined, key=lambda x: x[0])[:2]:
            start = om._Start(J, u, vobj, e, refined=True)
            run = om.one_run(problem, base, start, om.DEFAULT_BUDGET, args.seed + 7919)
            stages = " → ".join(f"{k} {x:.3f}" for k, x in run.stages.items())
            print(f"  run: {stages}; {_show(run.values)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
