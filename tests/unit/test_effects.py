"""The candidate effects (etid.diagnose.effects and their physics in etid.model.physics).

For each effect:
- **off = baseline exactly**: with every effect parameter at its off value, the model
  assembled by ``physics.algebra`` equals, field by field and bit for bit, the assembly whose
  effect functions are replaced by the baseline's equations (τ_c alone, R(L) of the profile,
  Ṅ, no leak); option effects are off when their option is (the baseline spec itself);
- **on changes the output in the predicted direction** (exact simulator, a plausible
  magnitude, through the diagnosis's own evaluator and sensor model);
- **exact and smooth agree** with each physics effect on (sharp smoothing), by far less than
  the effect moves the output.
"""

from __future__ import annotations

import numpy as np
import pytest

from etid.diagnose.effects import LIBRARY
from etid.diagnose.evaluate import Evaluator
from etid.diagnose.spec import BASELINE_FIXED, baseline_options, baseline_spec
from etid.model import backend
from etid.model.options import ModelOptions
from etid.model.registry import MODEL_INDEX, REGISTRY
from etid.model.smooth import Smoothing, SmoothModel
from etid.parameter_sets import parameter_set
from etid.simulate import simulate

TRUTH = {
    "Psource": 122_000.0,
    "Rsource": 1.2e8,
    "Kdrag": 0.8,
    "PBA_static": 112_000.0,
    "PHalt_dyn": 109_000.0,
    "Tau_coulomb": 2e-3,
    "Lmax": 0.55,
    "t_start": -0.1,
    "L_offset": -0.02,
}


def test_every_effect_is_complete() -> None:
    assert len(LIBRARY) >= 16
    for eid, e in LIBRARY.items():
        assert e.id == eid and e.title and e.signature and e.signals
        assert e.frees or e.options, f"{eid}: neither parameters nor options"
        for f in e.frees:
            assert f.name in REGISTRY, f"{eid}: {f.name} not registered"
            lo, hi = f.bounds
            assert lo < hi
            if not f.relative:
                off = BASELINE_FIXED.get(f.name, REGISTRY[f.name].default)
                assert lo <= off <= hi or e.options, f"{eid}: off value {off} outside bounds"
        for name, _ in e.options:
            assert name in {fl for fl in ModelOptions.__dataclass_fields__}


# ---- off = baseline bit for bit -----------------------------------------------------------
BASELINE_FORMS = {
    "friction_torque": lambda tau, extra, L_dot, v: tau,
    "tube_radius": None,  # set below: the profile's radius alone
    "polytropic_rate": lambda N_dot, n, P, V_dot, RT: N_dot,
    "leak_flow": lambda P, P_atm, G: 0.0,
}


@pytest.mark.parametrize("compartments", [1, 2])
def test_effects_off_are_the_baseline_bit_for_bit(compartments: int) -> None:
    ps = parameter_set("demo")
    for name in ("G_leak", "Tau_static_excess", "radius_slope_per_m"):
        assert ps[name] == 0.0
    assert ps["polytropic_n"] == 1.0
    opts = baseline_options().replace(compartments=compartments)
    o = opts.encoded()
    L_tab, R_tab = opts.radius_arrays()
    p = tuple(ps.model_vector())
    real = backend.bind()
    plain = backend.bind()
    g = plain.algebra.__globals__
    forms = dict(BASELINE_FORMS)
    forms["tube_radius"] = lambda L, R0, Lmax, prof, Lt, Rt, k: g["radius"](
        L, R0, Lmax, prof, Lt, Rt
    )
    g.update(forms)
    rng = np.random.default_rng(3)
    N0 = 101_320.0 * 1.4e-3 / ps["RT"]
    for _ in range(200):
        L, L_dot = rng.uniform(0.0, 0.7), rng.uniform(0.0, 0.6)
        N1, N2 = N0 * rng.uniform(0.95, 1.4, 2)
        args = (rng.uniform(0, 8), L, L_dot, 0.0, 0.0, N1, N2, L * 4.9e-4, p, o, L_tab, R_tab)
        assert real.algebra(*args) == plain.algebra(*args)
        assert real.initial_state(p, o, L_tab, R_tab) == plain.initial_state(p, o, L_tab, R_tab)


# ---- on: the predicted direction -------------------------------------------------------------
def _evaluate(trial_problem, eid: str | None, values: dict[str, float]):
    spec = baseline_spec()
    if eid is not None:
        spec = spec.with_effect(eid, {"J": 2.62e-4})
    ev = Evaluator(trial_problem, spec, np.ones(len(trial_problem.t), bool))
    pred = ev.predict_values([{**TRUTH, **values}], keep_rows=True)
    return ev, pred


@pytest.fixture(scope="module")
def problem():
    from etid.fitting.options import FitOptions
    from etid.fitting.problem import make_problem
    from etid.trials import load_trial

    return make_problem(load_trial("demo"), FitOptions(compartments=1, t_end_s=5.0))


def _at(ev, y, t):
    return float(np.interp(t, ev.t, y))


DIRECTIONS = {
    # effect: (values, check(base, on, ev) -> bool, what)
    "flow_gain": ({"flow_gain": 0.1}, lambda b, e, ev: e["flow"].max() < 0.2 * b["flow"].max()),
    "pressure_offset": (
        {"P_offset": 1500.0},
        lambda b, e, ev: np.allclose(e["pressure"] - b["pressure"], 1500.0),
    ),
    "sensor_lag_pressure": (
        {"pressure_lag_s": 0.1},
        lambda b, e, ev: e["pressure"].max() < b["pressure"].max(),
    ),
    "sensor_lag_flow": ({"flow_lag_s": 0.15}, lambda b, e, ev: e["flow"].max() < b["flow"].max()),
    "sensor_delay_flow": (
        {"flow_delay_s": 0.1},
        lambda b, e, ev: (
            _shifted_error(ev, b["flow"], e["flow"], 0.1)
            < _shifted_error(ev, b["flow"], e["flow"], 0.0)
        ),
    ),
    "two_compartment": (
        {"ET_Res_ratio": 0.5},
        lambda b, e, ev: _at(ev, e["pressure"], 0.15) < _at(ev, b["pressure"], 0.15),
    ),
    "two_compartment_housing": (
        {"ET_Res_ratio": 0.3},
        lambda b, e, ev: not np.allclose(e["length"], b["length"], atol=1e-3),
    ),
    "supply_ramp": (
        {"supply_ramp_s": 0.3},
        lambda b, e, ev: _at(ev, e["flow"], 0.05) < 0.8 * _at(ev, b["flow"], 0.05),
    ),
    "length_drag": (
        {"K2drag": 8.0},
        lambda b, e, ev: _peak_speed(ev, e, 2.0) < 0.9 * _peak_speed(ev, b, 2.0),
    ),
    "threshold_taper": (
        {"threshold_taper": 8000.0},
        lambda b, e, ev: e["pressure"][ev.t > 2.5].max() < b["pressure"][ev.t > 2.5].max(),
    ),
    "force_switching": (
        {"F_break0": 2.0, "F_halt0": 1.5, "dF1dL": 0.0},  # break-away at 8 kPa, not 10.7
        lambda b, e, ev: _first_motion(ev, e) < _first_motion(ev, b),
    ),
    "radius_profile": (
        {"radius_slope_per_m": 0.8},
        lambda b, e, ev: _at(ev, e["length"], 3.0) > _at(ev, b["length"], 3.0),
    ),
    "static_friction": (
        {"Tau_static_excess": 0.02},
        lambda b, e, ev: _first_motion(ev, e) > _first_motion(ev, b),
    ),
    "leak": (
        {"G_leak": 2e-9},
        lambda b, e, ev: _at(ev, e["pressure"], 0.8) < _at(ev, b["pressure"], 0.8),
    ),
    "polytropic_gas": (
        {"polytropic_n": 1.4},
        lambda b, e, ev: _at(ev, e["pressure"], 0.2) > _at(ev, b["pressure"], 0.2),
    ),
    "effective_mass": (
        {"J": 0.4 * 2.62e-4},
        lambda b, e, ev: not np.allclose(e["length"], b["length"], atol=1e-3),
    ),
    "reel_dynamics": ({}, None),  # checked on the modes below
    "stop_decay": (
        {"alpha_stop": 5.0},
        lambda b, e, ev: _at(ev, e["length"], 3.0) > _at(ev, b["length"], 3.0),
    ),
}


def _shifted_error(ev, b: np.ndarray, e: np.ndarray, delay: float) -> float:
    """RMS difference of ``e`` and ``b`` read ``delay`` later (samples after 0.5 s)."""
    late = ev.t > 0.5
    return float(np.sqrt(np.mean((e[late] - np.interp(ev.t[late] - delay, ev.t, b)) ** 2)))


def _peak_speed(ev, y, after_s: float) -> float:
    v = np.gradient(y["length"], ev.t)
    return float(v[ev.t > after_s].max())


def _first_motion(ev, y) -> float:
    L = y["length"]
    moved = np.flatnonzero(L > L[0] + 2e-3)
    return float(ev.t[moved[0]]) if len(moved) else np.inf


def test_every_effect_has_a_direction_check() -> None:
    assert set(DIRECTIONS) == set(LIBRARY)


@pytest.mark.parametrize("eid", sorted(DIRECTIONS))
def test_effect_on_moves_the_output_as_predicted(problem, eid: str) -> None:
    values, check = DIRECTIONS[eid]
    _ev_b, base = _evaluate(problem, None, {})
    ev_e, on = _evaluate(problem, eid, values)
    b = {s: base.y[s][0] for s in base.y}
    e = {s: on.y[s][0] for s in on.y}
    if eid == "reel_dynamics":
        assert {1, 3} & set(np.unique(on.rows[0][:, 6]).astype(int))  # slack appears
        assert not {1, 3} & set(np.unique(base.rows[0][:, 6]).astype(int))
        return
    assert check(b, e, ev_e), f"{eid} with {values}: not in the predicted direction"


# ---- exact vs smooth with each physics effect on ---------------------------------------------
PHYSICS_ON = {
    "leak": ({"G_leak": 2e-9}, {}),
    "polytropic_gas": ({"polytropic_n": 1.3}, {}),
    "static_friction": ({"Tau_static_excess": 0.01}, {}),
    "radius_profile": ({"radius_slope_per_m": 0.5}, {}),
    "supply_ramp": ({"supply_ramp_s": 0.2}, {"supply_dynamics": True}),
}


@pytest.mark.parametrize("eid", sorted(PHYSICS_ON))
def test_exact_and_smooth_agree_with_the_effect_on(eid: str) -> None:
    values, options = PHYSICS_ON[eid]
    ps = parameter_set("demo").with_values(K2drag=0.0, threshold_taper=0.0)
    on = ps.with_values(**values)
    opts = ps.options("evtmod").replace(**options)
    t = np.arange(0.0, 3.0, 0.01)
    ex_on = simulate(on, t_end=3.0, options=opts, sample_times=t)["P_sensor"].to_numpy()
    ex_off = simulate(ps, t_end=3.0, options=ps.options("evtmod"), sample_times=t)
    model = SmoothModel(opts)
    p = on.model_vector()
    for k, v in values.items():
        assert p[MODEL_INDEX[k]] == v
    sm = model.simulate(p, t, Smoothing(0.03, 2.5e-4), max_step=6.25e-4)[:, 0]
    agree = float(np.sqrt(np.mean((sm - ex_on) ** 2)))
    effect = float(np.sqrt(np.mean((ex_on - ex_off["P_sensor"].to_numpy()) ** 2)))
    assert agree < 20.0, f"{eid}: smooth vs exact {agree:.1f} Pa RMS"
    assert effect > 5.0 * agree, f"{eid}: effect {effect:.1f} Pa vs agreement {agree:.1f} Pa"
