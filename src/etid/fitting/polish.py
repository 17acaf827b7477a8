"""The polish: Nelder–Mead (SciPy) on the exact simulator, from the best candidates.

Burst timing is sensitive, and the smooth model's optimum does not always carry over to the
exact simulator; least squares can also reach a steady-growth optimum from which the bursting
one is not downhill, so start-stop trials are also polished from the thresholds their bursts
show (:func:`etid.fitting.starts.bursting_starts`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from etid.fitting.problem import FitProblem
from etid.fitting.starts import bursting_starts


@dataclass
class Polished:
    """One polish: the values it ended at (decision values, nuisance profiled), their exact
    cost, SciPy's evaluation count and message, wall time."""

    values: dict[str, float]
    cost: float
    nfev: int
    message: str
    wall_time_s: float


def polish(
    problem: FitProblem,
    values: Mapping[str, float],
    maxfev: int,
    min_gap_Pa: float | None = None,
) -> Polished:
    """Nelder–Mead on the exact simulator over the free parameters and t_start (offsets and
    gain profiled out), within bounds and keeping PBA − PHalt ≥ the minimum gap."""
    names = list(problem.free) + (["t_start"] if "t_start" in problem.nuisance else [])
    zlo, zhi = problem.z_bounds(names)
    z0 = np.clip([problem.to_z(n, values[n]) for n in names], zlo, zhi)
    fixed = {k: v for k, v in values.items() if k not in names}

    def unpack(z: np.ndarray) -> dict[str, float]:
        return {**fixed, **{n: float(problem.from_z(n, z[i])) for i, n in enumerate(names)}}

    def cost(z: np.ndarray) -> float:
        v = unpack(z)
        if not problem.thresholds_ordered(v, min_gap_Pa):
            return 1e30
        return problem.evaluate(v)[0]

    step = 0.03 * (zhi - zlo)
    simplex = [z0]
    for i in range(len(z0)):
        zi = z0.copy()
        zi[i] = zi[i] + step[i] if zi[i] + step[i] <= zhi[i] else zi[i] - step[i]
        simplex.append(zi)
    t0 = time.perf_counter()
    res = optimize.minimize(
        cost,
        z0,
        method="Nelder-Mead",
        bounds=list(zip(zlo, zhi, strict=True)),
        options={
            "maxfev": maxfev,
            "initial_simplex": np.array(simplex),
            "xatol": 1e-4,
            "fatol": 1e-6,
            "adaptive": True,
        },
    )
    best_cost, best = problem.profiled(unpack(res.x))
    return Polished(best, best_cost, int(res.nfev), str(res.message), time.perf_counter() - t0)


def burst_polish(
    problem: FitProblem, values: Mapping[str, float], rng: np.random.Generator, n: int, maxfev: int
) -> list[Polished]:
    """Polishes started in the bursting basin (when the data show at least two bursts): the
    best ``n`` bursting starts are polished first with the break-away threshold held half the
    data's hysteresis above the stop threshold, then freely."""
    starts = bursting_starts(problem, values, rng)
    if starts is None:
        return []
    scored, held_gap = starts
    out = []
    for _, v in scored[:n]:
        first = polish(problem, v, maxfev // 2, min_gap_Pa=held_gap)
        out.append(polish(problem, first.values, maxfev // 2))
    return out
