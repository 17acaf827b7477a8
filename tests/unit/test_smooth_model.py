"""The smooth CasADi model (etid.model.smooth): it converges to the exact simulator as the
switching sharpens, its derivatives match central differences, it runs the very code of
etid.model.physics, and its mode state keeps the GROWING/STUCK hysteresis.

Convergence, measured on the demo set (evtmod preset, the whole 6 s run, outputs every 10 ms),
RMS error against the exact simulator at dt = 2.5e-4 s:

==========  =======  ============  ===========  =========  ===========================
smoothing   τ_g [s]  max step [s]  P_sensor     L          (logistic steps, before the
                                                           quintic smoothstep)
==========  =======  ============  ===========  =========  ===========================
1.0         2e-3     5e-3          62.8 Pa      1.73 mm    723 Pa, 19.7 mm
0.3         1e-3     2.5e-3        10.2 Pa      0.29 mm    211 Pa, 5.8 mm
0.1         5e-4     1.25e-3       7.2 Pa       0.21 mm    58 Pa, 1.6 mm
0.03        2.5e-4   6.25e-4       3.1 Pa       0.09 mm    11.9 Pa, 0.33 mm
==========  =======  ============  ===========  =========  ===========================

Asserted: the error falls strictly from stage to stage, by ≥ 5× from the first to the last,
and at the sharpest stage is below 20 Pa (the golden-trajectory tolerance) and 0.5 mm.

Derivatives: ∂x⁺/∂(x, q) of one 10 ms RK4 interval (4 sub-steps, smoothing 0.3) by CasADi
against central differences, at five states of the run (pressurising, mid break-away,
growing, mid stop, coasting to rest). Rows are scaled by the states' magnitudes, columns by
the variables'; each column must agree to 1e-5 of its norm (+1e-9 for columns at round-off
level) for at least one of the relative steps 1e-3 … 1e-7 (truncation dominates the large
steps near a switch, round-off the small ones). Measured worst: 7e-7 of the column norm.
"""

from __future__ import annotations

import itertools
import types

import casadi as ca
import numpy as np
import pytest

from etid.model import backend, exact, physics
from etid.model.registry import MODEL_INDEX, MODEL_NAMES, REGISTRY
from etid.model.smooth import Smoothing, SmoothModel, smooth_primitives
from etid.parameter_sets import parameter_set
from etid.simulate import simulate

WINDOW_S = 6.0
OUTPUT_DT_S = 0.01
STAGES = (  # smoothing, τ_g, max RK4 step (≤ 2.5 τ_g)
    (1.0, 2e-3, 5e-3),
    (0.3, 1e-3, 2.5e-3),
    (0.1, 5e-4, 1.25e-3),
    (0.03, 2.5e-4, 6.25e-4),
)
TOL_P_RMS_PA = 20.0
TOL_L_RMS_M = 0.5e-3
MIN_TOTAL_GAIN = 5.0

# derivative check
JAC_STAGE = Smoothing(0.3, 1e-3)
JAC_H_S = 0.01  # one shooting interval
JAC_N_SUB = 4
FD_REL_STEPS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
JAC_RTOL = 1e-5  # of the column norm
JAC_ATOL = 1e-9  # scaled units; the differences' round-off is ≈ 1e-11 … 1e-8
JAC_WINDOW_S = 3.0
STATE_SCALE = {"L": 0.1, "L_dot": 0.1, "N1": 6e-3, "N2": 6e-2, "V_et": 1e-4, "g": 1.0}


@pytest.fixture(scope="module")
def demo():
    ps = parameter_set("demo")
    opts = ps.options("evtmod")
    return ps, opts, SmoothModel(opts)


@pytest.fixture(scope="module")
def demo_states(demo) -> dict[str, np.ndarray]:
    """States of the smooth demo run (JAC_STAGE, every 1 ms) in five phases of the first
    burst, found by the mode state g and the speed."""
    ps, _, model = demo
    t = np.arange(0.0, JAC_WINDOW_S, 1e-3)
    x = model.simulate(ps.model_vector(), t, JAC_STAGE, max_step=2.5e-3, outputs=model.state_names)
    g, v = x[:, model.index("g")], x[:, model.index("L_dot")]
    switching = (g > 0.05) & (g < 0.95)
    i_grow = int(np.argmax((g > 0.999) & (v > 0.1)))
    picks = {
        "pressurising": int(np.argmin(np.abs(t - 0.5))),
        "mid break-away": int(np.argmax(switching)),
        "growing": i_grow,
        "mid stop": i_grow + int(np.argmax(switching[i_grow:])),
        "coasting": i_grow + int(np.argmax((g[i_grow:] < 1e-3) & (v[i_grow:] > 0.01))),
    }
    states = {name: x[i] for name, i in picks.items()}
    # the phases were found (argmax returns 0 when nothing matches)
    assert states["pressurising"][model.index("L_dot")] == 0.0
    assert 0.05 < states["mid break-away"][model.index("g")] < 0.95
    assert 0.05 < states["mid stop"][model.index("g")] < 0.95
    assert states["mid stop"][model.index("L_dot")] > 0.05
    assert states["coasting"][model.index("g")] < 1e-3
    return states


# ---- (1) smooth → exact --------------------------------------------------------------------
def test_smooth_converges_to_exact(demo) -> None:
    ps, opts, model = demo
    t = np.arange(0.0, WINDOW_S, OUTPUT_DT_S)
    ex = simulate(ps, t_end=WINDOW_S, dt=2.5e-4, options=opts, sample_times=t)
    np.testing.assert_allclose(ex["t"], t, atol=1e-12)
    err_p, err_l = [], []
    for k, tau, max_step in STAGES:
        y = model.simulate(
            ps.model_vector(), t, Smoothing(k, tau), max_step=max_step, outputs=("P_sensor", "L")
        )
        err_p.append(float(np.sqrt(np.mean((y[:, 0] - ex["P_sensor"].to_numpy()) ** 2))))
        err_l.append(float(np.sqrt(np.mean((y[:, 1] - ex["L"].to_numpy()) ** 2))))
    msg = f"RMS errors P {np.round(err_p, 1)} Pa, L {np.round(np.array(err_l) * 1e3, 3)} mm"
    for e in (err_p, err_l):
        for coarse, fine in itertools.pairwise(e):
            assert fine < coarse, msg
        assert e[-1] * MIN_TOTAL_GAIN < e[0], msg
    assert err_p[-1] < TOL_P_RMS_PA, msg
    assert err_l[-1] < TOL_L_RMS_M, msg


def test_initial_state_matches_exact(demo) -> None:
    ps, opts, model = demo
    x0 = np.array(model.initial_state(ps.model_vector())).ravel()
    row = simulate(ps, t_end=0.01, options=opts, record_every=1).iloc[0]
    s = dict(zip(model.state_names, x0, strict=True))
    assert s["L"] == row["L"] == opts.L0_m
    assert s["N1"] + s["N2"] == pytest.approx(row["N_total"], rel=1e-14)
    assert s["V_et"] == pytest.approx(row["V_et"], rel=1e-14)
    assert s["g"] == 0.0  # starts STUCK, as the exact model (section 2.1)


# ---- (2) derivatives -------------------------------------------------------------------------
def _jacobian_check(model: SmoothModel, x0: np.ndarray, p: np.ndarray) -> tuple[float, str]:
    """Worst ratio ‖error‖ / (rtol·‖column‖ + atol) over the columns of ∂x⁺/∂(x, q) (≤ 1
    passes), rows scaled by the states' magnitudes and columns by the variables', each column
    at its best difference step; and the name of the worst column."""
    F = model.rk4_function(JAC_STAGE, JAC_N_SUB)
    xs, qs = ca.SX.sym("x", model.nx), ca.SX.sym("q", model.np)
    jac = ca.Function("dF", [xs, qs], [ca.jacobian(F(xs, qs, JAC_H_S), ca.vertcat(xs, qs))])
    J_ad = np.array(jac(x0, p))

    row_scale = np.array([STATE_SCALE[n] for n in model.state_names])
    col_scale = np.concatenate(
        [
            np.maximum(np.abs(x0), row_scale),
            [max(abs(p[i]), REGISTRY[n].magnitude) for i, n in enumerate(MODEL_NAMES)],
        ]
    )
    names = [*model.state_names, *MODEL_NAMES]
    v0 = np.concatenate([x0, p])

    def f(v: np.ndarray) -> np.ndarray:
        return np.array(F(v[: model.nx], v[model.nx :], JAC_H_S)).ravel()

    worst, worst_name = 0.0, ""
    for k in range(len(v0)):
        col = J_ad[:, k] / row_scale * col_scale[k]
        allowed = JAC_RTOL * np.linalg.norm(col) + JAC_ATOL
        ratio = np.inf
        for rel in FD_REL_STEPS:
            e = np.zeros_like(v0)
            e[k] = rel * col_scale[k]
            d = (f(v0 + e) - f(v0 - e)) / (2.0 * e[k])
            err = (d - J_ad[:, k]) / row_scale * col_scale[k]
            ratio = min(ratio, np.linalg.norm(err) / allowed)
        if ratio > worst:
            worst, worst_name = ratio, names[k]
    return worst, worst_name


@pytest.mark.parametrize(
    "phase", ["pressurising", "mid break-away", "growing", "mid stop", "coasting"]
)
def test_rk4_jacobian_matches_central_differences(demo, demo_states, phase: str) -> None:
    ps, _, model = demo
    worst, name = _jacobian_check(model, demo_states[phase], ps.model_vector())
    assert worst <= 1.0, f"{phase}: column {name} off by {worst:.2g} × the tolerance"


def test_jacobian_through_a_reduced_parameter_vector(demo, demo_states) -> None:
    """``p_of_q``: decision variables q = (Kdrag, log10 Rsource), the rest held at the demo."""
    ps, _, model = demo
    p = ps.model_vector()
    q = ca.SX.sym("q", 2)
    full = [p[i] for i in range(len(p))]
    full[MODEL_INDEX["Kdrag"]] = q[0]
    full[MODEL_INDEX["Rsource"]] = 10.0 ** q[1]
    p_of_q = ca.Function("p_of_q", [q], [ca.vertcat(*full)])
    F = model.rk4_function(JAC_STAGE, JAC_N_SUB, p_of_q=p_of_q)
    x0 = demo_states["growing"]
    q0 = np.array([ps["Kdrag"], np.log10(ps["Rsource"])])
    xs, qs = ca.SX.sym("x", model.nx), ca.SX.sym("q", 2)
    J = np.array(ca.Function("dFdq", [xs, qs], [ca.jacobian(F(xs, qs, JAC_H_S), qs)])(x0, q0))
    row_scale = np.array([STATE_SCALE[n] for n in model.state_names])
    for k in range(2):
        step = 1e-6 * abs(q0[k])
        e = np.zeros(2)
        e[k] = step
        d = (np.array(F(x0, q0 + e, JAC_H_S)) - np.array(F(x0, q0 - e, JAC_H_S))).ravel()
        d /= 2.0 * step
        col = J[:, k] / row_scale
        assert np.linalg.norm(col) > 0
        assert np.linalg.norm(d / row_scale - col) <= JAC_RTOL * np.linalg.norm(col) + JAC_ATOL
    # the reduced function agrees with the full one at the same parameters
    F_full = model.rk4_function(JAC_STAGE, JAC_N_SUB)
    np.testing.assert_allclose(
        np.array(F(x0, q0, JAC_H_S)), np.array(F_full(x0, p, JAC_H_S)), rtol=1e-12
    )


# ---- (3) the physics is written once ----------------------------------------------------------
PHYSICS = {
    n: f
    for n, f in backend.physics_functions().items()
    if n not in backend.PRIMITIVES  # the switching primitives are what the backends replace
}


def test_physics_module_has_the_model_functions() -> None:
    for name in ("eversion_force", "drag_force", "pressure_thresholds", "source_flow", "radius"):
        assert name in PHYSICS


@pytest.mark.parametrize("name", sorted(PHYSICS))
def test_backends_share_the_physics_code(name: str) -> None:
    code = PHYSICS[name].__code__
    smooth = backend.bind(smooth_primitives(0.3))
    assert getattr(smooth, name).__code__ is code
    assert getattr(exact.ph, name).py_func.__code__ is code


def test_backends_differ_only_in_the_primitives() -> None:
    prims = smooth_primitives(0.3)
    smooth = backend.bind(prims)
    f = smooth.eversion_force
    assert f.__code__ is physics.eversion_force.__code__
    assert f is not physics.eversion_force
    # the rebound function sees the smooth primitives, the physics module keeps the exact ones
    assert f.__globals__["ramp"] is prims["ramp"]
    assert physics.eversion_force.__globals__["ramp"] is physics.ramp
    for name in backend.PRIMITIVES:
        assert getattr(smooth, name) is prims[name]
        assert getattr(exact.ph, name).py_func.__code__ is getattr(physics, name).__code__
    # far from the switch (10 kPa gauge: 2.5 N ≫ the 0.3 × 0.05 N force width) they agree
    A = np.pi * 0.0125**2
    F_exact = physics.eversion_force(111_320.0, 101_320.0, A, True)
    assert float(f(111_320.0, 101_320.0, A, True)) == pytest.approx(F_exact, rel=1e-12)
    assert isinstance(smooth, types.ModuleType)


# ---- (4) hysteresis survives smoothing --------------------------------------------------------
@pytest.mark.parametrize("smoothing", [1.0, 0.3, 0.1])
def test_mode_state_holds_between_thresholds(demo, smoothing: float) -> None:
    _, _, model = demo
    ps = parameter_set("demo")
    p = ps.model_vector()
    stage = Smoothing(smoothing, 1e-3)
    xs = ca.SX.sym("x", model.nx)
    rhs = ca.Function("rhs", [xs], [model.rhs(xs, p, stage)])
    out = model.output_function(stage, ("P_drive", "P_breakaway", "P_stuck"))
    ig, iN2 = model.index("g"), model.index("N2")

    x = _state_at_length(model, p, L=0.1)
    P_per_mol = float(out(_with(x, iN2, 1.0), p)[0])  # P_drive is linear in N2

    def state(P_drive: float, g: float) -> np.ndarray:
        return _with(_with(x, iN2, P_drive / P_per_mol), ig, g)

    P_ba, P_st = (float(v) for v in np.array(out(state(1e5, 0.0), p)).ravel()[1:])
    assert P_st < P_ba
    mid = 0.5 * (P_ba + P_st)
    tau = stage.mode_time_constant_s
    held = {}
    for g in (0.0, 0.3, 1.0):
        g_dot = float(rhs(state(mid, g))[ig])
        assert abs(g_dot) * tau < 1e-9, (g, g_dot)  # g holds whatever it was
        held[g] = g
    assert len(held) == 3  # three different equilibria at one pressure: memory
    # beyond the thresholds g moves at the rate 1/τ_g
    above, below = P_ba + 2_000.0, P_st - 2_000.0
    assert float(rhs(state(above, 0.0))[ig]) * tau == pytest.approx(1.0, rel=1e-6)
    assert float(rhs(state(below, 1.0))[ig]) * tau == pytest.approx(-1.0, rel=1e-6)
    # a GROWING tube held between the thresholds keeps its growth acceleration, a STUCK one
    # keeps decelerating: the same pressure, two behaviours
    iLd = model.index("L_dot")
    a_grow = float(rhs(_with(state(mid, 1.0), iLd, 0.05))[iLd])
    a_stuck = float(rhs(_with(state(mid, 0.0), iLd, 0.05))[iLd])
    assert a_stuck == pytest.approx(-ps["alpha_stop"] * 0.05, rel=0.05)
    assert a_grow != pytest.approx(a_stuck, rel=0.1)


def _with(x: np.ndarray, i: int, v: float) -> np.ndarray:
    y = np.array(x, float)
    y[i] = v
    return y


def _state_at_length(model: SmoothModel, p: np.ndarray, L: float) -> np.ndarray:
    x = np.array(model.initial_state(p)).ravel()
    x[model.index("L")] = L
    x[model.index("V_et")] = L * np.pi * p[MODEL_INDEX["ET_radius"]] ** 2
    return x
