"""The exact kernels compiled for one set of model options (etid.model.exact._specialised),
which every fit's exact runs use, against the generic kernels that read the options at run
time: the same trajectories to rounding for random parameters inside Table 1's bounds, the
same rows bit for bit between the single run and the batch kernels, and one compiled copy
per set of options, each under a name of its own in numba's disk cache.

Two sets of options: the May trials' (the README's first command; compiled here, the
cache is warm for it) and the one-compartment fit of the demo trial (physical start)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem
from etid.model import exact
from etid.model.options import ModelOptions
from etid.model.registry import FREE_NAMES, MODEL_INDEX, REGISTRY
from etid.parameter_sets import parameter_set
from etid.trials import load_trial

DT_S = 1e-3
N_STEPS = 6000  # 6 s: several bursts at the demo's parameters
SETTINGS = settings(max_examples=12, deadline=None, derandomize=True, database=None)
ROUNDING_RTOL = 1e-9
"""The kernels fold the options' branches, so a few multiply-adds and reciprocals round
differently (relative 2e-16 per step); over a run that stays many orders below 1e-9."""


def _options(which: str) -> ModelOptions:
    if which == "may":
        return make_problem(load_trial("tube1_t2")).model_options
    return make_problem(load_trial("demo"), FitOptions(compartments=1)).model_options


OPTION_SETS = ("may", "one")


@st.composite
def parameter_vectors(draw: st.DrawFn) -> np.ndarray:
    """The demo set with every free parameter drawn inside its Table 1 (or prior) bounds."""
    p = np.array(parameter_set("demo").model_vector(), float)
    for name in FREE_NAMES:
        lo, hi = REGISTRY[name].bounds
        p[MODEL_INDEX[name]] = draw(st.floats(lo, hi, allow_nan=False, allow_infinity=False))
    return p


def _rows_agree_to_rounding(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_array_equal(a[:, exact.C_MODE], b[:, exact.C_MODE])
    np.testing.assert_allclose(a, b, rtol=ROUNDING_RTOL, atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("which", OPTION_SETS)
@SETTINGS
@given(p=parameter_vectors())
def test_specialised_run_equals_the_generic_one_to_rounding(which: str, p: np.ndarray) -> None:
    options = _options(which)
    rec = np.arange(0, N_STEPS, 7, dtype=np.int64)
    generic = exact.run(p, options, DT_S, N_STEPS, rec)
    specialised = exact.run(p, options, DT_S, N_STEPS, rec, specialised=True)
    _rows_agree_to_rounding(specialised, generic)


@pytest.mark.parametrize("which", OPTION_SETS)
def test_specialised_batches_equal_the_specialised_run_bit_for_bit(which: str) -> None:
    """Serial (small) and parallel (≥ PARALLEL_MIN_SETS) batches call the same compiled run:
    a point scores the same whatever batch it is in."""
    options = _options(which)
    rng = np.random.default_rng(7)
    p0 = np.array(parameter_set("demo").model_vector(), float)
    P = np.tile(p0, (exact.PARALLEL_MIN_SETS, 1))
    k = MODEL_INDEX["Kdrag"]
    lo, hi = REGISTRY["Kdrag"].bounds
    P[:, k] = rng.uniform(lo, hi, len(P))
    rec = np.arange(0, N_STEPS, 11, dtype=np.int64)
    one = np.stack([exact.run(P[i], options, DT_S, N_STEPS, rec, specialised=True) for i in (0, 5)])
    serial = exact.run_batch(P[:6], options, DT_S, N_STEPS, rec, specialised=True)
    parallel = exact.run_batch(P, options, DT_S, N_STEPS, rec, specialised=True)
    np.testing.assert_array_equal(serial[[0, 5]], one)
    np.testing.assert_array_equal(parallel[[0, 5]], one)
    assert not np.array_equal(parallel[0], parallel[1])  # the sets really differ


def test_one_compiled_copy_per_set_of_options_each_named_apart() -> None:
    may, one = _options("may").encoded(), _options("one").encoded()
    assert may != one
    kernels_may, kernels_one = exact._specialised(may), exact._specialised(one)
    assert exact._specialised(may) is kernels_may  # compiled once per process
    names_may = [k.py_func.__qualname__ for k in kernels_may]
    names_one = [k.py_func.__qualname__ for k in kernels_one]
    # numba's cache tells functions apart by name only: each set's copies need their own
    assert set(names_may).isdisjoint(names_one)
    assert all(exact._FOR in n for n in names_may + names_one)
    for k in kernels_may:
        assert k._cache._cache_path, "the specialised kernels are cached on disk"
