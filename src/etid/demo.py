"""The built-in synthetic trial ``demo``: every command of the README runs without the lab data.

The exact simulator (preset ``evtmod``) runs the ``demo`` parameter set for 6 s; the rig's
sensors are imitated: samples every 20 ms with ±4 ms jitter (the lab's ~50 Hz logging), the
nuisance values of the set (flow gain, pressure and length offsets, start time) and Gaussian
noise of σ = 60 Pa on pressure, 0.1 L/min on logged flow, 0.5 mm on the reel length and
5 mm/s on its speed, from an explicit seed.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pandas as pd

from etid.constants import (
    DEMO_TRIAL,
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
from etid.model.registry import REGISTRY
from etid.model.sensors import measured, nuisance_values
from etid.parameter_sets import parameter_set

DEMO_SEED = 20240523
DEMO_DURATION_S = 6.0
DEMO_NOISE = {
    P_GAUGE: 60.0,  # Pa
    FLOW: 0.1 * M3_S_PER_LPM,  # m³/s (logged)
    L_REEL: 0.5e-3,  # m
    L_DOT_REEL: 5e-3,  # m/s
}
"""Standard deviations of the demo's sensor noise (SI units)."""


def demo_data(seed: int = DEMO_SEED) -> pd.DataFrame:
    """The demo recording as a tidy trial DataFrame (``TRIAL_COLUMNS``)."""
    from etid.simulate import simulate

    ps = parameter_set("demo")
    nu = nuisance_values(ps.values)
    rng = np.random.default_rng(seed)
    n = int(DEMO_DURATION_S / 0.02)
    t = np.arange(n) * 0.02 + rng.uniform(-0.004, 0.004, n)
    t[0] = 0.0
    traj = simulate(ps, t_end=DEMO_DURATION_S + 0.1, dt=2.5e-4, record_every=1)
    model_t = np.clip(t - nu["t_start"], 0.0, None)
    sensed = measured(traj, nu, ps["Patm"])
    df = pd.DataFrame({T: t})
    tt = sensed[T].to_numpy()
    for col in (P_GAUGE, FLOW, L_REEL):
        df[col] = np.interp(t, tt, sensed[col].to_numpy()) + rng.normal(0, DEMO_NOISE[col], n)
    df[L_DOT_REEL] = np.interp(model_t, traj["t"], traj["L_dot"]) + rng.normal(
        0, DEMO_NOISE[L_DOT_REEL], n
    )
    df[TIP] = df[L_REEL]
    df[THETA_REEL] = np.nan
    return df[list(TRIAL_COLUMNS)]


@lru_cache(maxsize=1)
def _demo_cached():
    from etid.data import Trial, TrialInfo, data_sha256

    data = demo_data()
    info = TrialInfo(
        id=DEMO_TRIAL,
        file=None,
        hash="demo0000",
        kind=KIND_SYNTHETIC,
        campaign="synthetic",
        tube=None,
        trial=None,
        inertia="hi",
        friction="lo",
        supply_psi=None,
        flow_logging="synthetic: true gain 1.0, fitted like any trial",
        flow_gain_prior=(0.3, 3.0),
        reference_set=None,
        reference_set_jul23=None,
        meta=None,
        aliases=("synthetic",),
    )
    ps = parameter_set("demo")
    rig = {k: v for k, v in ps.values.items() if REGISTRY[k].role == ROLE_KNOWN}
    return Trial(id=DEMO_TRIAL, data=data, info=info, path=None, sha256=data_sha256(data), rig=rig)


def demo_trial():
    """The synthetic ``demo`` trial (its data are the same on every machine)."""
    t = _demo_cached()
    return replace(t, data=t.data.copy())
