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
    default 11 points per generation, about 920 simulations). pycma's own length, in every
    run that stalls (commit d01abf5, ``benchmarks/results/recovery_*_v16.md``) or in the
    continued forced starts only (commit 2bf3289, ``_v17``), cut the lab batch's work but
    sent table trial 27 of the recovery benchmark from 1.04× to 2.24× of the truth's RMSE with
    a wrong "reached" both times."""
    return 2 * int(10 + 30 * dim / popsize)


class _UnitBox:
    """pycma's map of its search space onto the bounds [0, 1] (``BoundTransform``: linear
    inside, quadratic within 0.05 of a bound, mirrored and periodic beyond), applied to a
    whole generation at once. pycma applies it to one candidate at a time, and that was most
    of its ask's cost (tube1_t4: ask 8.1 s before, 3.5 s after, over the same 8,168
    generations; ``benchmarks/probe_fit_stages.py``). The steps here are pycma's
    (``BoxConstraintsLinQuadTransformation``, on its own arrays of bounds and margins, which
    are private to it), element by element, so the candidates are the same to the last bit;
    ``tests/unit/test_cmaes_stall.py`` checks both against pycma."""

    def __init__(self, dim: int) -> None:
        from cma.boundary_handler import BoundTransform

        self.bound = BoundTransform([0.0, 1.0])
        tf = self.bound.bounds_tf
        tf.initialize(dim)
        self.lb, self.ub, self.al, self.au = tf._lb, tf._ub, tf._al, tf._au

    def inverse(self, u: np.ndarray) -> np.ndarray:
        """The search-space point of a point of [0, 1] (pycma's start from ``x0``)."""
        return np.asarray(self.bound.inverse(np.array(u, float, copy=True)))

    def __call__(self, X: np.ndarray) -> np.ndarray:
        lb, ub, al, au = self.lb, self.ub, self.al, self.au
        y = np.array(X, float, copy=True)
        far = (y < lb - 2 * al - (ub - lb) / 2.0) | (y > ub + 2 * au + (ub - lb) / 2.0)
        if far.any():  # shifted by whole periods into the mirrored domain
            r = np.broadcast_to(2 * (ub - lb + al + au), y.shape)
            s = np.broadcast_to(lb - 2 * al - (ub - lb) / 2.0, y.shape)
            y[far] -= r[far] * ((y[far] - s[far]) // r[far])
        y = np.where(y > ub + au, y - 2 * (y - ub - au), y)
        y = np.where(y < lb - al, y + 2 * (lb - al - y), y)
        y = np.where(y < lb + al, lb + (y - (lb - al)) ** 2 / 4 / al, y)
        return np.where(y > ub - au, ub - (y - (ub + au)) ** 2 / 4 / au, y)


MAXSTD = 1.0 / 3.0
"""Largest step per coordinate (pycma's ``maxstd_boundrange``, a third of the bounds' width,
which it applies when it is given the bounds itself)."""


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
    bounded to [0, 1] (:class:`_UnitBox`); each generation is one batch of the simulator; with
    ``stall``, it stops once its best J has improved by less than ``stall`` over its last
    :func:`stall_generations` generations (:data:`STALL_J`).
    Returns (best J, best u), the start included."""
    import cma

    u0 = np.clip(np.asarray(u0, float), 1e-6, 1 - 1e-6)
    box = _UnitBox(len(u0))
    opts: dict[str, Any] = {
        "maxfevals": maxfevals,
        "maxstd": MAXSTD,
        "seed": int(seed) % (2**31 - 2) + 1,
        "verbose": -9,
        "verb_log": 0,  # no data logger, no timing: the same run, less overhead
        "verb_time": False,
        "tolfun": 1e-7,
        "tolx": 1e-7,
    }
    if stds is not None:
        opts["CMA_stds"] = list(stds)
    es = cma.CMAEvolutionStrategy(box.inverse(u0), sigma0, opts)
    J0 = obj(u0)
    best = [J0]  # the best J after each generation
    window = stall_generations(len(u0), es.popsize)
    while not es.stop():
        Z = es.ask()
        J = obj.batch(box(np.asarray(Z)))
        es.tell(Z, J)
        best.append(min(best[-1], *J))
        if stall is not None and len(best) > window and best[-1 - window] - best[-1] < stall:
            break
    if es.result.xbest is None or J0 <= es.result.fbest:
        return J0, u0
    return float(es.result.fbest), box(np.asarray(es.result.xbest)[None])[0]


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
