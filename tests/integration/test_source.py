"""Source identification from the fixed-volume fills (etid.source): synthetic recovery and the
July 2024 fills (skipped without the lab's data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid.analysis import fills as source
from etid.constants import (
    FLOW,
    KIND_FIXED_VOLUME,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    THETA_REEL,
    TIP,
    TRIAL_COLUMNS,
    T,
)
from etid.data import Trial, TrialInfo
from etid.model.options import preset
from etid.model.registry import REGISTRY
from etid.parameter_sets import ParameterSet
from etid.simulate import simulate

pytestmark = pytest.mark.data

TRUTH = {"Psource_gauge": 20000.0, "Rsource": 1.3e7, "Vhousing": 1.4e-3, "t_start": -0.02}
SEED = 20240723


def synthetic_fill(seed: int = SEED) -> Trial:
    """A closed-vessel fill simulated by etid's exact simulator (no leak, no sensor lag), with
    the lab's ~58 Hz jittered sampling, Gaussian noise (40 Pa, 0.1 L/min) and the flow sensor's
    clipping at 19.98 L/min."""
    rig = {n: REGISTRY[n].default for n in REGISTRY.model_names}
    P_atm = rig["Patm"]
    ps = ParameterSet(
        {
            **rig,
            "Psource": P_atm + TRUTH["Psource_gauge"],
            "Rsource": TRUTH["Rsource"],
            "Vhousing": TRUTH["Vhousing"],
            "PBA_static": source.HELD_BREAKAWAY_PA,  # never reached: the tube never moves
            "PHalt_dyn": source.HELD_STOP_PA,
        }
    )
    opts = preset("evtmod").replace(
        compartments=1, split="housing", L0_m=0.0, initial_moles_exclude_supply_line=False
    )
    traj = simulate(ps, t_end=4.1, dt=2.5e-4, options=opts, record_every=1)
    rng = np.random.default_rng(seed)
    n = 230
    t = np.arange(n) * 0.017 + rng.uniform(-0.003, 0.003, n)
    t[0] = 0.0
    tm = t - TRUTH["t_start"]
    P = np.interp(tm, traj["t"], traj["P_sensor"]) - P_atm + rng.normal(0.0, 40.0, n)
    f = np.interp(tm, traj["t"], traj["f_source"]) + rng.normal(0.0, 0.1 * M3_S_PER_LPM, n)
    f = np.clip(f, 0.0, 19.98 * M3_S_PER_LPM)
    data = pd.DataFrame(
        {
            T: t,
            P_GAUGE: P,
            FLOW: f,
            L_REEL: np.full(n, -0.05241),
            L_DOT_REEL: np.zeros(n),
            TIP: np.full(n, np.nan),
            THETA_REEL: np.zeros(n),
        }
    )[list(TRIAL_COLUMNS)]
    info = TrialInfo(
        id="synthetic_fill",
        file=None,
        hash="synfill0",
        kind=KIND_FIXED_VOLUME,
        campaign="synthetic",
        tube=None,
        trial=None,
        inertia=None,
        friction=None,
        supply_psi=None,
        flow_logging="synthetic: gain 1",
        flow_gain_prior=(0.5, 2.0),
    )
    return Trial(id="synthetic_fill", data=data, info=info, rig=rig)


def test_synthetic_fill_recovers_source_and_volume() -> None:
    trial = synthetic_fill()
    masks = source.fill_masks(trial)
    assert masks.counts()["n_saturated"] > 5  # the clipped peak is masked ...
    assert masks.shutoff_time_s is None
    fit = source.fit_fill(trial, leak=False, flow_sensor=False)
    assert fit.success
    for name, truth in TRUTH.items():
        est, se = fit.values[name], fit.stderr[name]
        assert abs(est - truth) < 3 * se + 1e-12, (name, est, se, truth)
        if name != "t_start":
            assert abs(est / truth - 1) < 0.02, (name, est, truth)
    # the noise level comes back from the reweighting (40 Pa, 0.1 L/min)
    assert 30 < fit.rmse[P_GAUGE] < 50
    assert 0.07 < fit.rmse[FLOW] / M3_S_PER_LPM < 0.13


# ---- the July 2024 fills ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def fills(data_dir: Path) -> tuple[pd.DataFrame, list[source.FillFit]]:
    table, fits = source.fit_fills(data_dir, return_fits=True)
    return table, fits


def test_masks_of_the_fills(data_dir: Path) -> None:
    from etid.trials import load_trial

    counts = {tid: source.fill_masks(load_trial(tid, data_dir)) for tid in source.FILL_IDS}
    lo, md, hi = (counts[t] for t in source.FILL_IDS)
    # low fill: never clipped, never shut; its zeros are trough readings (kept), no dropouts
    assert lo.shutoff_time_s is None
    assert lo.counts()["n_saturated"] == 0
    assert lo.counts()["n_floor_kept"] == 87
    # md/hi: shut at 10.35 s / 8.14 s (flow 0, pressure falling); 24 / 39 clipped samples
    assert md.shutoff_time_s == pytest.approx(10.349, abs=0.01)
    assert hi.shutoff_time_s == pytest.approx(8.143, abs=0.01)
    assert md.counts()["n_saturated"] == 24
    assert hi.counts()["n_saturated"] == 39
    for m in (lo, md, hi):
        assert m.counts()["n_dropouts"] == 0


def test_fill_fits(fills: tuple[pd.DataFrame, list[source.FillFit]]) -> None:
    table, fits = fills
    assert all(f.success for f in fits)
    ps = table["Psource_gauge"].to_numpy()
    # 5.63 / 20.60 / 38.87 kPa gauge; within 3 % of the data's own load-line intercept
    assert np.all(np.diff(ps) > 10_000)
    np.testing.assert_allclose(ps, table["loadline_intercept_Pa"], rtol=0.03)
    # total gas volume 1.32 / 1.42 / 1.22 L: shared within a factor 1.25, near 1.1 × CAD
    V = table["V_total"].to_numpy()
    assert np.all((V > 1.15e-3) & (V < 1.5e-3))
    assert V.max() / V.min() < 1.25
    # leak 1.32 / 1.24 / 1.16e-9 m³/(s·Pa)
    assert np.all((table["G_leak"] > 1.0e-9) & (table["G_leak"] < 1.5e-9))
    # Rsource 8.7e6 / 1.34e7 / 2.0e7: grows with the setting, within a factor 2.5, and NOT
    # consistent within its (AR(1)-inflated) errors: χ²/dof ≈ 17
    R = table["Rsource"].to_numpy()
    assert np.all(np.diff(R) > 0)
    assert R.max() / R.min() < 2.5
    cons = table.attrs["consistency"]
    assert cons["V_total"]["shared"]
    assert not cons["Rsource"]["shared"]
    assert cons["Psource_differs"]
    # fit quality: 39 / 178 / 393 Pa and 0.37 / 0.53 / 0.57 L/min
    assert np.all(table["rmse_P_Pa"] < 450)
    assert np.all(table["rmse_flow_lpm"] < 0.7)


def test_model_free_views(fills: tuple[pd.DataFrame, list[source.FillFit]]) -> None:
    table, _ = fills
    # a linear source would rise equally fast at every setting: 0.19 / 0.36 / 0.48 s
    rise = table["rise_30_90_s"].to_numpy()
    assert np.all(np.diff(rise) > 0.05)
    assert np.all(table["loadline_slope_Pa_s_m3"] < 0)
    # plateau leaks 1.13 / 0.98 / 1.06e-9 m³/(s·Pa)
    assert np.all((table["G_leak_plateau"] > 0.9e-9) & (table["G_leak_plateau"] < 1.3e-9))
    roles = source.classification_table(table)
    assert set(roles["parameter"]) >= {"Vhousing", "Rsource", "Psource", "ET_Res_ratio"}


def test_fills_figure(fills: tuple[pd.DataFrame, list[source.FillFit]], tmp_path: Path) -> None:
    _, fits = fills
    from etid.report.figures.fills import fills_figure

    (png,) = fills_figure(fits, tmp_path / "fills")
    assert png.suffix == ".png" and png.stat().st_size > 50_000
