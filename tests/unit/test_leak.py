"""The leak, G·(P − Patm) out of the housing (physics.leak_flow, registry G_leak): the first
candidate effect of the diagnosis, added as one equation in the model file.

- G = 0 gives back the baseline bit for bit: in the model assembled by ``physics.algebra``
  every quantity equals, exactly, that of the same assembly with the leak term removed, and
  the molar rates are the baseline's equations (f_s − f_T)·ρ_n, f_T·ρ_n, f_s·ρ_n;
- the gas balance with the leak: N(k) = N(0) + Σ_{j<k} (f_s − G·(P_sensor − Patm))·ρ_n·dt,
  for one and two compartments and both splits;
- the exact simulator and the smooth model agree with the leak on (the leak moves the
  exact output far more than their disagreement).
"""

from __future__ import annotations

import numpy as np
import pytest

from etid.constants import SPLIT_HOUSING, SPLIT_SUPPLY_LINE
from etid.model import backend, physics
from etid.model.registry import MODEL_INDEX, REGISTRY
from etid.model.smooth import Smoothing, SmoothModel
from etid.parameter_sets import parameter_set
from etid.simulate import simulate

G_FILLS = 1.2e-9  # m³/(s·Pa), the July fills (docs/notes/fills.md)
STRUCTURES = [
    (1, SPLIT_SUPPLY_LINE),
    (1, SPLIT_HOUSING),
    (2, SPLIT_SUPPLY_LINE),
    (2, SPLIT_HOUSING),
]


def _options(compartments: int, split: str):
    return parameter_set("demo").options(
        "evtmod", compartments=compartments, split=split, L0_m=0.0025
    )


def test_leak_is_registered_off_by_default() -> None:
    p = REGISTRY["G_leak"]
    assert p.default == 0.0 and p.in_model
    assert p.unit == "m³/(s·Pa)"
    assert p.bounds[0] == 0.0 and p.bounds[0] <= G_FILLS <= p.bounds[1]
    assert p.wide_bounds[0] == 0.0  # physical domain: a leak only lets gas out


@pytest.mark.parametrize(("compartments", "split"), STRUCTURES)
def test_no_leak_is_the_baseline_bit_for_bit(compartments: int, split: str) -> None:
    ps = parameter_set("demo")
    assert ps["G_leak"] == 0.0
    opts = _options(compartments, split)
    o = opts.encoded()
    L_tab, R_tab = opts.radius_arrays()
    p = tuple(ps.model_vector())
    with_leak = backend.bind()
    without = backend.bind()
    without.algebra.__globals__["leak_flow"] = lambda P, P_atm, G: 0.0  # the term removed
    rng = np.random.default_rng(1)
    N0 = 101_320.0 * 1.4e-3 / ps["RT"]
    for _ in range(200):
        L, L_dot = rng.uniform(0.0, 0.7), rng.uniform(0.0, 0.6)
        theta, theta_dot = rng.uniform(0.0, 80.0), rng.uniform(0.0, 30.0)
        N1, N2 = N0 * rng.uniform(0.95, 1.4, 2)
        V_et = L * np.pi * ps["ET_radius"] ** 2
        args = (0.0, L, L_dot, theta, theta_dot, N1, N2, V_et, p, o, L_tab, R_tab)
        a = with_leak.algebra(*args)
        b = without.algebra(*args)
        assert a == b  # every field, exactly
        rho = ps["moles_per_m3"]
        if compartments == 2:
            assert a.N1_dot == (a.f_source - a.f_T) * rho
            assert a.N2_dot == a.f_T * rho
        else:
            assert a.N1_dot == a.f_source * rho


@pytest.mark.parametrize(("compartments", "split"), STRUCTURES)
def test_gas_balance_with_the_leak(compartments: int, split: str) -> None:
    ps = parameter_set("demo").with_values(G_leak=G_FILLS)
    dt = 2.5e-4
    traj = simulate(ps, t_end=4.0, dt=dt, options=_options(compartments, split), record_every=1)
    N = traj["N_total"].to_numpy()
    leak = G_FILLS * (traj["P_sensor"].to_numpy() - ps["Patm"])
    net = (traj["f_source"].to_numpy() - leak) * ps["moles_per_m3"] * dt
    expected = N[0] + np.concatenate([[0.0], np.cumsum(net[:-1])])
    np.testing.assert_allclose(N, expected, rtol=1e-9, atol=0.0)
    # and the leak is not negligible: without it the balance fails by far more than rtol
    leak_moles = np.sum(leak[:-1] * ps["moles_per_m3"] * dt)
    assert leak_moles > 1e-4 * N[-1]


def test_exact_and_smooth_agree_with_the_leak() -> None:
    ps = parameter_set("demo")
    leaky = ps.with_values(G_leak=G_FILLS)
    opts = ps.options("evtmod")
    t = np.arange(0.0, 4.0, 0.01)
    exact_on = simulate(leaky, t_end=4.0, options=opts, sample_times=t)["P_sensor"].to_numpy()
    exact_off = simulate(ps, t_end=4.0, options=opts, sample_times=t)["P_sensor"].to_numpy()
    model = SmoothModel(opts)
    p = leaky.model_vector()
    assert p[MODEL_INDEX["G_leak"]] == G_FILLS
    smooth_on = model.simulate(p, t, Smoothing(0.03, 2.5e-4), max_step=6.25e-4)[:, 0]
    agree = float(np.sqrt(np.mean((smooth_on - exact_on) ** 2)))
    effect = float(np.sqrt(np.mean((exact_on - exact_off) ** 2)))
    assert agree < 20.0, f"smooth vs exact with the leak: {agree:.1f} Pa RMS"
    assert effect > 10.0 * agree, f"leak effect {effect:.1f} Pa vs agreement {agree:.1f} Pa"
    # the leak lowers the pressure before the first break-away (gas escapes as it fills)
    i = int(np.argmin(np.abs(t - 0.3)))
    assert exact_on[i] < exact_off[i]
    assert physics.leak_flow(111_320.0, 101_320.0, G_FILLS) == pytest.approx(1.2e-5)
