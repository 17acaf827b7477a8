"""The measurement model (etid.model.sensors): written once, for NumPy and CasADi alike."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etid.model import sensors

P_ATM = 101_320.0
finite = st.floats(-1e3, 1e3, allow_nan=False)


@given(
    P=st.floats(9e4, 2e5),
    f=st.floats(-1e-3, 1e-3),
    L=st.floats(0.0, 1.0),
    dP=st.floats(-4e3, 4e3),
    g=st.floats(0.03, 3.0),
    dL=st.floats(-0.12, 0.05),
)
@settings(max_examples=60, deadline=None)
def test_model_values_invert_readings(P, f, L, dP, g, dL) -> None:
    out = {"P_sensor": P, "f_source": f, "L": L, "L_dot": 0.1}
    nu = sensors.nuisance_values({"P_offset": dP, "flow_gain": g, "L_offset": dL})
    back = sensors.model_values(sensors.readings(out, nu, P_ATM), nu, P_ATM)
    for k, v in out.items():
        assert back[k] == pytest.approx(v, rel=1e-12, abs=1e-12)


def test_casadi_symbols_go_through_the_same_code() -> None:
    """The shooting NLP's predictions are the exact scorer's, symbol for number."""
    x = ca.SX.sym("x", 4)
    nu_sym = {"P_offset": ca.SX.sym("dP"), "flow_gain": ca.SX.sym("g"), "L_offset": 0.01}
    names = ("P_sensor", "f_source", "L", "L_dot")
    sym = sensors.readings({n: x[i] for i, n in enumerate(names)}, nu_sym, P_ATM)
    f = ca.Function(
        "r", [x, nu_sym["P_offset"], nu_sym["flow_gain"]], [sym[s] for s in sensors.SIGNALS]
    )
    vals = np.array([1.1e5, 2e-4, 0.3, 0.05])
    num = sensors.readings(
        dict(zip(names, vals, strict=True)),
        {"P_offset": 150.0, "flow_gain": 0.1, "L_offset": 0.01},
        P_ATM,
    )
    got = [float(v) for v in f(vals, 150.0, 0.1)]
    assert got == pytest.approx([num[s] for s in sensors.SIGNALS], rel=1e-15)


def test_lag_is_the_exact_solution_of_its_ode() -> None:
    """A step through the first-order lag follows 1 − exp(−t/τ) (held input, exact)."""
    dt, tau = 1e-3, 0.05
    y = sensors.lagged(np.ones(400), dt, tau, y_before=0.0)
    t = (np.arange(400) + 1) * dt
    assert y == pytest.approx(1.0 - np.exp(-t / tau), rel=1e-12)
    assert np.array_equal(sensors.lagged(np.arange(5.0), dt, 0.0), np.arange(5.0))


def test_sensed_at_applies_delay_and_rest_before_the_start() -> None:
    t_model = np.arange(0.0, 1.0, 1e-3)
    f = np.where(t_model >= 0.2, 1e-4, 0.0)
    out = {
        "P_sensor": np.full_like(t_model, P_ATM),
        "f_source": f,
        "L": 0 * t_model,
        "L_dot": 0 * t_model,
    }
    nu = {"t_start": 0.1, "flow_delay_s": 0.05}
    t_data = np.array([0.05, 0.34, 0.36])
    r = sensors.sensed_at(t_data, t_model, out, nu, P_ATM)
    # data time 0.05 is before the model starts (0.1): at rest, no flow
    # the step at model time 0.2 reaches the sensor at data time 0.1 + 0.2 + 0.05 = 0.35
    assert r["flow"] == pytest.approx([0.0, 0.0, 1e-4])
    assert r["pressure"] == pytest.approx([0.0, 0.0, 0.0])
