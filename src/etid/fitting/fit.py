"""``fit``: multiple-shooting fits of one trial, validated on the exact simulator.

Steps (each recorded in the result):

1. **Screen** (exact simulator): a Latin hypercube over the free parameters' bounds, each
   point scored with the offsets and flow gain profiled out; the best points become the starts
   (explicit seed).
2. **Multiple shooting** (:mod:`etid.shooting`, IPOPT) from each start at the coarsest
   smoothing; the start whose optimum scores best *on the exact simulator* is continued
   through the sharper stages (continuation), each stage warm-started from the last.
3. **Polish** on the exact simulator with Nelder–Mead (SciPy) from the best exact point: burst
   timing is sensitive, and the smooth optimum does not always carry over.
4. **Validate**: the reported errors are those of the exact simulator.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize
from scipy.stats import qmc

from etid._io import code_version
from etid.constants import KIND_EVERSION, KIND_FIXED_VOLUME, PRESET_EVTMOD
from etid.data import Trial
from etid.data.bursts import find_bursts, threshold_estimates
from etid.errors import EtidError
from etid.fitting.problem import FitOptions, FitProblem, Scores, base_parameter_set
from etid.fitting.result import FitResult
from etid.fitting.shooting import ShootingNLP, initial_states
from etid.model import exact
from etid.model.exact import C_PSENS
from etid.model.options import ModelOptions, preset
from etid.model.registry import MODEL_INDEX, MODEL_NAMES, NUISANCE_NAMES, REGISTRY
from etid.model.sensors import author_nuisance, nuisance_values
from etid.model.smooth import Smoothing
from etid.parameter_sets import ParameterSet, parameter_set
from etid.trials import load_trial

Progress = Callable[[str], None]
code_version()  # the code's version as imported (recorded in every result)


def _quiet(_: str) -> None:
    return None


def _gap_ok(problem: FitProblem, values: Mapping[str, float], gap: float | None = None) -> bool:
    gap = problem.options.min_threshold_gap_Pa if gap is None else gap
    pba = values.get("PBA_static", problem.base["PBA_static"])
    ph = values.get("PHalt_dyn", problem.base["PHalt_dyn"])
    return pba - ph >= gap - 1e-6


def screen(problem: FitProblem, rng: np.random.Generator) -> list[tuple[float, dict[str, float]]]:
    """Exact-simulator costs of a Latin hypercube of free values (t_start = 0), best first."""
    free = problem.free
    n = problem.options.n_screen
    zlo, zhi = problem.z_bounds(free)
    u = qmc.LatinHypercube(d=len(free), seed=rng).random(n)
    Z = zlo + u * (zhi - zlo)
    cands = [{nm: float(problem.from_z(nm, z[i])) for i, nm in enumerate(free)} for z in Z]
    # half of the points keep the thresholds the data's bursts show (seed §5, steps 2–3)
    est = threshold_estimates(
        problem.trial.window(problem.options.t_end_s).data, problem.base["Patm"]
    )
    est = {k: float(np.clip(v, *problem.bounds(k))) for k, v in est.items() if k in free}
    for c in cands[: n // 2]:
        c.update(est)
    start = {k: v for k, v in problem.start_values().items() if k in free}
    cands.insert(0, start)
    gap = problem.options.min_threshold_gap_Pa
    for c in cands:  # keep the break-away threshold above the stop threshold
        if "PBA_static" in c and "PHalt_dyn" in c and c["PBA_static"] - c["PHalt_dyn"] < gap:
            lo = problem.bounds("PHalt_dyn")[0]
            c["PHalt_dyn"] = max(lo, c["PBA_static"] - gap - 0.5 * abs(c["PHalt_dyn"] - lo))
    return score_batch(problem, [c for c in cands if _gap_ok(problem, c)], 0.0)


def score_batch(
    problem: FitProblem, cands: list[dict[str, float]], t_start: float
) -> list[tuple[float, dict[str, float]]]:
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


def _exact(problem: FitProblem, values: Mapping[str, float]) -> tuple[float, dict[str, float]]:
    """Exact cost with the non-temporal nuisance profiled; returns (cost, full values)."""
    cost, nu = problem.evaluate(values, profile=True)
    full = {
        **{k: v for k, v in values.items() if k not in NUISANCE_NAMES},
        **{k: nu[k] for k in problem.nuisance},
    }
    return cost, full


def polish(
    problem: FitProblem,
    values: Mapping[str, float],
    maxfev: int,
    min_gap_Pa: float | None = None,
) -> dict[str, Any]:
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
        if not _gap_ok(problem, v, min_gap_Pa):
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
    best_cost, best = _exact(problem, unpack(res.x))
    return {
        "values": best,
        "cost": best_cost,
        "nfev": int(res.nfev),
        "message": str(res.message),
        "wall_time_s": time.perf_counter() - t0,
    }


def _same(problem: FitProblem, a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    """Two candidates closer than 1 % of every free parameter's bound range."""
    for n in problem.free:
        lo, hi = problem.z_bounds([n])
        if abs(problem.to_z(n, a[n]) - problem.to_z(n, b[n])) > 0.01 * (hi[0] - lo[0]):
            return False
    return True


def burst_polish(
    problem: FitProblem, values: Mapping[str, float], rng: np.random.Generator, n: int, maxfev: int
) -> list[dict[str, Any]]:
    """Polishes started in the bursting basin (when the data show at least two bursts).

    Least squares can reach a steady-growth optimum from which the bursting one is not
    downhill. Starts: the best candidate with the switching thresholds the data's bursts show
    (seed §5, steps 2–3) and a Latin hypercube over the other free parameters, scored on the
    exact simulator; the best ``n`` are polished first with the break-away threshold held half
    the data's hysteresis above the stop threshold, then freely.
    """
    data = problem.trial.window(problem.options.t_end_s).data
    bursts = find_bursts(data)
    if len(bursts.ends) < 1 or len(bursts.onsets) < 2:
        return []
    est = threshold_estimates(data, problem.base["Patm"])
    est = {k: float(np.clip(v, *problem.bounds(k))) for k, v in est.items() if k in problem.free}
    if "PBA_static" not in est or "PHalt_dyn" not in est:
        return []
    held_gap = max(
        problem.options.min_threshold_gap_Pa, 0.5 * (est["PBA_static"] - est["PHalt_dyn"])
    )
    # screen the other free parameters with the data's thresholds (exact simulator, batch)
    others = [k for k in problem.free if k not in est]
    zlo, zhi = problem.z_bounds(others)
    u = qmc.LatinHypercube(d=len(others), seed=rng).random(problem.options.n_screen)
    cands = [{**values, **est}]
    for z in zlo + u * (zhi - zlo):
        cands.append(
            {**values, **est, **{k: float(problem.from_z(k, z[i])) for i, k in enumerate(others)}}
        )
    scored = score_batch(problem, cands, float(values.get("t_start", 0.0)))
    out = []
    for _, v in scored[:n]:
        first = polish(problem, v, maxfev // 2, min_gap_Pa=held_gap)
        out.append(polish(problem, first["values"], maxfev // 2))
    return out


def run_fit(problem: FitProblem, progress: Progress = _quiet) -> dict[str, Any]:
    """Fit one problem; returns a plain record (see :func:`etid.results.fit_result`)."""
    t_all = time.perf_counter()
    opt = problem.options
    rng = np.random.default_rng(opt.seed)
    record: dict[str, Any] = {"stages": [], "starts": []}

    t0 = time.perf_counter()
    screened = screen(problem, rng)
    record["screen"] = {
        "n": len(screened),
        "best_cost": screened[0][0],
        "wall_time_s": time.perf_counter() - t0,
    }
    progress(
        f"screened {len(screened)} points on the exact simulator: best cost "
        f"{screened[0][0]:.3g} ({record['screen']['wall_time_s']:.1f} s)"
    )
    starts = [v for _, v in screened[: opt.n_starts]]
    if problem.start is not None and opt.reference_start:
        starts.append(problem.start_values())

    stages = [Smoothing(s, tau) for s, tau, _, _ in opt.stages]
    max_steps = [h for _, _, h, _ in opt.stages]
    max_iters = [it for _, _, _, it in opt.stages]

    # stage 1 from every start; nodes from the start's exact simulation, or (every other
    # start) from the measurements
    nlp = ShootingNLP(problem, stages[0], max_steps[0], max_iters[0])
    stage1: list[tuple[float, dict[str, float], Any]] = []
    for i, s in enumerate(starts):
        X0 = initial_states(problem, nlp.model, s, from_measurements=bool(i % 2))
        r = nlp.solve(s, X0)
        c_ex, v_ex = _exact(problem, r.values)
        record["starts"].append(
            {
                "start": i,
                "nodes_from": "measurements" if i % 2 else "simulation",
                "status": r.status,
                "iterations": r.iterations,
                "smooth_cost": r.cost,
                "exact_cost": c_ex,
                "wall_time_s": r.wall_time_s,
            }
        )
        progress(
            f"start {i + 1}/{len(starts)}: {r.status} in {r.iterations} it, smooth cost "
            f"{r.cost:.3g}, exact {c_ex:.3g} ({r.wall_time_s:.1f} s)"
        )
        stage1.append((c_ex, v_ex, r))
    stage1.sort(key=lambda x: x[0])
    best = stage1[0]
    exact_best = (best[0], best[1])
    last = best[2]
    smooth_best = (best[0], last)  # the stage result that scores best on the exact simulator
    record["stages"].append(_stage_record(nlp, last, best[0]))
    candidates = [(c, v) for c, v, _ in stage1[: opt.n_polish]]
    if opt.reweight:
        record["sigma_floor"] = dict(problem.sigma_floor)
        sigma = problem.reestimate_sigma(exact_best[1])
        exact_best = _exact(problem, exact_best[1])
        candidates = [_exact(problem, v) for _, v in candidates]
        progress(
            "noise levels from the residuals: "
            + ", ".join(f"{k} {v:.3g}" for k, v in sigma.items())
        )
    record["sigma"] = dict(problem.sigma)

    # continuation from the best start
    for stage, h, it in zip(stages[1:], max_steps[1:], max_iters[1:], strict=True):
        nlp = ShootingNLP(problem, stage, h, it)
        r = nlp.solve(last.values, last.states)
        c_ex, v_ex = _exact(problem, r.values)
        record["stages"].append(_stage_record(nlp, r, c_ex))
        progress(
            f"smoothing {stage.smoothing:g}: {r.status} in {r.iterations} it, smooth cost "
            f"{r.cost:.3g}, exact {c_ex:.3g} ({r.wall_time_s:.1f} s)"
        )
        if np.isfinite(r.cost):
            last = r
        candidates.append((c_ex, v_ex))
        if c_ex < exact_best[0]:
            exact_best = (c_ex, v_ex)
            smooth_best = (c_ex, r)
    record["smooth"] = smooth_best[1]
    record["ipopt_exact"] = {"cost": exact_best[0], "values": exact_best[1]}

    if opt.polish:
        # Nelder–Mead on the exact simulator from the best distinct candidates
        candidates.sort(key=lambda x: x[0])
        seeds: list[tuple[float, dict[str, float]]] = []
        for c, v in candidates:
            if all(not _same(problem, v, w) for _, w in seeds):
                seeds.append((c, v))
            if len(seeds) == opt.n_polish:
                break
        polished = []
        for c0, v0 in seeds:
            pol = polish(problem, v0, opt.polish_maxfev)
            progress(
                f"polish (Nelder–Mead, exact simulator): cost {c0:.3g} → {pol['cost']:.3g} in "
                f"{pol['nfev']} evaluations ({pol['wall_time_s']:.1f} s)"
            )
            polished.append(pol)
        bursts = burst_polish(problem, seeds[0][1], rng, opt.n_burst_starts, opt.polish_maxfev)
        if bursts:
            best_burst = min(bursts, key=lambda d: d["cost"])
            progress(
                f"bursting starts ({len(bursts)}, data thresholds): best cost "
                f"{best_burst['cost']:.3g} ({sum(b['wall_time_s'] for b in bursts):.1f} s)"
            )
            polished.extend(bursts)
        pol = min(polished, key=lambda d: d["cost"])
        record["polish"] = {k: v for k, v in pol.items() if k != "values"}
        record["polish"]["n_starts"] = len(polished)
        final = pol["values"] if pol["cost"] <= exact_best[0] else exact_best[1]
    else:
        final = exact_best[1]
    record["final"] = final
    record["wall_time_s"] = time.perf_counter() - t_all
    return record


def _stage_record(nlp: ShootingNLP, r: Any, exact_cost: float) -> dict[str, Any]:
    return {
        "smoothing": r.smoothing,
        "mode_time_constant_s": nlp.stage.mode_time_constant_s,
        "status": r.status,
        "success": r.success,
        "iterations": r.iterations,
        "smooth_cost": r.cost,
        "exact_cost": exact_cost,
        "build_time_s": nlp.build_time_s,
        "wall_time_s": r.wall_time_s,
    }


# ---- public API ----------------------------------------------------------------------------
def model_options_for(options: FitOptions) -> ModelOptions:
    """Model options of a fit: the preset, with the fit's compartments and split."""
    overrides: dict[str, Any] = {"compartments": options.compartments}
    if options.split is not None:
        overrides["split"] = options.split
    return preset(options.preset, **overrides)


def make_problem(
    trial: Trial, options: FitOptions | None = None, start: ParameterSet | None = None
) -> FitProblem:
    """The fit problem of a trial: rig values known, the options' free parameters free."""
    if trial.info.kind == KIND_FIXED_VOLUME:
        raise EtidError(
            f"trial {trial.id} is a fixed-volume fill (no eversion): its source and volume are "
            "fitted by `etid report fills` (etid.source), not by `etid fit`"
        )
    options = options or FitOptions()
    mo = model_options_for(options)
    base = base_parameter_set(trial, mo, dict(options.fixed))
    return FitProblem(trial, options, mo, base, start=start)


def hand_tuned_scores(problem: FitProblem, data_dir: str | Path | None = None) -> Scores | None:
    """Exact-simulator scores of the author's hand-tuned set for the trial (his model options,
    his sensor conventions), or None when there is none."""
    info = problem.trial.info
    if info.reference_set is None or info.kind != KIND_EVERSION:
        return None
    group = "2comp" if problem.model_options.compartments == 2 else "1comp"
    try:
        hand = parameter_set(f"{group}/set{info.reference_set}", data_dir)
    except EtidError:
        return None
    opts = hand.options(PRESET_EVTMOD)
    p = hand.model_vector()
    n = problem.n_steps(0.0)
    rows = exact.run(p, opts, problem.options.dt_exact_s, n, problem.sample_steps(0.0))
    nu = author_nuisance(info.campaign, hand["Patm"])
    return problem.scores(problem.predictions(rows, hand["Patm"], nu))


def _at_bounds(problem: FitProblem, values: Mapping[str, float]) -> dict[str, str]:
    out = {}
    for n in problem.decision_names:
        lo, hi = problem.bounds(n)
        tol = 1e-3 * (hi - lo)
        if values[n] <= lo + tol:
            out[n] = "lower"
        elif values[n] >= hi - tol:
            out[n] = "upper"
    return out


def fit(
    problem: FitProblem, progress: Progress = _quiet, data_dir: str | Path | None = None
) -> FitResult:
    """Fit a problem and validate it on the exact simulator (see the module docstring)."""
    rec = run_fit(problem, progress)
    final = rec["final"]
    smooth = rec["smooth"]
    values = {n: final[n] for n in problem.free}
    nuisance = nuisance_values({k: final[k] for k in problem.nuisance})
    ps = problem.parameter_set(values)
    rmse = {
        "smooth": problem.scores(smooth.smooth_predictions).as_dict(),
        "exact_ipopt": problem.exact_scores(rec["ipopt_exact"]["values"]).as_dict(),
        "exact": problem.exact_scores(final).as_dict(),
    }
    hand = hand_tuned_scores(problem, data_dir)
    if hand is not None:
        rmse["hand_tuned"] = hand.as_dict()
    last_stage = rec["stages"][-1]
    solver = {
        "summary": (
            f"IPOPT multiple shooting, {len(rec['starts'])} starts × "
            f"{len(rec['stages'])} stages (last: {last_stage['status']}, "
            f"{last_stage['iterations']} it), Nelder–Mead polish "
            f"{rec.get('polish', {}).get('nfev', 0)} evaluations"
        ),
        "status": last_stage["status"],
        "iterations": int(
            sum(s["iterations"] for s in rec["stages"])
            + sum(s["iterations"] for s in rec["starts"][1:])
        ),
        "screen": rec["screen"],
        "starts": rec["starts"],
        "stages": rec["stages"],
        "polish": rec.get("polish"),
    }
    window = (float(problem.t[0]), float(problem.t[-1]))
    return FitResult(
        trial_id=problem.trial.id,
        data_sha256=problem.trial.sha256,
        data_file=str(problem.trial.info.file) if problem.trial.info.file else None,
        window_s=window,
        preset=problem.options.preset,
        model_options=problem.model_options.to_dict(),
        fit_options=problem.options.to_dict(),
        parameters={n: ps[n] for n in MODEL_NAMES},
        free=list(problem.free),
        nuisance=nuisance,
        bounds={n: list(problem.bounds(n)) for n in problem.decision_names},
        at_bounds=_at_bounds(problem, {**values, **nuisance}),
        rmse=rmse,
        cost={"smooth": float(smooth.cost), "exact": float(problem.evaluate(final)[0])},
        sigma=dict(rec.get("sigma", problem.sigma)),
        weights=dict(problem.weights),
        solver=solver,
        wall_time_s=float(rec["wall_time_s"]),
        version=code_version(),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        units={n: REGISTRY[n].unit for n in (*MODEL_NAMES, *NUISANCE_NAMES)},
    )


def fit_trial(
    trial: str | Trial,
    options: FitOptions | None = None,
    *,
    data_dir: str | Path | None = None,
    progress: Progress = _quiet,
) -> FitResult:
    """``etid fit --trial ID`` as a function: load, fit, validate.

    >>> from etid.fitting.fit import fit_trial
    >>> result = fit_trial("demo")            # doctest: +SKIP
    >>> print(result.summary())               # doctest: +SKIP
    """
    t = trial if isinstance(trial, Trial) else load_trial(trial, data_dir)
    return fit(make_problem(t, options), progress, data_dir)
