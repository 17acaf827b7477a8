"""Where a fit starts: Latin-hypercube screens of the free parameters on the exact simulator.

Half of the screened points keep the switching thresholds the data's bursts show (the seed's
manual procedure, §5 steps 2–3: "adjust PBA_static to match the pressure peaks, PHalt_dyn the
valleys"); every point is scored on the exact simulator with the offsets and gain profiled out
(one parallel batch).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.stats import qmc

from etid.data import find_bursts, threshold_estimates
from etid.fitting.problem import FitProblem
from etid.model.exact import C_PSENS
from etid.model.registry import MODEL_INDEX

Scored = list[tuple[float, dict[str, float]]]
"""(exact cost, decision values) pairs, best first."""


def score_batch(problem: FitProblem, cands: list[dict[str, float]], t_start: float) -> Scored:
    """Exact-simulator costs of candidate values in one parallel batch, offsets and gain
    profiled out, best first; candidates whose run is not finite are dropped."""
    P = np.stack([problem.model_vector(c) for c in cands])
    rows = problem.exact_rows_batch(P, t_start)
    out = []
    for c, p, r in zip(cands, P, rows, strict=True):
        P_atm = p[MODEL_INDEX["Patm"]]
        nu = problem.profile_nuisance(r, P_atm, t_start, c)
        cost = problem.weighted_cost(problem.predictions(r, P_atm, nu))
        if np.isfinite(cost) and np.all(np.isfinite(r[:, C_PSENS])):
            out.append((cost, {**c, **{k: nu[k] for k in problem.nuisance}}))
    out.sort(key=lambda x: x[0])
    return out


def data_thresholds(problem: FitProblem) -> dict[str, float]:
    """The switching thresholds the data's bursts show, clipped to bounds (free ones only)."""
    est = threshold_estimates(
        problem.trial.window(problem.options.t_end_s).data, problem.base["Patm"]
    )
    return {k: float(np.clip(v, *problem.bounds(k))) for k, v in est.items() if k in problem.free}


def _latin_hypercube(
    problem: FitProblem, names: list[str], n: int, rng: np.random.Generator
) -> list[dict[str, float]]:
    zlo, zhi = problem.z_bounds(names)
    u = qmc.LatinHypercube(d=len(names), seed=rng).random(n)
    Z = zlo + u * (zhi - zlo)
    return [{nm: float(problem.from_z(nm, z[i])) for i, nm in enumerate(names)} for z in Z]


def screen(problem: FitProblem, rng: np.random.Generator) -> Scored:
    """Exact-simulator costs of a Latin hypercube of free values (t_start = 0), best first."""
    free = list(problem.free)
    n = problem.options.n_screen
    cands = _latin_hypercube(problem, free, n, rng)
    est = data_thresholds(problem)
    for c in cands[: n // 2]:
        c.update(est)
    start = {k: v for k, v in problem.start_values().items() if k in free}
    cands.insert(0, start)
    gap = problem.options.min_threshold_gap_Pa
    for c in cands:  # keep the break-away threshold above the stop threshold
        if "PBA_static" in c and "PHalt_dyn" in c and c["PBA_static"] - c["PHalt_dyn"] < gap:
            lo = problem.bounds("PHalt_dyn")[0]
            c["PHalt_dyn"] = max(lo, c["PBA_static"] - gap - 0.5 * abs(c["PHalt_dyn"] - lo))
    return score_batch(problem, [c for c in cands if problem.thresholds_ordered(c)], 0.0)


def bursting_starts(
    problem: FitProblem, values: Mapping[str, float], rng: np.random.Generator
) -> tuple[Scored, float] | None:
    """Starts in the bursting basin, when the data show at least two bursts: ``values`` with
    the data's thresholds, and a Latin hypercube over the other free parameters, scored on the
    exact simulator; with the threshold gap to hold first (half the data's hysteresis).
    None when the data show too few bursts or the thresholds are not free."""
    data = problem.trial.window(problem.options.t_end_s).data
    bursts = find_bursts(data)
    if len(bursts.ends) < 1 or len(bursts.onsets) < 2:
        return None
    est = data_thresholds(problem)
    if "PBA_static" not in est or "PHalt_dyn" not in est:
        return None
    held_gap = max(
        problem.options.min_threshold_gap_Pa, 0.5 * (est["PBA_static"] - est["PHalt_dyn"])
    )
    others = [k for k in problem.free if k not in est]
    cands = [{**values, **est}]
    for c in _latin_hypercube(problem, others, problem.options.n_screen, rng):
        cands.append({**values, **est, **c})
    return score_batch(problem, cands, float(values.get("t_start", 0.0))), held_gap


def distinct(problem: FitProblem, candidates: Scored, n: int, tolerance: float = 0.01) -> Scored:
    """The best ``n`` candidates that differ by more than ``tolerance`` of some free
    parameter's bound range (in the optimiser's scaled variables)."""
    zlo, zhi = problem.z_bounds(list(problem.free))

    def same(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
        za = np.array([problem.to_z(k, a[k]) for k in problem.free])
        zb = np.array([problem.to_z(k, b[k]) for k in problem.free])
        return bool(np.all(np.abs(za - zb) <= tolerance * (zhi - zlo)))

    out: Scored = []
    for c, v in sorted(candidates, key=lambda x: x[0]):
        if all(not same(v, w) for _, w in out):
            out.append((c, v))
        if len(out) == n:
            break
    return out
