"""The synthetic-trial generator: the files read back as the truth plus the stated noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from etid import cli
from etid.constants import (
    FLOW,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    ROLE_KNOWN,
    THETA_REEL,
    T,
)
from etid.data import read_recording
from etid.model import exact
from etid.model.options import preset
from etid.model.registry import REGISTRY
from etid.parameter_sets import parameter_set
from etid.synthetic import (
    ENCODER_STEP_RAD,
    NoiseSpec,
    SyntheticSpec,
    correlated_noise,
    sample_times,
    simulate_truth,
    spool_angle,
    spool_length_mm,
    write_trial,
)

NUISANCE = {"flow_gain": 0.1, "P_offset": 250.0, "L_offset": -0.05, "t_start": -0.08}


def _spec(seed: int = 3, **kw) -> SyntheticSpec:
    mo = preset("evtmod", compartments=1, initial_moles_exclude_supply_line=False)
    return SyntheticSpec(
        parameter_set("demo"), mo, duration_s=4.0, seed=seed, nuisance=NUISANCE, **kw
    )


def test_reads_back_as_truth_plus_noise(tmp_path):
    spec = _spec()
    files = write_trial(spec, tmp_path / "syn")
    trial = read_recording(files.csv, rig=files.rig)
    d = trial.data
    rows = simulate_truth(spec, d[T].to_numpy())
    P_atm = spec.params["Patm"]
    truth = {
        P_GAUGE: rows[:, exact.C_PSENS] - P_atm + NUISANCE["P_offset"],
        FLOW: NUISANCE["flow_gain"] * rows[:, exact.C_FS],
        L_REEL: rows[:, exact.C_L] + NUISANCE["L_offset"],
    }
    sigma = {
        P_GAUGE: spec.noise.pressure_Pa,
        FLOW: spec.noise.flow_lpm * M3_S_PER_LPM,
        L_REEL: spec.noise.length_mm * 1e-3,
    }
    for col, y in truth.items():
        rms = float(np.sqrt(np.mean((d[col].to_numpy() - y) ** 2)))
        assert 0.4 * sigma[col] < rms < 2.0 * sigma[col], (col, rms, sigma[col])
    # the rig file's known values reach the trial; the reel speed column is the lab's
    assert trial.rig["Vhousing"] == spec.params["Vhousing"]
    assert np.all(np.isfinite(d[L_DOT_REEL]))
    assert float(np.max(d[L_DOT_REEL])) > 0.1  # m/s: the bursts show in the speed


def test_one_compartment_physical_start_at_atmosphere():
    spec = _spec()
    rows = simulate_truth(spec, np.array([0.0, 0.02]))
    # the model starts from rest at data time t_start; at model time 0 it is at Patm
    first = exact.run(spec.params.model_vector(), spec.options, 5e-5, 3, np.arange(1))
    assert first[0, exact.C_PSENS] == pytest.approx(spec.params["Patm"], rel=1e-12)
    assert rows[0, exact.C_PSENS] > spec.params["Patm"]  # 80 ms later it has risen


def test_encoder_is_quantised_and_length_derived_from_it(tmp_path):
    files = write_trial(_spec(), tmp_path / "syn")
    trial = read_recording(files.csv, rig=files.rig)
    theta = trial.data[THETA_REEL].to_numpy()
    k = theta / ENCODER_STEP_RAD
    assert np.max(np.abs(k - np.rint(k))) < 1e-6
    assert len(np.unique(np.rint(k))) > 100  # it moves
    L_mm = trial.data[L_REEL].to_numpy() * 1e3
    assert np.allclose(spool_length_mm(theta, L_mm[0]), L_mm, atol=1e-9)
    # the spool relation is inverted exactly on its rising branch
    th = np.linspace(0, 110, 50)
    assert np.allclose(spool_angle(spool_length_mm(th, -40.0), -40.0), th, atol=1e-9)


@pytest.mark.parametrize("tau, smooth", [(0.05, 3), (0.0, 3), (0.1, 1)])
def test_noise_is_correlated_as_specified(tau, smooth):
    rng = np.random.default_rng(11)
    t = np.arange(40000) * 0.02
    x = correlated_noise(t, 2.0, tau, smooth, rng)
    assert np.std(x) == pytest.approx(2.0, rel=0.05)
    # autocorrelation of a moving average (width m) of AR(1) with ρ = exp(−Δt/τ)
    rho = math.exp(-0.02 / tau) if tau > 0 else 0.0
    i = np.arange(smooth)

    def r(k: int) -> float:
        return float(np.sum(rho ** np.abs(k + i[:, None] - i[None, :])))

    for lag in (1, 2, 5):
        expected = r(lag) / r(0)
        xc = x - x.mean()
        got = float(np.dot(xc[:-lag], xc[lag:]) / np.dot(xc, xc))
        assert got == pytest.approx(expected, abs=0.03), lag


def test_sampling_like_the_lab():
    t = sample_times(30.0, np.random.default_rng(5))
    dt = np.diff(t)
    assert 0.019 < dt.mean() < 0.021
    assert 0.011 <= dt.min() and dt.max() <= 0.031
    d = dt - dt.mean()
    assert float(np.dot(d[:-1], d[1:]) / np.dot(d, d)) < -0.5  # alternating short/long


def test_seed_reproduces_bit_for_bit(tmp_path):
    a = write_trial(_spec(seed=4), tmp_path / "a")
    b = write_trial(_spec(seed=4), tmp_path / "b")
    c = write_trial(_spec(seed=5), tmp_path / "c")
    assert a.csv.read_bytes() == b.csv.read_bytes()
    assert a.truth.read_text() == b.truth.read_text().replace('"b.', '"a.')
    assert a.csv.read_bytes() != c.csv.read_bytes()


def test_files_pass_etid_check(tmp_path, capsys):
    files = write_trial(_spec(noise=NoiseSpec(pressure_Pa=80.0)), tmp_path / "syn")
    assert cli.main(["check", str(files.csv), "--rig", str(files.rig)]) == 0
    out = capsys.readouterr().out
    n_known = len(REGISTRY.names(ROLE_KNOWN))  # every known parameter of the set, effects' too
    assert f"{n_known} known parameters" in out and "friction lo" in out


def test_sensor_lag_reaches_the_recording(tmp_path):
    """A first-order flow lag in the nuisance values is in the written flow (it was dropped
    before): the lagged recording reads below the unlagged one while the flow rises, and
    it matches the truth through the same lag."""
    lag_s = 0.15
    plain = read_recording(write_trial(_spec(), tmp_path / "plain").csv).data
    spec = SyntheticSpec(
        _spec().params,
        _spec().options,
        duration_s=4.0,
        seed=3,
        nuisance={**NUISANCE, "flow_lag_s": lag_s},
    )
    lagged = read_recording(write_trial(spec, tmp_path / "lagged").csv).data
    t = plain[T].to_numpy()
    rise = (t > 0.0) & (t < 0.1)  # the valve has just opened: the flow is rising
    assert np.mean(lagged[FLOW].to_numpy()[rise]) < 0.7 * np.mean(plain[FLOW].to_numpy()[rise])
    # the same data times, pressure untouched (its own lag is off)
    np.testing.assert_allclose(lagged[T].to_numpy(), t)
    np.testing.assert_allclose(lagged[P_GAUGE].to_numpy(), plain[P_GAUGE].to_numpy(), atol=1.0)
