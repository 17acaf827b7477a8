"""The nested refit (etid.diagnose.nested) on a synthetic trial whose effect is withheld: the
candidate grown from its off point at the baseline's optimum is never worse than that point
(−2 ln L), recovers the withheld magnitude, and an absent effect stays near its off value."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etid.data import read_recording
from etid.diagnose.benchmark import Case, write_case
from etid.diagnose.effects import LIBRARY
from etid.diagnose.evaluate import Evaluator
from etid.diagnose.nested import magnitude_grid, nested_refit, off_point
from etid.diagnose.refit import local_fit
from etid.diagnose.run import Settings, _defaults, fit_at, fit_mask, floors, problem_for
from etid.diagnose.spec import baseline_spec
from etid.model.registry import REGISTRY

T_END_S = 4.0


def _setup(folder: Path, name: str, effect: str, seed: int):
    csv, rig, record = write_case(Case(name, "library", effect, {}, seed), folder)
    trial = read_recording(csv, rig=rig)
    problem = problem_for(trial, Settings(t_end_s=T_END_S))
    mask = fit_mask(problem.t)
    floor = floors(problem)
    base_values = {n: float(problem.base[n]) for n in REGISTRY if REGISTRY[n].in_model}
    spec = baseline_spec(relative_to=base_values)
    ev = Evaluator(problem, spec, mask)
    truth = {**record["baseline_truth"], **record["nuisance"]}
    start = {**_defaults(ev), **{k: v for k, v in truth.items() if k in ev.names}}
    current = local_fit(ev, floor, [ev.z_of(start)])
    current = fit_at(problem, spec, mask, floor, current.values)
    return problem, spec, mask, floor, base_values, current, record


@pytest.mark.parametrize(("effect", "seed", "rtol"), [("leak", 3, 0.1), ("flow_gain", 4, 0.05)])
def test_nested_refit_recovers_a_withheld_effect(tmp_path: Path, effect, seed, rtol) -> None:
    problem, spec, mask, floor, base_values, current, record = _setup(
        tmp_path, f"{effect}_nested", effect, seed
    )
    e = LIBRARY[effect]
    cand = spec.with_effect(e, base_values)
    off = off_point(e, cand, current, base_values)
    off_fit = fit_at(problem, cand, mask, floor, off)
    # at its off value the candidate is the current model
    assert off_fit.m2ll == pytest.approx(current.m2ll, rel=1e-9, abs=1e-6)
    fit = nested_refit(problem, cand, e, mask, floor, current, base_values)
    assert fit.m2ll <= off_fit.m2ll
    assert fit.m2ll < off_fit.m2ll - 100.0  # the withheld effect is a large improvement
    (name,) = e.parameter_names
    true = record["truth"][name]
    assert abs(fit.values[name] - true) < rtol * abs(true)


def test_nested_refit_of_an_absent_effect_is_never_worse(tmp_path: Path) -> None:
    """On the leak trial, effects that are not there: the refit may not end above the off
    point's −2 ln L (the old refit from the effect's typical value often did)."""
    problem, spec, mask, floor, base_values, current, _ = _setup(tmp_path, "leak_n2", "leak", 3)
    for eid in ("threshold_taper", "pressure_offset", "two_compartment"):
        e = LIBRARY[eid]
        cand = spec.with_effect(e, base_values)
        off_fit = fit_at(problem, cand, mask, floor, off_point(e, cand, current, base_values))
        fit = nested_refit(problem, cand, e, mask, floor, current, base_values)
        assert fit.m2ll <= max(off_fit.m2ll, current.m2ll) + 1e-9, eid


def test_magnitude_grid_runs_from_off_to_both_bounds() -> None:
    values, sides, path = magnitude_grid("P_offset", 0.0, (-5000.0, 5000.0))
    assert set(sides.tolist()) == {-1, 1}
    assert values[sides == 1].max() == pytest.approx(5000.0)
    assert values[sides == -1].min() == pytest.approx(-5000.0)
    assert np.all(np.abs(values) > 0)  # off itself is not on the grid
    assert path.sum() < len(path)
    one_sided, sides1, _ = magnitude_grid("G_leak", 0.0, (0.0, 3e-8))
    assert set(sides1.tolist()) == {1} and one_sided.min() > 0
