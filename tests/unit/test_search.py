"""The global search's runs: forced and free-running runs both run, and the search keeps the
best point of any run or proposal (a small budget: the logic, not the recovery)."""

from __future__ import annotations

import operator

import pytest

from etid._pool import Tasks, tasks
from etid.data import read_recording
from etid.fitting import optimum
from etid.fitting.objective import ExactObjective
from etid.fitting.options import FitOptions
from etid.fitting.problem import FitProblem, base_parameter_set
from etid.model.options import preset
from etid.parameter_sets import parameter_set
from etid.synthetic import SyntheticSpec, truth_values, write_trial

SMALL = {
    "screen_starts": 2,
    "refined_starts": 1,
    "screen_fevals": 60,
    "forced_fevals": 120,
    "unseen_fevals": 60,
    "local_fevals": 120,
    "final_fevals": 60,
    "free_screen": 200,
    "free_fevals": 120,
}


@pytest.fixture(scope="module")
def problem_and_truth(tmp_path_factory):
    mo = preset("evtmod", compartments=1, initial_moles_exclude_supply_line=False)
    truth = parameter_set("demo").with_values(name="truth")
    nuisance = {"flow_gain": 0.1, "P_offset": 250.0, "L_offset": -0.05, "t_start": -0.08}
    spec = SyntheticSpec(truth, mo, duration_s=3.0, seed=5, nuisance=nuisance)
    files = write_trial(spec, tmp_path_factory.mktemp("search") / "syn")
    trial = read_recording(files.csv, rig=files.rig)
    problem = FitProblem(trial, FitOptions(), mo, base_parameter_set(trial, mo))
    return problem, truth_values(files.truth)


def test_search_runs_forced_and_free_running_runs(problem_and_truth):
    problem, _ = problem_and_truth
    res = optimum.search(problem, problem.start_values(), n_runs=1, seed=1, budget=SMALL)
    kinds = ["forced" if "forced" in r.stages else "free" for r in res.runs]
    assert "forced" in kinds
    assert kinds.count("free") == optimum.N_FREE_RUNS
    assert all("coarse" in r.stages for r in res.runs if "forced" not in r.stages)
    assert res.J <= min(r.J for r in res.runs) + 1e-9


def test_search_is_never_worse_than_a_proposal(problem_and_truth):
    problem, truth = problem_and_truth
    start = problem.start_values()
    J_truth, _ = ExactObjective(problem, start).full_values({**start, **truth})
    res = optimum.search(
        problem, start, n_runs=1, seed=2, budget=SMALL, proposals=[{**start, **truth}]
    )
    assert res.J <= J_truth + 1e-9


def test_the_search_in_worker_processes_is_the_search_made_here(problem_and_truth):
    """Two worker processes: the event variants' starts, the runs (with the speculative
    ones past the stop discarded) and their simulation counts are those made here."""
    problem, _ = problem_and_truth
    budget = {**SMALL, "refined_starts": 3}
    args = dict(n_runs=2, seed=3, budget=budget)
    here = optimum.search(problem, problem.start_values(), **args)
    with tasks(2) as pool:
        pooled = optimum.search(problem, problem.start_values(), **args, tasks=pool)
    assert pooled.values == here.values and pooled.J == here.J
    assert [(r.J, r.nfev, r.stages) for r in pooled.runs] == [
        (r.J, r.nfev, r.stages) for r in here.runs
    ]
    assert pooled.nfev == here.nfev


OWN_SMALL = {**SMALL, "own_rounds": 2, "own_forced_fevals": 200}


@pytest.fixture(scope="module")
def housing_problem(tmp_path_factory):
    """A short trial of two compartments with the housing split, whose tip stops briefly."""
    mo = preset("evtmod", compartments=2, split="housing")
    truth = parameter_set("demo").with_values(
        name="truth", Psource=118.5e3, PBA_static=113e3, PHalt_dyn=110e3, Tau_coulomb=12e-3
    )
    nuisance = {"flow_gain": 0.1, "P_offset": -300.0, "L_offset": -0.04, "t_start": -0.06}
    spec = SyntheticSpec(truth, mo, duration_s=2.5, seed=12, nuisance=nuisance)
    files = write_trial(spec, tmp_path_factory.mktemp("search-housing") / "syn")
    trial = read_recording(files.csv, rig=files.rig)
    return FitProblem(trial, FitOptions(), mo, base_parameter_set(trial, mo))


def test_the_best_runs_are_refined_by_their_own_switching(housing_problem):
    """Where the tip stops briefly the two best runs (and only they) are refined by their own
    switching: their J never rises, the verdict's agreement counts the refined J, and the
    search in worker processes is the search made here."""
    problem = housing_problem
    args = dict(n_runs=2, seed=4, budget=OWN_SMALL)
    here = optimum.search(problem, problem.start_values(), **args)
    refined = [r for r in here.runs if "own" in r.stages]
    assert len(refined) == optimum.N_OWN_REFINED
    assert all(r.J == r.stages["own"] <= r.stages["local"] + 1e-9 for r in refined)
    unrefined = [r.J for r in here.runs if "own" not in r.stages]
    assert min(r.J for r in refined) <= min(unrefined, default=float("inf"))
    assert here.n_agree == optimum._n_agree(here.runs, here.J)
    with tasks(2) as pool:
        pooled = optimum.search(problem, problem.start_values(), **args, tasks=pool)
    assert pooled.values == here.values and pooled.J == here.J
    assert [r.stages for r in pooled.runs] == [r.stages for r in here.runs]


@pytest.mark.parametrize(("stop_at", "first"), [(0, 0), (3, 2), (10, 3), (10, 8), (100, 2)])
def test_tasks_until_stops_where_the_loop_here_stops(stop_at: int, first: int) -> None:
    """``until`` in a pool returns what the serial loop returns, whatever started ahead."""
    args = [(i, 1) for i in range(8)]

    def done(out: list[int]) -> bool:
        return sum(out) >= stop_at

    here = Tasks().until(operator.add, args, done, first=first)
    with tasks(2) as pool:
        assert pool.until(operator.add, args, done, first=first) == here
        assert pool.map(operator.add, args) == Tasks().map(operator.add, args)
    assert here == [i + 1 for i in range(len(here))]
    assert done(here) or len(here) == 8
    assert not here or not done(here[:-1])  # it stopped at the first point it could


def test_runs_take_their_starts_in_turn_from_each_variant():
    """Forced J of different variants of the events do not rank the runs: the starts come in
    turn from each variant, each variant's best first, the variant with the best J first."""
    as_read, without_last = object(), object()
    starts = [
        optimum._Start(J, None, obj, None)
        for J, obj in [(-5.0, as_read), (-4.0, as_read), (-3.0, without_last), (-6.0, as_read)]
    ]
    order = [(s.J, s.obj) for s in optimum._by_variant(starts)]
    assert order == [(-6.0, as_read), (-3.0, without_last), (-5.0, as_read), (-4.0, as_read)]


def test_a_variant_continues_at_least_min_refined_starts(problem_and_truth, monkeypatch):
    """Two continued forced starts that agree end the continuation, but not before
    ``min_refined`` of them (two may agree on a basin that is not the best). Every two agree
    here (a tolerance wider than any difference of J), so the rule alone decides."""
    problem, _ = problem_and_truth
    monkeypatch.setattr(optimum, "FORCED_AGREE_TOL", 1e9)
    events = optimum.ev.find_events(problem)
    budget = {**SMALL, "screen_starts": 4, "refined_starts": 4}
    counts = [
        len(optimum._variant_starts(problem, problem.start_values(), events, b, 6)[1])
        for b in ({**budget, "min_refined": 3}, {**budget, "min_refined": 1})
    ]
    assert counts == [3, 2]


def test_a_quick_first_run_is_scored_and_searched_again_at_the_forced_step(problem_and_truth):
    """``forced_refine(quick=…)``: the first CMA-ES run steps at the quick objective's step,
    and what it returns is searched and scored at the forced objective's own step."""
    problem, _ = problem_and_truth
    events = optimum.ev.find_events(problem)
    start = problem.start_values()
    obj = optimum.ev.forced_objective(problem, start, events, optimum.COARSE_DT_S)
    quick = optimum.ev.forced_objective(problem, start, events, optimum.SCREEN_DT_S)
    J, u = optimum.ev.forced_refine(obj, obj.z_of(start), 120, 3, quick=quick)
    assert quick.nfev >= 120
    assert obj.nfev >= 60
    assert J == obj(u)


def test_more_end_stop_seeds_never_end_worse(problem_and_truth):
    """The last search's end-stop start from more seeds: the runs of one seed are run as
    before (same seeds and budgets), so the best J can only be lower."""
    problem, _ = problem_and_truth
    assert "Lmax" in problem.free
    start = problem.start_values()
    J = {
        k: optimum.unseen_search(problem, start, 60, 9, optimum.COARSE_DT_S, end_stop_seeds=k)[0]
        for k in (1, 3)
    }
    assert J[3] <= J[1]
