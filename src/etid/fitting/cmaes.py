"""The optimisers of the global search: CMA-ES (the ``cma`` package) in the unit search space
of an :class:`~etid.fitting.objective.ExactObjective`, and a local search made of CMA-ES runs
with small steps."""

from __future__ import annotations

from typing import Any

import numpy as np

from etid.fitting.objective import ExactObjective

LOCAL_SIGMAS = (2e-3, 3e-4)
"""Initial CMA-ES steps of the local search, in unit coordinates (fractions of the bounds):
the basin of the optimum is a few thousandths of the bounds wide in some directions (a step
of 0.01 in the stop threshold of a synthetic trial moves J from −25 to −11)."""
STALL_J = 0.01
"""A CMA-ES run that continues a search (:func:`local_search`, the continued forced starts of
:func:`etid.fitting.events.forced_refine`) stops once its best J has improved by less than
this over its last :func:`stall_generations` generations: a fifth of a per cent of every
signal's RMS with the default weights (Σw ≈ 5), a twenty-fifth of the runs' agreement
tolerance (:data:`etid.fitting.optimum.AGREE_TOL`)."""


def stall_generations(dim: int, popsize: int) -> int:
    """Generations over which a run's progress is judged (:data:`STALL_J`): twice pycma's
    length of its fitness history, 2·(10 + 30·dim/popsize) (84 for 12 variables and the
    default 11 points per generation, about 920 simulations)."""
    return 2 * int(10 + 30 * dim / popsize)


def cmaes(
    obj: ExactObjective,
    u0: np.ndarray,
    sigma0: float,
    maxfevals: int,
    seed: int,
    stds: np.ndarray | None = None,
    stall: float | None = None,
) -> tuple[float, np.ndarray]:
    """One CMA-ES run from ``u0`` with step ``sigma0`` (``stds`` scales it per coordinate),
    bounded to [0, 1]; each generation is one batch of the simulator; with ``stall``, it stops
    once its best J has improved by less than ``stall`` over its last
    :func:`stall_generations` generations (:data:`STALL_J`).
    Returns (best J, best u), the start included."""
    import cma

    u0 = np.clip(np.asarray(u0, float), 1e-6, 1 - 1e-6)
    opts: dict[str, Any] = {
        "bounds": [0.0, 1.0],
        "maxfevals": maxfevals,
        "seed": int(seed) % (2**31 - 2) + 1,
        "verbose": -9,
        "verb_log": 0,  # no data logger, no timing: the same run, less overhead
        "verb_time": False,
        "tolfun": 1e-7,
        "tolx": 1e-7,
    }
    if stds is not None:
        opts["CMA_stds"] = list(stds)
    es = cma.CMAEvolutionStrategy(u0, sigma0, opts)
    J0 = obj(u0)
    best = [J0]  # the best J after each generation
    window = stall_generations(len(u0), es.popsize)
    while not es.stop():
        U = es.ask()
        J = obj.batch(U)
        es.tell(U, J)
        best.append(min(best[-1], *J))
        if stall is not None and len(best) > window and best[-1 - window] - best[-1] < stall:
            break
    if es.result.xbest is None or J0 <= es.result.fbest:
        return J0, u0
    return float(es.result.fbest), np.asarray(es.result.xbest)


def local_search(obj: ExactObjective, u0: np.ndarray, maxfevals: int, seed: int) -> float:
    """CMA-ES restarts with the small steps :data:`LOCAL_SIGMAS`, each from the best point so
    far and stopped when it stalls (:data:`STALL_J`); returns the best J (the point is
    ``obj.best``)."""
    J, u = obj(u0), np.asarray(u0, float)
    for k, sigma in enumerate(LOCAL_SIGMAS):
        Jk, uk = cmaes(obj, u, sigma, maxfevals // len(LOCAL_SIGMAS), seed + 7 * k, stall=STALL_J)
        if Jk < J:
            J, u = Jk, uk
    return J
