"""The stall rule of the search's CMA-ES runs (:data:`etid.fitting.cmaes.STALL_J`): a run
stops once its best J has improved by less than the tolerance over its last
:func:`~etid.fitting.cmaes.stall_generations` generations, and not while it still improves."""

from __future__ import annotations

import numpy as np

from etid.fitting.cmaes import STALL_J, cmaes, stall_generations


class Counted:
    """An objective in the search's interface (``__call__``, ``batch``) that counts points."""

    def __init__(self, f) -> None:
        self.f = f
        self.nfev = 0

    def batch(self, U) -> list[float]:
        self.nfev += len(U)
        return [float(self.f(np.asarray(u))) for u in U]

    def __call__(self, u) -> float:
        return self.batch([u])[0]


DIM = 6
U0 = np.full(DIM, 0.5)


def test_a_run_on_a_plateau_stops_after_its_stall_window():
    flat = Counted(lambda u: 1.0 + 1e-4 * float(np.sum(u)))  # J moves by < STALL_J anywhere
    cmaes(flat, U0, 0.05, 20_000, seed=3, stall=STALL_J)
    popsize = 4 + int(3 * np.log(DIM))  # pycma's default
    window = stall_generations(DIM, popsize)
    assert flat.nfev == 1 + window * popsize  # the start, then the window's generations


def test_a_run_that_keeps_improving_uses_its_whole_budget():
    # a steep, badly scaled bowl: the best J improves by far more than STALL_J per window
    # until the budget ends
    steep = Counted(lambda u: 1e12 * float(np.sum((u - 0.3) ** 2 * np.logspace(0, 3, DIM))))
    cmaes(steep, np.full(DIM, 0.7), 0.05, 1500, seed=3, stall=STALL_J)
    free = Counted(steep.f)
    cmaes(free, np.full(DIM, 0.7), 0.05, 1500, seed=3)
    assert steep.nfev == free.nfev >= 1400


def test_the_stall_rule_only_ends_a_run_sooner():
    # the same run, stopped earlier: never a different point at the same evaluation count
    f = lambda u: float(np.sum((u - 0.3) ** 2) + 0.003 * np.sin(50 * u[0]))  # noqa: E731
    J_stall, _ = cmaes(Counted(f), U0, 0.05, 3000, seed=5, stall=STALL_J)
    J_full, _ = cmaes(Counted(f), U0, 0.05, 3000, seed=5)
    assert J_full <= J_stall <= J_full + STALL_J


def test_the_unit_box_maps_a_generation_as_pycma_maps_each_candidate():
    from cma.boundary_handler import BoundTransform

    from etid.fitting.cmaes import _UnitBox

    pycma = BoundTransform([0.0, 1.0])
    rng = np.random.default_rng(0)
    # inside, in the quadratic margins, mirrored beyond a bound, and periods away
    X = np.concatenate([rng.normal(0.5, s, (500, DIM)) for s in (0.05, 0.4, 2.0, 40.0)])
    box = _UnitBox(DIM)
    assert np.array_equal(box(X), np.array([pycma.repair(x.copy()) for x in X]))
    U = rng.uniform(0.0, 1.0, (200, DIM)) ** 3  # many within a margin of the lower bound
    assert all(np.array_equal(box.inverse(u), pycma.inverse(u.copy())) for u in U)


def test_a_run_is_pycmas_own_bounded_run():
    # the same seed and options with pycma's own bound handling give the same run, point for
    # point: the unit box changes where the transform is computed, not the search
    import cma

    f = lambda u: float(np.sum((u - 0.9) ** 2) + 0.01 * np.sin(30 * u[1]))  # noqa: E731
    seen = Counted(f)
    J, u = cmaes(seen, np.full(DIM, 0.2), 0.3, 2000, seed=11)
    es = cma.CMAEvolutionStrategy(
        np.full(DIM, 0.2),
        0.3,
        {
            "bounds": [0.0, 1.0],
            "maxfevals": 2000,
            "seed": 12,  # cmaes() hands pycma its seed + 1
            "verbose": -9,
            "verb_log": 0,
            "tolfun": 1e-7,
            "tolx": 1e-7,
        },
    )
    n = 1
    while not es.stop():
        X = es.ask()
        es.tell(X, [f(x) for x in X])
        n += len(X)
    assert seen.nfev == n
    assert J == es.result.fbest and np.array_equal(u, es.result.xbest)
