"""Properties of the exact hybrid simulator (etid.model.exact via etid.simulate) over random
parameters inside the registry's Table 1 bounds, both presets, one and two compartments, both
splits and every radius profile; and deterministic checks of batching, sample-time recording,
option validation and the two presets.

Properties (every step recorded):

(a) gas is conserved: N_total(k) = N_total(0) + Σ_{j<k} f_source_j·ρ_n·dt (rtol 1e-9 of N);
(b) L never decreases, L̇ ≥ 0, the tube volume never shrinks;
(c) L_c ≥ 0;
(d) every column is finite;
(e) mode ∈ {0, 1, 2, 3};
(f) in the evtmod preset the reel never goes SLACK (modes 1 and 3 absent).
"""

from __future__ import annotations

import doctest
import importlib
from dataclasses import fields

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etid.constants import (
    PRESET_EVTMOD,
    PRESET_SEED,
    RADIUS_PROFILES,
    SPLIT_HOUSING,
    SPLIT_SUPPLY_LINE,
    TRAJECTORY_COLUMNS,
    Mode,
)
from etid.errors import EtidError
from etid.model.options import ModelOptions, preset
from etid.model.registry import FREE_NAMES, REGISTRY
from etid.parameter_sets import ParameterSet, parameter_set
from etid.simulate import simulate, simulate_batch

PROPERTY_SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None)
MOLES_RTOL = 1e-9


# ---- strategies --------------------------------------------------------------------------------
@st.composite
def free_values(draw: st.DrawFn) -> dict[str, float]:
    """Every free parameter drawn inside its Table 1 (or prior) bounds."""
    out = {}
    for name in FREE_NAMES:
        lo, hi = REGISTRY[name].bounds
        out[name] = draw(st.floats(lo, hi, allow_nan=False, allow_infinity=False))
    return out


@st.composite
def radius_tables(draw: st.DrawFn) -> tuple[tuple[float, float], ...]:
    """2–5 (L, R) breakpoints: L strictly increasing in [0, 1] m, R in [5, 20] mm."""
    n = draw(st.integers(2, 5))
    gaps = draw(st.lists(st.floats(0.02, 0.3), min_size=n - 1, max_size=n - 1))
    L0 = draw(st.floats(0.0, 0.2))
    Ls = np.concatenate([[L0], L0 + np.cumsum(gaps)])
    Rs = draw(st.lists(st.floats(0.005, 0.02), min_size=n, max_size=n))
    return tuple((float(a), float(b)) for a, b in zip(Ls, Rs, strict=True))


@st.composite
def model_options(draw: st.DrawFn) -> ModelOptions:
    profile = draw(st.sampled_from(RADIUS_PROFILES))
    over = {
        "compartments": draw(st.sampled_from((1, 2))),
        "split": draw(st.sampled_from((SPLIT_HOUSING, SPLIT_SUPPLY_LINE))),
        "radius_profile": profile,
    }
    if profile == "table":
        over["radius_table"] = draw(radius_tables())
    name = draw(st.sampled_from((PRESET_SEED, PRESET_EVTMOD)))
    if name == PRESET_SEED and over["compartments"] == 2 and over["split"] == SPLIT_HOUSING:
        # the tube compartment has no volume at L(0) = 0 (see test_seed_two_compartments_...)
        over["L0_m"] = 0.0025
    return preset(name, **over)


def run(values: dict[str, float], opts: ModelOptions, t_end: float, dt: float) -> pd.DataFrame:
    return simulate(ParameterSet(values), t_end=t_end, dt=dt, options=opts, record_every=1)


def check_invariants(traj: pd.DataFrame, ps: ParameterSet, opts: ModelOptions, dt: float) -> None:
    # (d) finite everywhere
    assert np.isfinite(traj.to_numpy(dtype=float)).all(), "non-finite value in the trajectory"
    # (a) moles: the row holds the state before its step, so N(k) − N(0) sums flows j < k
    N = traj["N_total"].to_numpy()
    inflow = traj["f_source"].to_numpy() * ps["moles_per_m3"] * dt
    expected = N[0] + np.concatenate([[0.0], np.cumsum(inflow[:-1])])
    np.testing.assert_allclose(N, expected, rtol=MOLES_RTOL, atol=0.0)
    # (b) monotone length, non-negative speed, tube volume only grows
    assert (np.diff(traj["L"].to_numpy()) >= 0.0).all()
    assert (traj["L_dot"] >= 0.0).all()
    assert (np.diff(traj["V_et"].to_numpy()) >= 0.0).all()
    # (c) crumple length
    assert (traj["Lc"] >= 0.0).all()
    # (e) modes
    modes = set(traj["mode"].unique().tolist())
    assert modes <= {int(m) for m in Mode}
    # (f) no SLACK in the reference preset (the reel is frozen while stuck)
    if opts.reel_frozen_when_stuck:
        assert not modes & {Mode.GROWING_SLACK, Mode.STUCK_SLACK}
    assert (traj["P_sensor"] > 0.0).all()
    assert traj["L"].iloc[0] == opts.L0_m


@PROPERTY_SETTINGS
@given(
    values=free_values(),
    opts=model_options(),
    t_end=st.sampled_from((1.0, 2.0, 3.0)),
    dt=st.sampled_from((2.5e-4, 5e-4)),
)
def test_exact_invariants(
    values: dict[str, float], opts: ModelOptions, t_end: float, dt: float
) -> None:
    ps = ParameterSet(values)
    traj = run(values, opts, t_end, dt)
    assert len(traj) == len(np.arange(0.0, t_end, dt))
    check_invariants(traj, ps, opts, dt)


@pytest.mark.parametrize("profile", RADIUS_PROFILES)
@pytest.mark.parametrize("preset_name", (PRESET_SEED, PRESET_EVTMOD))
def test_invariants_for_each_profile(profile: str, preset_name: str) -> None:
    """Every profile at least once, deterministically (the demo set grows past 0.5 m in 6 s, so
    the box, gap, constrict and ramp edges are all crossed)."""
    ps = parameter_set("demo")
    table = ((0.0, 0.0125), (0.1, 0.009), (0.25, 0.016), (0.5, 0.011))
    opts = ps.options(
        preset_name,
        radius_profile=profile,
        radius_table=table if profile == "table" else None,
    )
    traj = simulate(ps, t_end=6.0, dt=2.5e-4, options=opts, record_every=1)
    check_invariants(traj, ps, opts, 2.5e-4)
    assert traj["L"].iloc[-1] > 0.5


def test_radius_profiles_change_the_tube_volume() -> None:
    """V_et(L) = ∫ πR(L)² dL: box widens, gap and constrict narrow, beyond 0.15–0.2 m."""
    ps = parameter_set("demo")
    vol = {}
    for profile in ("constant", "box", "gap", "constrict", "ramp"):
        traj = simulate(ps, t_end=6.0, options=ps.options(radius_profile=profile))
        i = np.searchsorted(traj["L"].to_numpy(), 0.32)
        dV = traj["V_et"].iloc[i] - traj["V_et"].iloc[0]
        vol[profile] = dV / (traj["L"].iloc[i] - traj["L"].iloc[0])  # mean area, m²
    A0 = np.pi * ps["ET_radius"] ** 2
    assert vol["constant"] == pytest.approx(A0, rel=1e-3)
    assert vol["box"] > vol["constant"]
    assert vol["gap"] < vol["constant"]
    assert vol["constrict"] < vol["constant"]
    assert vol["ramp"] > vol["constant"]


def test_seed_preset_reaches_slack() -> None:
    """Seed eqs. 13 and 18: while STUCK the reel runs down under its brake and pays out more
    tubing than the tube everts, so the crumple zone fills (SLACK). The baseline set shows it."""
    ps = parameter_set("baseline")
    traj = simulate(ps, t_end=3.0, preset=PRESET_SEED, record_every=1)
    check_invariants(traj, ps, ps.options(PRESET_SEED), 2.5e-4)
    modes = set(traj["mode"].unique().tolist())
    assert Mode.STUCK_SLACK in modes
    assert traj["Lc"].max() > 1e-3
    traj = simulate(parameter_set("modified"), t_end=3.0, preset=PRESET_SEED, record_every=1)
    assert {Mode.GROWING_SLACK, Mode.STUCK_SLACK} <= set(traj["mode"].unique().tolist())
    # the same sets never go slack in the reference preset
    for name in ("baseline", "modified"):
        traj = simulate(parameter_set(name), t_end=3.0, preset=PRESET_EVTMOD, record_every=1)
        assert set(traj["mode"].unique().tolist()) <= {Mode.GROWING_TAUT, Mode.STUCK_TAUT}
        assert (traj["Lc"] == 0.0).all()


def test_seed_two_compartments_housing_split_is_finite_or_refused() -> None:
    """The housing split's tube compartment has no volume at L = 0 (seed §2.1 starts there):
    refused with a one-line error naming L0_m; with a small initial length the run is finite."""
    ps = parameter_set("demo")
    with pytest.raises(EtidError, match="L0_m"):
        ps.options(PRESET_SEED, compartments=2, split=SPLIT_HOUSING)
    opts = ps.options(PRESET_SEED, compartments=2, split=SPLIT_HOUSING, L0_m=0.0025)
    traj = simulate(ps, t_end=1.0, options=opts)
    assert np.isfinite(traj.to_numpy(dtype=float)).all()


@pytest.mark.parametrize("module", ["etid", "etid.simulate"])
def test_docstring_examples_run(module: str) -> None:
    result = doctest.testmod(importlib.import_module(module), report=False)
    assert result.attempted > 0
    assert result.failed == 0


# ---- batching and recording -------------------------------------------------------------------
def test_batch_equals_one_by_one() -> None:
    base = parameter_set("demo")
    sets = [
        base,
        base.with_values(Kdrag=3.0),
        base.with_values(Psource=130_000.0, Rsource=9e7),
        base.with_values(PBA_static=116_000.0, threshold_taper=3000.0),
    ]
    batch = simulate_batch(sets, t_end=2.0, record_every=4)
    assert len(batch) == len(sets)
    for ps, got in zip(sets, batch, strict=True):
        one = simulate(ps, t_end=2.0, record_every=4)
        pd.testing.assert_frame_equal(got, one, check_exact=False, rtol=1e-12, atol=0.0)
    assert not batch[0].equals(batch[1])  # the sets really differ
    assert simulate_batch([], t_end=1.0) == []


def test_sample_times_pick_the_nearest_steps() -> None:
    ps = parameter_set("demo")
    dt = 2.5e-4
    full = simulate(ps, t_end=1.0, dt=dt, record_every=1)
    times = [0.0, 0.000124, 0.000126, 0.10012, 0.5, 0.5, 0.731, 0.99999, 5.0]
    got = simulate(ps, t_end=1.0, dt=dt, sample_times=times)
    steps = [0, 0, 1, 400, 2000, 2000, 2924, 3999, 3999]  # rint(t/dt), clipped to the run
    assert len(got) == len(times)
    expected = full.iloc[steps].reset_index(drop=True)
    pd.testing.assert_frame_equal(got, expected, check_exact=True)
    np.testing.assert_allclose(got["t"], np.array(steps) * dt, rtol=0, atol=1e-15)


def test_sample_times_must_not_decrease() -> None:
    with pytest.raises(EtidError, match="non-decreasing"):
        simulate(parameter_set("demo"), t_end=1.0, sample_times=[0.2, 0.1])


def test_default_recording_and_columns() -> None:
    traj = simulate(parameter_set("demo"), t_end=1.0)
    assert tuple(traj.columns) == TRAJECTORY_COLUMNS
    assert len(traj) == 400  # a row every 2.5 ms
    assert traj["mode"].dtype == np.int8
    np.testing.assert_allclose(np.diff(traj["t"]), 2.5e-3)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"t_end": 0.0}, "t_end"),
        ({"t_end": float("nan")}, "t_end"),
        ({"dt": 0.0}, "dt"),
        ({"dt": 0.1}, "dt"),
    ],
)
def test_bad_time_grid(kw: dict[str, float], match: str) -> None:
    with pytest.raises(EtidError, match=match):
        simulate(parameter_set("demo"), **{"t_end": 1.0, **kw})


# ---- options ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: ModelOptions().replace(no_such_option=1), "unknown model option"),
        (lambda: ModelOptions(compartments=3), "compartments"),
        (lambda: ModelOptions(compartments=0), "compartments"),
        (lambda: ModelOptions(split="reel"), "split"),
        (lambda: ModelOptions(radius_profile="zigzag"), "radius_profile"),
        (lambda: ModelOptions(switching="voltage"), "switching"),
        (lambda: ModelOptions(transition_table="mine"), "transition_table"),
        (lambda: ModelOptions(radius_profile="table"), "radius_table"),
        (
            lambda: ModelOptions(radius_profile="table", radius_table=((0.0, 0.01),)),
            "radius_table",
        ),
        (
            lambda: ModelOptions(radius_profile="table", radius_table=((0.2, 0.01), (0.1, 0.01))),
            "increasing",
        ),
        (
            lambda: ModelOptions(radius_profile="table", radius_table=((0.0, 0.01), (0.1, 0.0))),
            "> 0",
        ),
        (lambda: preset("paper"), "unknown preset"),
        (lambda: parameter_set("demo").options("evtmod", compartment=1), "unknown model option"),
    ],
)
def test_options_validation(make, match: str) -> None:
    with pytest.raises(EtidError, match=match) as exc:
        make()
    assert "\n" not in str(exc.value)


def test_options_dict_round_trip() -> None:
    opts = preset("seed", radius_profile="table", radius_table=((0.0, 0.01), (0.3, 0.015)))
    assert ModelOptions.from_dict(opts.to_dict()) == opts
    assert ModelOptions.from_dict(preset("evtmod").to_dict()) == preset("evtmod")


SEED_VS_EVTMOD = {
    # the fields the brief and the options docstring single out
    "payout_ratio": (1.0, 2.0),
    "inner_mass_extra_m": (0.0, 0.4),
    "taut_mass_coeffs": ((0.5, 1.0), (2.0, 2.0)),
    "slack_mass_coeff": (0.5, 2.0),
    "gauge_drive": (False, True),
    "end_stop_exponent": (7.0, 17.0),
    "switch_on_previous_pressure": (False, True),
    "L0_m": (0.0, 0.0025),
    # the rest of the documented differences
    "compartments": (1, 2),
    "split": (SPLIT_HOUSING, SPLIT_SUPPLY_LINE),
    "inner_mass_min_kg": (1.0e-5, 0.0),
    "brake_when_slack": (True, False),
    "end_stop_half_gauge": (False, True),
    "transition_table": ("independent", "reference"),
    "slack_threshold_m": (1.0e-6, 1.0e-3),
    "reel_frozen_when_stuck": (False, True),
    "threshold_lock_fraction": (0.0, 0.0075),
    "resistance_split": (False, True),
    "initial_moles_exclude_supply_line": (False, True),
}


def test_presets_differ_exactly_in_the_documented_fields() -> None:
    seed, evtmod = preset(PRESET_SEED), preset(PRESET_EVTMOD)
    diff = {
        f.name: (getattr(seed, f.name), getattr(evtmod, f.name))
        for f in fields(ModelOptions)
        if getattr(seed, f.name) != getattr(evtmod, f.name)
    }
    assert diff == SEED_VS_EVTMOD
    assert evtmod == ModelOptions()  # the reference simulator is the default
    assert seed.switching == evtmod.switching == "pressure"
    assert seed.radius_profile == evtmod.radius_profile == "constant"


def test_structure_of_the_set_overrides_the_preset() -> None:
    opts = parameter_set("demo").options(PRESET_SEED)
    assert (opts.compartments, opts.split) == (2, SPLIT_SUPPLY_LINE)
    assert opts.payout_ratio == 1.0  # the rest is the seed's
    assert parameter_set("demo").options(PRESET_SEED, compartments=1).compartments == 1
