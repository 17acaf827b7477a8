"""Switching events read off the reel, and the teacher-forced (scheduled) exact simulator."""

from __future__ import annotations

import numpy as np
import pytest

from etid.data import read_recording
from etid.fitting import events as ev
from etid.fitting.objective import ExactObjective, Schedule
from etid.fitting.options import FitOptions
from etid.fitting.problem import FitProblem, base_parameter_set
from etid.model import exact, physics
from etid.model.options import preset
from etid.parameter_sets import parameter_set
from etid.synthetic import NoiseSpec, SyntheticSpec, truth_values, write_trial

T_START = -0.08
HOUSING_TRUTH = {  # two compartments, housing split: nine switching events in 4 s
    "Tau_coulomb": 12e-3,
    "Psource": 118.5e3,
    "PBA_static": 113e3,
    "PHalt_dyn": 110e3,
    "Kdrag": 1.5,
    "K2drag": 1.0,
    "Rsource": 1.1e8,
    "ET_Res_ratio": 0.45,
}
CASES = {
    "one-compartment": (dict(compartments=1, initial_moles_exclude_supply_line=False), {}),
    "housing-split": (dict(compartments=2, split="housing"), HOUSING_TRUTH),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def synthetic(request, tmp_path_factory):
    """(problem, truth values, true switching steps at the fit's step) of a synthetic trial."""
    overrides, values = CASES[request.param]
    mo = preset("evtmod", **overrides)
    truth = parameter_set("demo").with_values(name="truth", **values)
    nuisance = {"flow_gain": 0.1, "P_offset": 250.0, "L_offset": -0.05, "t_start": T_START}
    spec = SyntheticSpec(truth, mo, duration_s=4.0, seed=3, nuisance=nuisance)
    files = write_trial(spec, tmp_path_factory.mktemp(request.param) / "syn")
    trial = read_recording(files.csv, rig=files.rig)
    problem = FitProblem(trial, FitOptions(), mo, base_parameter_set(trial, mo))
    dt = problem.options.dt_exact_s
    n = problem.n_steps(T_START)
    rows = exact.run(truth.model_vector(), mo, dt, n, np.arange(n))
    growing = rows[:, exact.C_MODE] < 2
    switches = np.flatnonzero(np.diff(growing.astype(int))) + 1
    assert growing[switches[0]], "the tip starts STUCK and first starts to grow"
    return problem, truth_values(files.truth), switches


def test_events_found_near_the_true_switching_times(synthetic):
    problem, _, switches = synthetic
    true_times = switches * problem.options.dt_exact_s + T_START
    found = ev.find_events(problem)
    assert len(switches) >= 5  # at least three bursts
    assert found.kinds == tuple(ev.GO if m % 2 == 0 else ev.STOP for m in range(len(switches)))
    err = found.times - true_times
    is_stop = np.array([k == ev.STOP for k in found.kinds])
    # a stop is a sharp deceleration (read within a sample or two); a start of growth rises
    # slowly out of the noise of a tip at rest and is read up to ~0.15 s late (the housing
    # split's restarts), well inside the window the forced stage refines it in
    assert np.max(np.abs(err[is_stop])) < 0.03, err
    assert np.max(np.abs(err[~is_stop])) < 0.2 < ev.GO_HALF_WIDTH_S, err
    assert np.median(np.abs(err)) < 0.02, err


def test_forced_run_with_the_true_schedule_is_the_free_run(synthetic):
    problem, truth, switches = synthetic
    dt, mo = problem.options.dt_exact_s, problem.model_options
    p = problem.model_vector(truth)
    n = int(switches[-1]) + 400
    steps = np.arange(n)
    free = exact.run_batch(p[None], mo, dt, n, steps)[0]
    forced = exact.run_batch(p[None], mo, dt, n, steps, switches[None])[0]
    np.testing.assert_array_equal(forced[:, exact.C_MODE], free[:, exact.C_MODE])
    np.testing.assert_allclose(forced, free, rtol=0, atol=1e-12)
    # the schedule is obeyed: one step late, every switch moves and the tip's length with it
    late = exact.run_batch(p[None], mo, dt, n, steps, switches[None] + 1)[0]
    assert np.sum(late[:, exact.C_MODE] != free[:, exact.C_MODE]) == len(switches)
    assert np.max(np.abs(late[:, exact.C_L] - free[:, exact.C_L])) > 1e-6


def test_forced_objective_at_the_true_schedule_scores_the_free_run(synthetic):
    problem, truth, switches = synthetic
    times = switches * problem.options.dt_exact_s + T_START
    J_free = ExactObjective(problem, truth, names=[])(np.zeros(0))
    J_forced = ExactObjective(problem, truth, names=[], schedule=Schedule(times))(np.zeros(0))
    J_late = ExactObjective(problem, truth, names=[], schedule=Schedule(times + 0.02))(np.zeros(0))
    assert J_forced == pytest.approx(J_free, abs=1e-9)
    assert J_late > J_free + 0.05


@pytest.mark.parametrize("kept_taper", [0.0, 2893.0, 20e3])
def test_thresholds_are_read_whatever_taper_the_reading_starts_from(kept_taper):
    """Drive pressures at a go, a stop and a go made by known thresholds near the crossover
    lock (recovery wide 01's: the gap closes to the lock's band at L ≈ 0.68 m) are read back
    to the pascal from any kept taper; from the kept taper alone the fit could end where a
    trial taper locks the thresholds."""
    true = {"PBA_static": 118176.0, "PHalt_dyn": 113402.0, "threshold_taper": 2893.0}
    L0, lock = 0.0025, 0.0075
    L = np.array([0.0025, 0.52, 0.52])
    is_go = np.array([True, False, True])
    P_drive = np.array(
        [
            physics.pressure_thresholds(x, L0, *true.values(), lock)[0 if go else 1]
            for x, go in zip(L, is_go, strict=True)
        ]
    )
    bounds = {"PBA_static": (95e3, 150e3), "PHalt_dyn": (61e3, 150e3), "threshold_taper": (0, 2e4)}
    kept = {"PBA_static": 110e3, "PHalt_dyn": 105e3, "threshold_taper": kept_taper}
    read = ev.read_thresholds(P_drive, L, is_go, kept, bounds, L0, lock)
    for n, v in true.items():
        assert read[n] == pytest.approx(v, abs=1.0), n


BRIEF_TRUTH = {  # two compartments, housing split, lo friction: brief stops, then the end stop
    "Psource": 130.85e3,
    "Rsource": 1.024e8,
    "ET_Res_ratio": 0.421,
    "Kdrag": 2.076,
    "K2drag": 1.361,
    "PBA_static": 117.47e3,
    "PHalt_dyn": 115.99e3,
    "threshold_taper": 2232.0,
    "Tau_coulomb": 2.69e-3,
    "Lmax": 0.6885,
}


@pytest.fixture(scope="module")
def brief(tmp_path_factory):
    """(problem, truth values, true switching times [s]) of a trial whose stops last 20–40 ms
    while the reel keeps paying out: the recovery benchmark's trial 19 (Table 1 bounds), its
    truth, noise and seed, cut to 4 s."""
    mo = preset("evtmod", compartments=2, split="housing")
    truth = parameter_set("demo").with_values(name="truth", **BRIEF_TRUTH)
    nuisance = {"flow_gain": 0.092, "P_offset": -94.0, "L_offset": -0.08, "t_start": -0.26}
    noise = NoiseSpec(pressure_Pa=69.0, flow_lpm=0.004, length_mm=0.28, corr_time_s=0.076)
    spec = SyntheticSpec(truth, mo, duration_s=4.0, seed=947589402, nuisance=nuisance, noise=noise)
    files = write_trial(spec, tmp_path_factory.mktemp("brief") / "syn")
    trial = read_recording(files.csv, rig=files.rig)
    problem = FitProblem(trial, FitOptions(), mo, base_parameter_set(trial, mo))
    dt = problem.options.dt_exact_s
    n = problem.n_steps(-0.26)
    rows = exact.run(truth.model_vector(), mo, dt, n, np.arange(n))
    growing = rows[:, exact.C_MODE] < 2
    switches = np.flatnonzero(np.diff(growing.astype(int))) + 1
    return problem, truth_values(files.truth), switches * dt - 0.26


def _nearest_error(times: np.ndarray, kinds: tuple[str, ...], t: float, kind: str) -> float:
    same = np.array([k == kind for k in kinds])
    return float(np.min(np.abs(times[same] - t))) if same.any() else np.inf


def test_brief_stops_dated_off_the_speed_dips(brief):
    """The reading misses or misdates stops that never bring the reel to rest; the variant
    with the speed's dips dates every brief stop and its restart within about a sample (25 ms;
    samples are 16–24 ms apart), and a forced run at its times scores the
    truth better than one at the times read."""
    problem, truth, true_times = brief
    kinds = tuple(ev.GO if m % 2 == 0 else ev.STOP for m in range(len(true_times)))
    assert len(true_times) >= 9 and np.max(np.diff(true_times)[1::2]) < 0.07  # brief stops
    # the brief stops: not the first start of growth (out of rest, read late as always and
    # refined within GO_HALF_WIDTH_S) nor the last stop and restart (the end stop's)
    brief_ones = list(zip(true_times, kinds, strict=True))[1:-2]
    read = ev.find_events(problem)
    err_read = [_nearest_error(read.times, read.kinds, t, k) for t, k in brief_ones]
    assert max(err_read) > 0.1  # what the reading alone gets wrong: the first stops
    found = ev.with_brief_stops(problem, read)
    assert found is not None
    assert found.kinds == tuple(ev.GO if m % 2 == 0 else ev.STOP for m in range(len(found)))
    err = [_nearest_error(found.times, found.kinds, t, k) for t, k in brief_ones]
    assert max(err) < 0.025, err
    J = {
        name: (obj := ev.forced_objective(problem, truth, e, 5e-4))(obj.z_of(truth))
        for name, e in (("read", read), ("brief", found))
    }
    assert J["brief"] < J["read"] - 1.0, J


def test_no_brief_stops_where_the_tip_comes_to_rest(synthetic):
    """Stops long enough to bring the reel to rest are read as they are: no variant."""
    problem, _, _ = synthetic
    assert ev.with_brief_stops(problem, ev.find_events(problem)) is None


def test_own_events_are_the_free_runs_switching(synthetic):
    """The free-running model's own switching, read at the fit's step, is the truth's
    switching, and a run forced to it scores as the free run does."""
    problem, truth, switches = synthetic
    dt = problem.options.dt_exact_s
    own = ev.own_events(problem, truth, dt)
    np.testing.assert_allclose(own.times, switches * dt + T_START, rtol=0, atol=1e-9)
    assert own.kinds == tuple(ev.GO if m % 2 == 0 else ev.STOP for m in range(len(own)))
    J_free = ExactObjective(problem, truth, names=[])(np.zeros(0))
    J_own = ExactObjective(problem, truth, names=[], schedule=Schedule(own.times))(np.zeros(0))
    assert J_own == pytest.approx(J_free, abs=1e-9)


def test_own_switching_refinement_lowers_J_from_a_point_off_the_truth(brief):
    """From mechanics and a threshold a little off the truth, the refinement by the model's
    own switching keeps only rounds that lower J, and returns J of the values it returns."""
    from etid.fitting import optimum

    problem, truth, _ = brief
    assert ev.stops_briefly(problem.model_options)
    start = {**truth, "Kdrag": 1.1 * truth["Kdrag"], "PBA_static": truth["PBA_static"] + 150.0}
    J0, start = ExactObjective(problem, start).full_values(start)
    budget = {
        **optimum.DEFAULT_BUDGET,
        "own_rounds": 2,
        "own_forced_fevals": 600,
        "unseen_fevals": 200,
        "final_fevals": 400,
    }
    J, values, kept, nfev = optimum.own_switching_refine(problem, start, J0, budget, seed=5)
    assert kept >= 1 and J < J0 - 0.1, (J0, J)
    assert nfev > budget["own_forced_fevals"]
    assert ExactObjective(problem, values).full_values(values)[0] == pytest.approx(J, abs=1e-9)
