"""Search for the optimum on the exact simulator: a global CMA-ES stage, a local finish, and a
verdict on whether the optimum was reached.

**Objective.** The profiled negative log-likelihood with one unknown noise variance per signal,

    J(θ) = ½ Σ_s w_s · log(mean_i r_s,i(θ)²),

where r_s are the residuals of signal s (pressure, flow, reel length and, on start-stop trials,
the reel speed) with the offsets and the flow gain profiled out in closed form, and w_s the
problem's signal weights. Maximising the Gaussian likelihood over each signal's variance σ_s²
gives σ_s² = mean(r_s²); what remains is J. Its minimiser is the fixed point of the re-weighting
"noise level = residual RMS" (:meth:`etid.fitting.problem.FitProblem.reestimate_sigma`), but J needs
no noise level at all: it cannot lock in a bad first guess of the noise, and values of J from
any stage are comparable, so the best point of every stage is kept.

**Search.** CMA-ES (the ``cma`` package) over the free parameters and ``t_start`` in the
problem's scaled coordinates, within bounds; each generation is one parallel batch of the exact
simulator (:func:`etid.model.exact.run_batch`). Several independent runs start from distinct
good points of the screen; each ends with a local Nelder–Mead (SciPy) on J.

**Verdict.** The optimum is taken as reached when at least two independent runs end within
:data:`AGREE_TOL` of the best J (J differences are weighted log-RMS differences).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize

from etid.fitting.problem import FitProblem
from etid.model import exact
from etid.model.registry import MODEL_INDEX, NUISANCE_NAMES
from etid.model.sensors import SIGNALS, nuisance_values

AGREE_TOL = 0.25
"""Runs whose J is within this of the best agree (with the default weights, Σw ≈ 5: about
5 % of the RMS of every signal)."""
BAD = 1e6


def search_names(problem: FitProblem) -> list[str]:
    """Decision variables of the exact-simulator search: free parameters and t_start."""
    return list(problem.free) + (["t_start"] if "t_start" in problem.nuisance else [])


def ml_cost_rows(
    problem: FitProblem, rows: np.ndarray, P_atm: float, t_start: float, fixed: Mapping
) -> tuple[float, dict[str, float]]:
    """J of simulator rows at the data's samples (offsets and gain profiled); (J, nuisance)."""
    nu = problem.profile_nuisance(rows, P_atm, t_start, fixed)
    pred = problem.predictions(rows, P_atm, nu)
    J = 0.0
    for s in SIGNALS:
        w = problem.weights.get(s, 0.0)
        if w == 0.0:
            continue
        ms = float(np.mean((pred[s] - problem.y[s]) ** 2))
        if not math.isfinite(ms):
            return BAD, nu
        J += 0.5 * w * math.log(max(ms, 1e-300))
    return J, nu


LOG_SEARCH = ("Rsource", "Kdrag", "K2drag", "Tau_coulomb", "threshold_taper")
"""Searched on a log scale (their bounds span orders of magnitude with ``--bounds wide``)."""
LOG_FLOOR = 1e-3
"""A log-searched parameter whose lower bound is 0 is searched from this fraction of its upper
bound (e.g. Kdrag from 0.1 N·s/m with the wide bounds)."""


class SearchSpace:
    """Unit coordinates u ∈ [0, 1] for each searched variable: linear between the bounds, or
    logarithmic for :data:`LOG_SEARCH`."""

    def __init__(self, problem: FitProblem, names: Sequence[str]) -> None:
        self.names = list(names)
        self.lo = np.array([problem.bounds(n)[0] for n in self.names], float)
        self.hi = np.array([problem.bounds(n)[1] for n in self.names], float)
        self.log = np.array([n in LOG_SEARCH for n in self.names])
        self.a = np.where(self.log, np.maximum(self.lo, LOG_FLOOR * self.hi), self.lo)

    def values(self, u: np.ndarray) -> np.ndarray:
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            lg = np.exp(np.log(self.a) + u * (np.log(self.hi) - np.log(self.a)))
        return np.where(self.log, lg, self.lo + u * (self.hi - self.lo))

    def u_of(self, x: np.ndarray) -> np.ndarray:
        x = np.clip(np.asarray(x, float), self.a, self.hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            lg = (np.log(x) - np.log(self.a)) / (np.log(self.hi) - np.log(self.a))
            ln = (x - self.lo) / (self.hi - self.lo)
        return np.clip(np.where(self.log, lg, ln), 0.0, 1.0)


class ExactObjective:
    """J on the exact simulator for points u of the unit search space, in parallel batches;
    keeps the best point it has ever seen (:attr:`best`)."""

    def __init__(
        self,
        problem: FitProblem,
        base_values: Mapping[str, float],
        names: Sequence[str] | None = None,
    ) -> None:
        self.problem = problem
        self.names = list(names) if names is not None else search_names(problem)
        self.space = SearchSpace(problem, self.names)
        self.fixed = {k: v for k, v in base_values.items() if k not in self.names}
        self.nfev = 0
        self.best: tuple[float, dict[str, float]] = (math.inf, dict(base_values))
        self.dt = problem.options.dt_exact_s

    def values(self, u: np.ndarray) -> dict[str, float]:
        x = self.space.values(u)
        return {**self.fixed, **{n: float(x[i]) for i, n in enumerate(self.names)}}

    def z_of(self, values: Mapping[str, float]) -> np.ndarray:
        """Unit coordinates of values (named for the scaled coordinates it replaces)."""
        return self.space.u_of(np.array([values[n] for n in self.names], float))

    def batch(self, Z: Sequence[np.ndarray]) -> list[float]:
        """J of many points in one parallel run (each with its own t_start)."""
        pr = self.problem
        vals = [self.values(np.asarray(z, float)) for z in Z]
        out = [BAD] * len(vals)
        ok = [i for i, v in enumerate(vals) if pr.thresholds_ordered(v)]
        if not ok:
            return out
        ts = np.array([float(vals[i].get("t_start", 0.0)) for i in ok])
        steps = [np.clip(np.rint((pr.t - t0) / self.dt).astype(np.int64), 0, None) for t0 in ts]
        union = np.unique(np.concatenate(steps))
        n = int(union[-1]) + 2
        P = np.stack([pr.model_vector(vals[i]) for i in ok])
        rows = exact.run_batch(P, pr.model_options, self.dt, n, union)
        self.nfev += len(ok)
        for k, i in enumerate(ok):
            r = rows[k][np.searchsorted(union, steps[k])]
            if not np.all(np.isfinite(r[:, exact.C_PSENS])):
                continue
            J, nu = ml_cost_rows(pr, r, P[k, MODEL_INDEX["Patm"]], ts[k], vals[i])
            out[i] = J
            if J < self.best[0]:
                full = {**vals[i], **{q: nu[q] for q in pr.nuisance if q != "t_start"}}
                self.best = (J, full)
        return out

    def __call__(self, z: np.ndarray) -> float:
        return self.batch([z])[0]

    def full_values(self, values: Mapping[str, float]) -> tuple[float, dict[str, float]]:
        """J and the values with the profiled nuisance filled in."""
        pr = self.problem
        v = self.values(self.z_of(values))
        p = pr.model_vector(v)
        t0 = float(v.get("t_start", 0.0))
        rows = pr.exact_rows(p, t0)
        J, nu = ml_cost_rows(pr, rows, p[MODEL_INDEX["Patm"]], t0, v)
        return J, {**v, **{q: nu[q] for q in pr.nuisance if q != "t_start"}}


@dataclass
class RunResult:
    J: float
    values: dict[str, float]
    start_J: float
    nfev: int
    wall_time_s: float
    stages: list[dict[str, Any]] = field(default_factory=list)


def cmaes(
    obj: ExactObjective,
    u0: np.ndarray,
    sigma0: float,
    maxfevals: int,
    seed: int,
    stds: np.ndarray | None = None,
    popsize: int | None = None,
) -> tuple[float, np.ndarray]:
    """One CMA-ES run (``cma``) in the unit search space from ``u0`` with step ``sigma0``
    (``stds`` scales it per variable), bounded to [0, 1]; returns (best J, best u)."""
    import cma

    opts: dict[str, Any] = {
        "bounds": [0.0, 1.0],
        "maxfevals": maxfevals,
        "seed": int(seed) + 1,
        "verbose": -9,
        "tolfun": 1e-6,
        "tolx": 1e-6,
    }
    if stds is not None:
        opts["CMA_stds"] = list(stds)
    if popsize:
        opts["popsize"] = popsize
    es = cma.CMAEvolutionStrategy(np.clip(u0, 1e-6, 1 - 1e-6), sigma0, opts)
    while not es.stop():
        U = es.ask()
        es.tell(U, obj.batch(U))
    return float(es.result.fbest), np.asarray(es.result.xbest)


def nelder_mead(obj: ExactObjective, z0: np.ndarray, maxfev: int) -> tuple[float, np.ndarray, int]:
    """Local Nelder–Mead (SciPy) on J from z0, within bounds; (J, z, evaluations)."""
    step = 0.02
    simplex = [z0]
    for i in range(len(z0)):
        zi = z0.copy()
        zi[i] = zi[i] + step if zi[i] + step <= 1.0 else zi[i] - step
        simplex.append(zi)
    res = optimize.minimize(
        obj,
        z0,
        method="Nelder-Mead",
        bounds=[(0.0, 1.0)] * len(z0),
        options={
            "maxfev": maxfev,
            "initial_simplex": np.array(simplex),
            "xatol": 1e-5,
            "fatol": 1e-6,
            "adaptive": True,
        },
    )
    return float(res.fun), np.asarray(res.x), int(res.nfev)


def distinct_starts(
    obj: ExactObjective, candidates: Sequence[Mapping[str, float]], n: int, min_dist: float = 0.15
) -> list[np.ndarray]:
    """Up to n candidates (best first) at least ``min_dist`` apart in unit-range coordinates."""
    out: list[np.ndarray] = []
    for c in candidates:
        z = obj.z_of(c)
        if all(np.max(np.abs(z - w)) >= min_dist for w in out):
            out.append(z)
        if len(out) == n:
            break
    return out


def search(
    problem: FitProblem,
    candidates: Sequence[Mapping[str, float]],
    *,
    n_runs: int = 3,
    maxfevals: int = 2500,
    sigma0: float = 0.15,
    polish_maxfev: int = 600,
    seed: int = 0,
    known: Sequence[str] = (),
    others: Sequence[Mapping[str, float]] = (),
    progress=None,
) -> dict[str, Any]:
    """Independent CMA-ES + Nelder–Mead runs from distinct candidates (best first); returns the
    best point, every run, and the verdict. Variables in ``known`` (identified by the staged
    stages) start with a CMA step a fifth of the others'."""
    t0 = time.perf_counter()
    base = dict(candidates[0])
    obj = ExactObjective(problem, base)
    stds = np.array([0.2 if n in known else 1.0 for n in obj.names])
    if not known:
        stds = np.ones(len(obj.names))
    for c in [*candidates, *others]:  # every proposal is scored: the best of any stage is kept
        obj(obj.z_of(c))
    # the staged candidates (steps focused on the mechanics), and the best other proposal
    # (multiple shooting, screen) with full steps, in case the staged identification misread
    # the data
    starts = distinct_starts(obj, candidates, 2 * n_runs - 1)
    focused = [True] * len(starts)
    if others:
        Jo = obj.batch([obj.z_of(c) for c in others])
        starts.insert(1, obj.z_of(others[int(np.argmin(Jo))]))
        focused.insert(1, False)
    full = np.ones(len(obj.names))
    runs: list[RunResult] = []
    for k, z0 in enumerate(starts):
        if len(runs) >= n_runs:
            Jr = min(r.J for r in runs)
            if sum(1 for r in runs if r.J - Jr <= AGREE_TOL) >= 2:
                break
        t1 = time.perf_counter()
        n0 = obj.nfev
        J0 = obj(z0)
        Jc, zc = cmaes(obj, z0, sigma0, maxfevals, seed + 17 * k, stds if focused[k] else full)
        Jn, zn, _ = nelder_mead(obj, zc, polish_maxfev)
        J, z = (Jn, zn) if Jn <= Jc else (Jc, zc)
        _, v = obj.full_values(obj.values(z))
        runs.append(RunResult(J, v, J0, obj.nfev - n0, time.perf_counter() - t1))
        if progress:
            progress(
                f"CMA-ES run {k + 1}/{len(starts)} (exact simulator): J {J0:.4g} → {Jc:.4g}, "
                f"Nelder–Mead → {Jn:.4g} ({obj.nfev - n0} runs, {time.perf_counter() - t1:.1f} s)"
            )
    # a last local finish from the best point ever seen (it may come from any run or stage):
    # a short CMA-ES with small steps (it follows the narrow valleys that the switching
    # thresholds cut), then Nelder–Mead
    Jb, vb = obj.best
    zb = obj.z_of(vb)
    cmaes(obj, zb, 0.02, maxfevals // 2, seed + 999)
    Jb, vb = obj.best
    zb = obj.z_of(vb)
    Jf, zf, _ = nelder_mead(obj, zb, polish_maxfev)
    J_best, v_best = obj.full_values(obj.values(zf if Jf < Jb else zb))
    J_best = min(J_best, Jf, Jb)
    agree = sum(1 for r in runs if r.J - J_best <= AGREE_TOL)
    return {
        "J": J_best,
        "values": v_best,
        "runs": [
            {"J": r.J, "start_J": r.start_J, "nfev": r.nfev, "wall_time_s": r.wall_time_s}
            for r in runs
        ],
        "n_runs": len(runs),
        "n_agree": agree,
        "reached": bool(agree >= 2),
        "nfev": obj.nfev,
        "wall_time_s": time.perf_counter() - t0,
    }


def verdict_text(rec: Mapping[str, Any]) -> str:
    n, k = rec["n_runs"], rec["n_agree"]
    if rec["reached"]:
        return f"optimum reached: {k} of {n} independent runs agree within {AGREE_TOL:g} in J"
    return (
        f"optimum NOT confirmed: only {k} of {n} independent runs end within {AGREE_TOL:g} of "
        "the best J"
    )


def nuisance_of(values: Mapping[str, float]) -> dict[str, float]:
    return nuisance_values({k: v for k, v in values.items() if k in NUISANCE_NAMES})


# ---- staged identification (seed §5) ---------------------------------------------------------
SOURCE_NAMES = ("Psource", "Rsource", "ET_Res_ratio")
THRESHOLD_NAMES = ("PBA_static", "PHalt_dyn", "threshold_taper")


def _sub_problem(problem: FitProblem, t_end_s: float) -> FitProblem:
    from dataclasses import replace

    sub = FitProblem(
        problem.trial,
        replace(problem.options, t_end_s=t_end_s),
        problem.model_options,
        problem.base,
    )
    sub.weights = {s: (w if s in ("pressure", "flow") else 0.0) for s, w in sub.weights.items()}
    return sub


def source_stage(
    problem: FitProblem,
    start: Mapping[str, float],
    seed: int = 0,
    maxfevals: int = 2400,
    n_runs: int = 6,
) -> dict[str, float] | None:
    """Seed §5 step 1: the source (Psource, Rsource and, with two compartments, the resistance
    ratio), the start time, the pressure offset and the flow gain from the pressure rise and
    the flow before the first growth (the tip is stuck, the model is a pneumatic fill). CMA-ES
    on J of pressure and flow in that window, the break-away threshold held above the data."""
    from etid.data.bursts import find_bursts

    data = problem.trial.window(problem.options.t_end_s).data
    b = find_bursts(data)
    if len(b.onsets) == 0:
        return None
    t_on = float(b.onsets[0]) - 0.02
    if np.sum(problem.t <= t_on) < 8:
        return None
    sub = _sub_problem(problem, t_on)
    names = [n for n in SOURCE_NAMES if n in problem.free] + (
        ["t_start"] if "t_start" in problem.nuisance else []
    )
    v0 = dict(start)
    v0["PBA_static"] = problem.bounds("PBA_static")[1]  # no growth in the fill window
    v0["PHalt_dyn"] = problem.bounds("PHalt_dyn")[0]
    obj = ExactObjective(sub, v0, names)
    # CMA runs from a Latin hypercube of starts, then Nelder–Mead from the best: the fill
    # window is short (cheap), and a single run can stop in the wrong one of the valleys
    # that trade start time, offset and resistance
    from scipy.stats import qmc

    U = qmc.LatinHypercube(d=len(names), seed=np.random.default_rng(seed)).random(n_runs)
    best = (math.inf, None)
    for k, u0 in enumerate(0.1 + 0.8 * U):
        J, z = cmaes(obj, u0, 0.25, maxfevals // n_runs, seed + 101 * k)
        if J < best[0]:
            best = (J, z)
    Jn, zn, _ = nelder_mead(obj, best[1], 300)
    if Jn < best[0]:
        best = (Jn, zn)
    _, vals = obj.full_values(obj.values(best[1]))
    return {k: vals[k] for k in (*names, "P_offset", "flow_gain") if k in vals}


def source_profile(
    problem: FitProblem,
    start: Mapping[str, float],
    n_grid: int = 8,
    seed: int = 0,
    maxfevals: int = 400,
) -> list[tuple[float, dict[str, float]]]:
    """The fill's valley: the source fitted on the fill window (as :func:`source_stage`) at
    fixed start times across the t_start bounds. A fill alone hardly separates the start time
    from the pressure offset and Psource (the rise is an exponential: a shift in time is a
    change of amplitude), so every point of the valley is a candidate for the whole trial.
    Returns (J on the fill window, values) per grid point, best first."""
    from etid.data.bursts import find_bursts

    data = problem.trial.window(problem.options.t_end_s).data
    b = find_bursts(data)
    if len(b.onsets) == 0 or "t_start" not in problem.nuisance:
        return []
    t_on = float(b.onsets[0]) - 0.02
    if np.sum(problem.t <= t_on) < 8:
        return []
    sub = _sub_problem(problem, t_on)
    names = [n for n in SOURCE_NAMES if n in problem.free]
    lo, hi = problem.bounds("t_start")
    out = []
    for k, t0 in enumerate(np.linspace(lo + 0.02 * (hi - lo), hi - 0.02 * (hi - lo), n_grid)):
        v0 = {**start, "t_start": float(t0)}
        v0["PBA_static"] = problem.bounds("PBA_static")[1]  # no growth in the fill window
        v0["PHalt_dyn"] = problem.bounds("PHalt_dyn")[0]
        obj = ExactObjective(sub, v0, names)
        J, z = cmaes(obj, np.full(len(names), 0.5), 0.25, maxfevals, seed + 31 * k)
        Jn, zn, _ = nelder_mead(obj, z, 150)
        if Jn < J:
            J, z = Jn, zn
        _, vals = obj.full_values(obj.values(z))
        out.append((J, {k2: vals[k2] for k2 in (*names, "t_start", "P_offset", "flow_gain")}))
    out.sort(key=lambda x: x[0])
    return out


def threshold_stage(problem: FitProblem, P_offset: float) -> dict[str, float]:
    """Seed §5 steps 2–3: thresholds from the sensed pressures at the bursts' onsets and ends
    (:func:`etid.initial.find_bursts`), corrected for the pressure offset.

    The first onset starts from rest: its pressure is the static break-away threshold. Later
    onsets and the ends give the stop threshold and the taper, P_on = PBA − taper·ΔL and
    P_end = PHalt + taper·ΔL (ΔL from the first onset), by least squares when the bursts show
    both; otherwise the taper keeps its start value."""
    from etid.data.bursts import find_bursts

    data = problem.trial.window(problem.options.t_end_s).data
    b = find_bursts(data)
    out: dict[str, float] = {}
    if len(b.onsets) == 0:
        return out
    P_abs = problem.base["Patm"] - P_offset  # data gauge → model absolute
    pba = P_abs + float(b.P_onset_gauge[0])
    out["PBA_static"] = pba
    L0 = float(b.L_onset[0])
    if len(b.ends) >= 1:
        # unknowns (PHalt, taper): P_end = PHalt + taper·ΔL; PBA − P_on = taper·ΔL
        A, y = [], []
        for L, P in zip(b.L_end, b.P_end_gauge, strict=True):
            A.append([1.0, L - L0])
            y.append(P_abs + P)
        for L, P in zip(b.L_onset[1:], b.P_onset_gauge[1:], strict=True):
            A.append([0.0, L - L0])
            y.append(pba - (P_abs + P))
        A_, y_ = np.array(A), np.array(y)
        taper = None
        if len(y_) >= 3 and np.ptp(A_[:, 1]) > 0.02:
            sol, *_ = np.linalg.lstsq(A_, y_, rcond=None)
            ph, taper = float(sol[0]), float(sol[1])
        if taper is None or taper < 0:
            taper = float(problem.start_values().get("threshold_taper", 0.0))
            ph = float(np.mean(y_[A_[:, 0] == 1.0] - taper * A_[A_[:, 0] == 1.0, 1]))
        out["PHalt_dyn"] = ph
        out["threshold_taper"] = taper
    return {k: float(np.clip(v, *problem.bounds(k))) for k, v in out.items() if k in problem.free}


PERTURB = {
    "Psource": ("abs", 2000.0),
    "Rsource": ("rel", 0.15),
    "ET_Res_ratio": ("abs", 0.1),
    "t_start": ("abs", 0.04),
    "PBA_static": ("abs", 1000.0),
    "PHalt_dyn": ("abs", 2000.0),
    "threshold_taper": ("rel", 0.5),
}
"""Spread of the screen around the staged estimates (Pa, relative, 1, s): about the error of
the fill and burst readings on noisy data (a 2-compartment fill does not separate Rsource,
the ratio and the start time well)."""


def drive_is_sensed(problem: FitProblem) -> bool:
    """Whether the sensor reads the compartment whose pressure drives the tip (one
    compartment; two with the supply-line split, where C2 = housing + tube). With the
    housing split the sensor reads the housing (C1) and the thresholds act on the tube (C2),
    which lags it by the flow through the resistance between them: the stop threshold read off
    the burst ends is then several kPa too high (7 kPa on a synthetic trial), and only the
    break-away pressure at the first onset (no flow yet) is close."""
    mo = problem.model_options
    return mo.compartments == 1 or mo.split != "housing"


def focused_names(problem: FitProblem) -> tuple[str, ...]:
    """Variables the staged identification reads off the data closely enough for the global
    search to take smaller steps in them."""
    names = [*SOURCE_NAMES, "t_start", "PBA_static"]
    if drive_is_sensed(problem):
        names += ["PHalt_dyn", "threshold_taper"]
    return tuple(names)


def staged_candidates(
    problem: FitProblem,
    start: Mapping[str, float],
    n_screen: int,
    seed: int = 0,
    progress=None,
) -> list[dict[str, float]]:
    """Candidates of the staged identification, best first: source and start time from the
    fill, thresholds from the bursts, then a Latin hypercube over the remaining free
    parameters (the mechanics), with the staged values held (half of the points) or spread
    by :data:`PERTURB` (the other half), scored by J on the exact simulator."""
    from scipy.stats import qmc

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    # the best fill fit with a free start time, and the fill's valley at fixed start times
    src = source_stage(problem, start, seed)
    valley = ([src] if src is not None else []) + [
        v for _, v in source_profile(problem, start, seed=seed)
    ]
    if not valley:
        valley = [{}]
    cands = []
    per = max(16, n_screen // len(valley))
    for src in valley:
        known = dict(src)
        thr = threshold_stage(problem, known.get("P_offset", 0.0))
        if not drive_is_sensed(problem):
            thr = {k: v for k, v in thr.items() if k == "PBA_static"}
        known.update(thr)
        if "PBA_static" in known and "PHalt_dyn" in known:
            gap = problem.options.min_threshold_gap_Pa
            if known["PBA_static"] - known["PHalt_dyn"] < gap:
                known["PHalt_dyn"] = known["PBA_static"] - gap
        names = search_names(problem)
        rest = [n for n in names if n not in known]
        space = SearchSpace(problem, rest)
        u = qmc.LatinHypercube(d=len(rest), seed=rng).random(per)
        for k, row in enumerate(u):
            x = space.values(row)
            c = {**start, **known}
            c.update({n: float(x[i]) for i, n in enumerate(rest)})
            if k % 2:
                for n in known:
                    if n in PERTURB and n in names:
                        kind, w = PERTURB[n]
                        v = (
                            known[n] * math.exp(rng.normal(0, w))
                            if kind == "rel"
                            else (known[n] + rng.normal(0, w))
                        )
                        c[n] = float(np.clip(v, *problem.bounds(n)))
            cands.append(c)
    obj = ExactObjective(problem, cands[0])
    Js = []
    for i in range(0, len(cands), 256):
        Js.extend(obj.batch([obj.z_of(c) for c in cands[i : i + 256]]))
    order = np.argsort(Js)
    if progress:
        progress(
            f"staged identification: {len(valley)} source fits along the fill's start-time "
            "valley, thresholds from the bursts; best: "
            + ", ".join(f"{k} {cands[order[0]][k]:.4g}" for k in known)
            + f"; mechanics screened around them ({len(cands)} points): best J "
            f"{Js[order[0]]:.4g} "
            f"({time.perf_counter() - t0:.1f} s)"
        )
    return [cands[i] for i in order if Js[i] < BAD]


def search_halving(
    problem: FitProblem,
    candidates: Sequence[Mapping[str, float]],
    *,
    others: Sequence[Mapping[str, float]] = (),
    n_starts: int = 8,
    n_final: int = 3,
    fev_first: int = 600,
    fev_final: int = 1500,
    sigma_first: float = 0.05,
    sigma_final: float = 0.03,
    polish_maxfev: int = 600,
    seed: int = 0,
    progress=None,
) -> dict[str, Any]:
    """Successive halving: short CMA-ES runs with small steps from ``n_starts`` distinct
    candidates (a large step loses a narrow basin the screen had found), then the best
    ``n_final`` distinct results continued with a longer run and a Nelder–Mead finish; returns
    the best point, every final run and the verdict (as :func:`search`)."""
    t0 = time.perf_counter()
    obj = ExactObjective(problem, dict(candidates[0]))
    for c in [*candidates, *others]:  # every proposal is scored: the best of any stage is kept
        obj(obj.z_of(c))
    starts = distinct_starts(obj, candidates, n_starts)
    if others:
        Jo = obj.batch([obj.z_of(c) for c in others])
        starts.append(obj.z_of(others[int(np.argmin(Jo))]))
    first = []
    for k, z0 in enumerate(starts):
        J, u = cmaes(obj, z0, sigma_first, fev_first, seed + 13 * k)
        first.append((J, u))
    first.sort(key=lambda x: x[0])
    if progress:
        progress(
            f"{len(starts)} short CMA-ES runs (exact simulator): J "
            + ", ".join(f"{J:.4g}" for J, _ in first)
            + f" ({time.perf_counter() - t0:.1f} s)"
        )
    finals: list[np.ndarray] = []
    for _, u in first:
        if all(np.max(np.abs(u - w)) >= 0.02 for w in finals):
            finals.append(u)
        if len(finals) == n_final:
            break
    runs: list[RunResult] = []
    for k, z0 in enumerate(finals):
        t1 = time.perf_counter()
        n0 = obj.nfev
        J0 = obj(z0)
        Jc, zc = cmaes(obj, z0, sigma_final, fev_final, seed + 1000 + 17 * k)
        Jn, zn, _ = nelder_mead(obj, zc, polish_maxfev)
        J, z = (Jn, zn) if Jn <= Jc else (Jc, zc)
        _, v = obj.full_values(obj.values(z))
        runs.append(RunResult(J, v, J0, obj.nfev - n0, time.perf_counter() - t1))
        if progress:
            progress(
                f"run {k + 1}/{len(finals)}: J {J0:.4g} → CMA-ES {Jc:.4g} → Nelder–Mead "
                f"{Jn:.4g} ({obj.nfev - n0} runs, {time.perf_counter() - t1:.1f} s)"
            )
    Jb, vb = obj.best
    zb = obj.z_of(vb)
    Jf, zf, _ = nelder_mead(obj, zb, polish_maxfev)
    J_best, v_best = obj.full_values(obj.values(zf if Jf < Jb else zb))
    agree = sum(1 for r in runs if r.J - J_best <= AGREE_TOL)
    return {
        "J": J_best,
        "values": v_best,
        "runs": [
            {"J": r.J, "start_J": r.start_J, "nfev": r.nfev, "wall_time_s": r.wall_time_s}
            for r in runs
        ],
        "first_J": [J for J, _ in first],
        "n_runs": len(runs),
        "n_agree": agree,
        "reached": bool(agree >= 2),
        "nfev": obj.nfev,
        "wall_time_s": time.perf_counter() - t0,
    }
