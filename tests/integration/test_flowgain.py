"""The flow-sensor gain from the gas mass balance (etid.flowgain): synthetic recovery with
etid's exact simulator and the lab's eversion trials (skipped without the data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid.analysis import flowgain
from etid.constants import (
    FLOW,
    KIND_SYNTHETIC,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    ROLE_KNOWN,
    THETA_REEL,
    TIP,
    TRIAL_COLUMNS,
    T,
)
from etid.data import Trial, TrialInfo
from etid.model.registry import REGISTRY
from etid.model.sensors import measured, nuisance_values
from etid.parameter_sets import parameter_set
from etid.simulate import simulate

pytestmark = pytest.mark.data

TRUE_GAIN = 0.1


def synthetic_eversion(compartments: int, seed: int = 20240524) -> Trial:
    """The demo set run by the exact simulator with flow_gain = 0.1 (the May logging), sampled
    every 20 ± 4 ms with noise (60 Pa, 0.01 L/min logged, 0.5 mm)."""
    ps = parameter_set("demo").with_values(flow_gain=TRUE_GAIN)
    opts = ps.options()
    if compartments == 1:
        opts = opts.replace(compartments=1, initial_moles_exclude_supply_line=False)
    traj = simulate(ps, t_end=6.2, record_every=1, options=opts)
    sensed = measured(traj, nuisance_values(ps.values), ps["Patm"])
    rng = np.random.default_rng(seed)
    n = 300
    t = np.arange(n) * 0.02 + rng.uniform(-0.004, 0.004, n)
    t[0] = 0.0
    noise = {P_GAUGE: 60.0, FLOW: 0.01 * M3_S_PER_LPM, L_REEL: 0.5e-3}
    data = pd.DataFrame({T: t})
    for c, sd in noise.items():
        data[c] = np.interp(t, sensed[T], sensed[c]) + rng.normal(0.0, sd, n)
    for c in (L_DOT_REEL, TIP, THETA_REEL):
        data[c] = np.nan
    info = TrialInfo(
        id=f"synthetic_{compartments}c",
        file=None,
        hash="syngain0",
        kind=KIND_SYNTHETIC,
        campaign="synthetic",
        tube=None,
        trial=None,
        inertia="hi",
        friction="lo",
        supply_psi=None,
        flow_logging=f"synthetic: gain {TRUE_GAIN}",
        flow_gain_prior=(0.03, 3.0),
    )
    rig = {k: v for k, v in ps.values.items() if REGISTRY[k].role == ROLE_KNOWN}
    return Trial(id=info.id, data=data[list(TRIAL_COLUMNS)], info=info, rig=rig)


def test_synthetic_one_compartment_recovers_gain() -> None:
    trial = synthetic_eversion(1)
    assert np.ptp(trial.data[L_REEL]) > 0.4  # it everts to the end stop
    est = flowgain.mass_balance_gain(trial)  # leak 0, V = 1.1·Vhousing, Patm 101 320 Pa
    # 0.0996 ± 0.0010: within 1 % and 3 bootstrap errors
    assert abs(est.value / TRUE_GAIN - 1) < 0.01
    assert abs(est.value - TRUE_GAIN) < 3 * est.stderr
    assert est.systematic_low < TRUE_GAIN < est.systematic_high
    assert abs(est.g_regression / TRUE_GAIN - 1) < 0.02
    # the joint fit finds no leak where there is none (−0.6 ± 1.8e-10 m³/(s·Pa))
    fit = flowgain.mass_balance_gain(trial, leak_G="fit", systematics=False)
    assert abs(fit.leak_G_joint) < 3 * fit.leak_G_joint_se
    assert abs(fit.value / TRUE_GAIN - 1) < 0.02


def test_synthetic_supply_line_split_recovers_gain() -> None:
    # the evtmod split keeps the supply line ~3–6 kPa above the sensed housing pressure; the
    # mass balance (housing pressure everywhere) then reads 2.2 % low: 0.0978
    est = flowgain.mass_balance_gain(synthetic_eversion(2))
    assert abs(est.value / TRUE_GAIN - 1) < 0.03


# ---- the lab's trials ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def table(data_dir: Path) -> pd.DataFrame:
    return flowgain.gain_table(data_dir)


def test_may_gains(table: pd.DataFrame) -> None:
    may = table[table["campaign"] == "2024-05"]
    assert len(may) == 9
    assert np.all((may["value"] > 0.03) & (may["value"] < 0.3))
    # verified: 0.083–0.089 with the pooled May leak (mean 0.0867, sd 0.0024, 1/g = 11.5),
    # 0.090–0.105 without any leak
    assert np.all((may["value"] > 0.080) & (may["value"] < 0.092))
    assert np.all((may["g_no_leak"] > 0.088) & (may["g_no_leak"] < 0.107))
    assert np.all(may["systematic_low"] < may["value"])
    assert np.all(may["value"] < may["systematic_high"])
    s = table.attrs["summary"]["2024-05"]
    assert 11.0 < s["factor_mean"] < 12.0
    # pooled May leak 5.0 ± 1.5e-10 m³/(s·Pa): well below July's
    assert 2e-10 < s["leak_pooled"] < 8e-10


def test_july_control(table: pd.DataFrame) -> None:
    jul = table[table["campaign"] == "2024-07-23"]
    assert len(jul) == 3
    # verified: 1.028 / 1.075 / 1.080 in the model's convention (K = 1.096e5 Pa), i.e.
    # 0.95 / 0.99 / 1.00 in a 101 325 Pa standard-flow convention
    assert np.all((jul["value"] > 1.0) & (jul["value"] < 1.12))
    assert np.all((jul["g_standard"] > 0.93) & (jul["g_standard"] < 1.04))
    # without the rig's leak the control fails (1.37–1.84)
    assert np.all(jul["g_no_leak"] > 1.3)
    s = table.attrs["summary"]
    # the July eversion trials' pooled leak (1.33e-9) agrees with the fills' plateau leak
    # (0.98–1.13e-9) within 40 %
    ratio = s["2024-07-23"]["leak_pooled"] / np.mean(s["fills_leak_plateau"])
    assert 0.8 < ratio < 1.4


def test_gain_figure(table: pd.DataFrame, tmp_path: Path, data_dir: Path) -> None:
    from etid.report.figures.gain import gain_figure

    (png,) = gain_figure(table, tmp_path / "gain", data_dir=data_dir)
    assert png.suffix == ".png" and png.stat().st_size > 50_000
