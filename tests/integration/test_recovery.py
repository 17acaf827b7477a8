"""Recovery of a synthetic trial made with options the defaults do not use: two compartments
with the housing split (the fit's default is the supply-line split), hi brake torque, lab-like
correlated noise, quantised encoder. The fit starts far from the truth and must reach the
noise level: each signal's RMSE within 1.2× of the truth's own RMSE on the same data."""

from __future__ import annotations

import pytest

from etid.data import read_recording
from etid.fitting.fit import fit
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem
from etid.fitting.truth import truth_scores
from etid.model.options import preset
from etid.parameter_sets import parameter_set
from etid.synthetic import SyntheticSpec, write_trial

pytestmark = pytest.mark.slow

TRUTH = {
    "Tau_coulomb": 12e-3,
    "Psource": 118.5e3,
    "PBA_static": 113e3,
    "PHalt_dyn": 110e3,
    "Kdrag": 1.5,
    "K2drag": 1.0,
    "Rsource": 1.1e8,
    "ET_Res_ratio": 0.45,
}
FAR = {  # the fit's start: every free parameter far from the truth
    "Tau_coulomb": 2e-3,
    "Psource": 140e3,
    "PBA_static": 117e3,
    "PHalt_dyn": 100e3,
    "Kdrag": 5.0,
    "K2drag": 3.5,
    "Rsource": 8.5e7,
    "ET_Res_ratio": 0.32,
    "threshold_taper": 3000.0,
    "Lmax": 0.75,
}


def test_fit_reaches_noise_level_from_far(tmp_path):
    mo = preset("evtmod", compartments=2, split="housing")
    truth = parameter_set("demo").with_values(name="truth", **TRUTH)
    spec = SyntheticSpec(
        truth,
        mo,
        duration_s=3.5,
        seed=12,
        nuisance={"flow_gain": 0.1, "P_offset": -300.0, "L_offset": -0.04, "t_start": -0.06},
        friction="hi",
    )
    files = write_trial(spec, tmp_path / "housing_hi")
    trial = read_recording(files.csv, rig=files.rig)
    options = FitOptions(
        compartments=2,
        split="housing",
        n_screen=256,
        n_starts=2,
        n_polish=1,
        polish_maxfev=300,
        stages=((3.0, 5e-3, 1e-2, 30), (1.0, 3e-3, 6e-3, 15)),
        cma_maxfevals=2000,
    )
    start = parameter_set("demo").with_values(name="far", **FAR)
    res = fit(make_problem(trial, options, start=start))
    got = res.rmse["exact"].as_dict()
    want = truth_scores(trial, files.truth, options).as_dict()
    for s in ("pressure_kPa", "flow_Lmin", "length_mm"):
        assert got[s] <= 1.2 * want[s], (s, got[s], want[s])
    assert "optimum" in res.summary()
