"""Time multiple shooting's constraint Jacobian: the one IPOPT gets against CasADi's automatic one.

    python benchmarks/probe_shooting_jacobian.py --trial tube1_t2

Builds the fit's first continuation stage for the trial (default options), and times one
evaluation of the constraints' Jacobian as the NLP gives it to IPOPT (each interval's SX
Jacobian, mapped and assembled: :func:`etid.fitting.shooting.continuity_jacobian`) and of
CasADi's automatic Jacobian of the same constraints (the NLP's Jacobian before commit
28c058a), at the best screened start's nodes; then solves the stage from that start and prints
IPOPT's wall time, its share in the Jacobian and the calls (``solver.stats()``).
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

from etid.fitting.fit import _first_stage_nlp
from etid.fitting.problem import make_problem
from etid.fitting.shooting import initial_states
from etid.fitting.starts import screen
from etid.trials import load_trial


def _ms_per_call(f: ca.Function, *args: np.ndarray, repeat: int = 20) -> float:
    f(*args)
    t0 = time.perf_counter()
    for _ in range(repeat):
        f(*args)
    return (time.perf_counter() - t0) / repeat * 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trial", default="tube1_t2")
    args = ap.parse_args(argv)
    problem = make_problem(load_trial(args.trial))
    (_, start), *_ = screen(problem, np.random.default_rng(problem.options.seed))
    nlp = _first_stage_nlp(problem)
    X = initial_states(problem, nlp.model, start, from_measurements=False)
    z0 = np.array([problem.to_z(n, start[n]) for n in nlp.names])
    Xi = np.clip((X - nlp.x_off[:, None]) / nlp.x_sc[:, None], nlp.x_lo[:, None], nlp.x_hi[:, None])
    w0 = np.concatenate([z0, Xi.T.ravel()])
    x, p = nlp.jac_g.mx_in(0), nlp.jac_g.mx_in(1)
    g, _ = nlp.jac_g(x, p)
    automatic = ca.Function("automatic", [x, p], [ca.jacobian(g, x)])
    print(
        f"{args.trial}, first stage ({nlp.N} nodes): constraint Jacobian "
        f"{_ms_per_call(nlp.jac_g, w0, z0):.1f} ms a call as given to IPOPT, "
        f"{_ms_per_call(automatic, w0, z0):.1f} ms CasADi's automatic one"
    )
    r = nlp.solve(start, X)
    st = nlp.solver.stats()
    print(
        f"solve from the best screened start: {r.status} in {r.iterations} it, "
        f"{r.wall_time_s:.2f} s, of which the Jacobian {st['t_wall_nlp_jac_g']:.2f} s in "
        f"{st['n_call_nlp_jac_g']} calls"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
