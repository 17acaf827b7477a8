"""Multiple shooting's NLP: its state scaling and bounds admit the model's own states, and its
constraints' Jacobian, assembled per interval, is CasADi's own."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from etid.fitting.fit import _first_stage_nlp
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem
from etid.fitting.shooting import initial_states
from etid.fitting.starts import screen
from etid.trials import load_trial

LAYOUTS = [(1, "supply_line"), (1, "housing"), (2, "supply_line"), (2, "housing")]


@pytest.mark.parametrize(("compartments", "split"), LAYOUTS)
def test_first_stage_starts_from_finite_constraints(compartments: int, split: str) -> None:
    """Every compartment layout: the nodes of a start (the exact simulation of the start, and
    the states read off the data) lie inside the NLP's state bounds, their constraints are
    finite, and IPOPT takes a step. With the housing split the tube is a compartment of its
    own whose volume at the start is a few hundredths of the reference one; moles bounded in
    the reference volume were clipped to tens of atmospheres in the short tube, and IPOPT
    stopped at iteration 0 with Invalid_Number_Detected."""
    opts = FitOptions.quick(compartments=compartments, split=split, t_end_s=1.5, seed=3)
    problem = make_problem(load_trial("demo"), opts)
    nlp = _first_stage_nlp(problem)
    (_, start), *_ = screen(problem, np.random.default_rng(3))
    g_of = nlp.solver.get_function("nlp_g")
    for from_measurements in (False, True):
        X = initial_states(problem, nlp.model, start, from_measurements)
        Xi = (X - nlp.x_off[:, None]) / nlp.x_sc[:, None]
        inside = (Xi >= nlp.x_lo[:, None]) & (Xi <= nlp.x_hi[:, None])
        ok_rows = inside.all(axis=1)
        outside = [n for n, ok in zip(nlp.model.state_names, ok_rows, strict=True) if not ok]
        assert not outside, f"node states outside the NLP's bounds: {outside}"
        z0 = np.array([problem.to_z(n, start[n]) for n in nlp.names])
        g = np.asarray(g_of(np.concatenate([z0, Xi.T.ravel()]), z0)).ravel()
        assert np.all(np.isfinite(g))
    r = nlp.solve(start, initial_states(problem, nlp.model, start, True))
    assert r.status != "Invalid_Number_Detected"
    assert r.iterations > 0


@pytest.mark.parametrize(("compartments", "split"), LAYOUTS)
@pytest.mark.parametrize("stage", [0, 2])
def test_constraint_jacobian_is_casadis_own(compartments: int, split: str, stage: int) -> None:
    """The continuity constraints' Jacobian that IPOPT gets (one SX Jacobian of an interval,
    mapped and assembled block by block, :func:`etid.fitting.shooting.continuity_jacobian`) has the
    sparsity and the values of CasADi's automatic Jacobian of the same constraints, at a
    random point within the bounds, for every layout and for the first stage and the sharpest
    (most RK4 substeps per interval)."""
    from etid.fitting.shooting import ShootingNLP
    from etid.model.smooth import Smoothing

    opts = FitOptions(compartments=compartments, split=split, t_end_s=1.5, seed=3)
    problem = make_problem(load_trial("demo"), opts)
    s, tau, h, it = opts.stages[stage]
    nlp = ShootingNLP(problem, Smoothing(s, tau), h, it)
    x, p = nlp.jac_g.mx_in(0), nlp.jac_g.mx_in(1)
    g, _ = nlp.jac_g(x, p)
    automatic = ca.Function("automatic", [x, p], [ca.jacobian(g, x)])
    rng = np.random.default_rng(7)
    lo, hi = np.clip(nlp.w_lo, -2.0, 2.0), np.clip(nlp.w_hi, -2.0, 2.0)
    w = lo + (hi - lo) * rng.uniform(0.2, 0.8, lo.size)
    p0 = np.zeros(p.shape[0])
    want, got = automatic(w, p0), nlp.jac_g(w, p0)[1]
    assert got.sparsity() == want.sparsity()
    want_nz, got_nz = np.array(want.nonzeros()), np.array(got.nonzeros())
    assert np.all(np.isfinite(want_nz)) and np.abs(want_nz).max() > 0.1
    np.testing.assert_allclose(got_nz, want_nz, rtol=1e-12, atol=1e-12)
