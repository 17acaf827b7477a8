"""Probe a diagnosis benchmark case: is a missed effect a search failure or the data?

Run from the repository root on a case folder of ``bench_diagnose.py --folder DIR``:
``python benchmarks/probe_diagnose_case.py DIR/threshold_taper_0 threshold_taper``. Prints,
on the case's fitted samples and at the fast settings, −2 ln L of the saved baseline, of the
truth in the model with the effect, and of a multi-start search from the baseline's data
starts (:func:`etid.diagnose.run.data_starts`, with the effect's own start read off the bursts
where it has one) with the effect on and, for comparison, off. ``--extra '{"ET_Res_ratio":
[0.2, 0.5]}'`` crosses the starts with more values of the effect's parameters.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time

from etid.data import read_recording
from etid.diagnose.effects import LIBRARY
from etid.diagnose.evaluate import Evaluator
from etid.diagnose.refit import fit_of, global_fit
from etid.diagnose.run import (
    Settings,
    _defaults,
    burst_readings,
    data_starts,
    fit_mask,
    floors,
    problem_for,
)
from etid.diagnose.spec import baseline_spec
from etid.model.registry import REGISTRY


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("case", help="case path without extension (…/threshold_taper_0)")
    ap.add_argument("effect", help="effect id, e.g. threshold_taper")
    ap.add_argument("--extra", default="{}", help="JSON: parameter → values to cross")
    ap.add_argument("--screen", type=int, default=48)
    args = ap.parse_args()

    truth = json.load(open(args.case + ".truth.json"))
    saved = json.load(open(args.case + ".diagnose.json"))
    trial = read_recording(args.case + ".csv", rig=args.case + ".toml")
    settings = Settings.fast(t_end_s=truth["duration_s"])
    problem = problem_for(trial, settings)
    mask, floor = fit_mask(problem.t, settings.held_out_fraction), floors(problem)
    base = {n: float(problem.base[n]) for n in REGISTRY if REGISTRY[n].in_model}
    spec0 = baseline_spec({}, [], base)
    effect = LIBRARY[args.effect]
    spec = spec0.with_effect(effect, base)
    ev0, ev = Evaluator(problem, spec0, mask), Evaluator(problem, spec, mask)

    def m2ll(e: Evaluator, values: dict) -> float:
        return fit_of(e, e.z_of({**_defaults(e), **values}), floor, 0).m2ll

    tv = {**truth["parameters"], **truth["nuisance"]}
    print(f"baseline (saved)  {m2ll(ev0, saved['baseline_values']):10.1f}")
    print(f"truth with effect {m2ll(ev, {n: tv[n] for n in ev.names if n in tv}):10.1f}")
    start = effect.data_start(burst_readings(problem)) if effect.data_start else {}
    extra = json.loads(args.extra)
    combos = list(itertools.product(*[[(k, v) for v in vs] for k, vs in extra.items()]))
    for label, e, own in (("effect on ", ev, {**(start or {})}), ("effect off", ev0, {})):
        seeds = [
            {**_defaults(e), **s, **{k: v for k, v in {**own, **dict(c)}.items() if k in e.names}}
            for s in data_starts(problem)
            for c in combos
        ]
        t0 = time.perf_counter()
        g = global_fit(e, floor, seeds, 0, args.screen, 2, jitter=0.3, n_seed_local=3)
        print(
            f"search from the data, {label}: {g.m2ll:10.1f} "
            f"({len(seeds)} starts, {time.perf_counter() - t0:.1f} s)"
        )


if __name__ == "__main__":
    main()
