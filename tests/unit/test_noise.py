"""The data's own noise level, a fit's residuals against it, and the search's verdict."""

from __future__ import annotations

import numpy as np
import pytest

from etid.data import read_recording
from etid.fitting import optimum
from etid.fitting.noise import noise_level, noise_ratios
from etid.fitting.options import FitOptions
from etid.fitting.problem import FitProblem, base_parameter_set
from etid.model.options import preset
from etid.parameter_sets import parameter_set
from etid.synthetic import SyntheticSpec, truth_values, write_trial


def test_noise_level_is_the_white_noise_under_a_slow_signal():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 5.0, 5000)
    sigma = 0.3
    y = 40.0 * np.sin(2 * np.pi * 0.2 * t) + sigma * rng.standard_normal(len(t))
    assert noise_level(y) == pytest.approx(sigma, rel=0.05)
    assert noise_level(y, floor_fraction=0.02) == pytest.approx(0.02 * np.ptp(y))


def test_residuals_at_the_truth_are_closer_to_the_noise_than_elsewhere(tmp_path):
    mo = preset("evtmod", compartments=1, initial_moles_exclude_supply_line=False)
    nuisance = {"flow_gain": 0.1, "P_offset": 250.0, "L_offset": -0.05, "t_start": -0.08}
    spec = SyntheticSpec(parameter_set("demo"), mo, duration_s=3.0, seed=4, nuisance=nuisance)
    files = write_trial(spec, tmp_path / "syn")
    trial = read_recording(files.csv, rig=files.rig)
    problem = FitProblem(trial, FitOptions(), mo, base_parameter_set(trial, mo))
    truth = truth_values(files.truth)
    at_truth = noise_ratios(problem, truth)
    assert set(at_truth) == set(problem.fitted_signals())
    off = noise_ratios(problem, {**truth, "Psource": 1.05 * truth["Psource"]})
    assert all(np.isfinite(v) and v > 0.5 for v in at_truth.values()), at_truth
    assert off["pressure"] > 2.0 * at_truth["pressure"], (at_truth, off)


def _result(Js: list[float]) -> optimum.SearchResult:
    runs = [optimum.RunResult(J, {}, J + 5.0, 100, 1.0) for J in Js]
    best = min(Js)
    return optimum.SearchResult(
        J=best,
        values={},
        runs=runs,
        n_agree=optimum._n_agree(runs, best),
        events=3,
        nfev=100 * len(Js),
        wall_time_s=1.0,
    )


def test_verdict_reached_only_when_two_runs_agree():
    agree = _result([-20.0, -20.0 + 0.5 * optimum.AGREE_TOL, -15.0])
    alone = _result([-20.0, -20.0 + 2.0 * optimum.AGREE_TOL, -15.0])
    assert agree.reached and agree.n_agree == 2
    assert not alone.reached and alone.n_agree == 1
    ratios = {"pressure": 1.5, "flow": 2.0 * optimum.NOISE_RATIO_NAMED}
    text = optimum.verdict_text(agree, ratios)
    assert text.startswith("optimum reached: 2 of 3")
    assert f"above {optimum.NOISE_RATIO_NAMED:g}× the noise: flow" in text
    assert "pressure 1.5×" in text
    assert optimum.verdict_text(alone, ratios).startswith("optimum NOT confirmed: 1 of 3")
    assert "every signal within" in optimum.verdict_text(agree, {"pressure": 1.5})
    assert "last search" not in optimum.verdict_text(alone, ratios)


def test_verdict_says_when_the_last_search_beat_every_run():
    """The final search's point is better than every run: not confirmed, and says why."""
    res = _result([-20.0, -20.0 + 0.5 * optimum.AGREE_TOL])
    res.J = -21.0
    res.n_agree = optimum._n_agree(res.runs, res.J)
    text = optimum.verdict_text(res, {})
    assert text.startswith("optimum NOT confirmed: 0 of 2")
    assert "went 1 lower" in text


def test_verdict_names_a_forced_run_far_below_the_optimum():
    """Runs whose forced stage fitted the data's switching much better than the optimum
    reproduces it: the verdict says so (whether or not the runs agree); a forced J near the
    optimum's, or no forced run, says nothing."""
    res = _result([-20.0, -20.0 + 0.5 * optimum.AGREE_TOL])
    assert optimum.forced_gap(res) is None
    res.runs[1].stages["forced"] = -20.0 - 2.0 * optimum.FORCED_GAP_NAMED
    assert optimum.forced_gap(res) == pytest.approx(2.0 * optimum.FORCED_GAP_NAMED)
    text = optimum.verdict_text(res, {"pressure": 1.5})
    assert text.startswith("optimum reached: 2 of 2")
    assert "switching, imposed, fits 3 lower in J" in text
    assert text.index("imposed") < text.index("residual RMS")
    res.runs[1].stages["forced"] = -20.0 - 0.5 * optimum.FORCED_GAP_NAMED
    assert "imposed" not in optimum.verdict_text(res, {"pressure": 1.5})
