"""``fit``: multiple-shooting fits of one trial, validated on the exact simulator.

Steps (each recorded in the result's :class:`~etid.fitting.result.SolverRecord`):

1. **Screen** (exact simulator, :mod:`etid.fitting.starts`): a Latin hypercube over the free
   parameters' bounds, each point scored with the offsets and flow gain profiled out; the best
   points become the starts (explicit seed).
2. **Multiple shooting** (:mod:`etid.fitting.shooting`, IPOPT) from each start at the coarsest
   smoothing; the start whose optimum scores best *on the exact simulator* is continued
   through the sharper stages (continuation), each stage warm-started from the last.
3. **Global search** (the default, ``search = "global"``, :mod:`etid.fitting.optimum`):
   independent runs on the exact simulator, each a teacher-forced fit at the switching events
   read off the reel, the thresholds from its drive pressure, then a free-running local
   search; the multiple-shooting result competes as a proposal, and the verdict says whether
   at least two runs agree and how far each signal's residual is from the data's own noise.
   Otherwise (``search = "shooting"``), a **polish** on the exact simulator with Nelder–Mead
   (:mod:`etid.fitting.polish`) from the best distinct candidates, and from the data's burst
   thresholds on start-stop trials.
4. **Validate**: the reported errors are those of the exact simulator; the covariance of the
   decision variables comes from the exact simulator's residual Jacobian
   (:mod:`etid.fitting.covariance`).

With ``jobs`` > 1 the independent parts run in worker processes (:class:`etid._pool.Tasks`):
the multiple-shooting starts, the forced starts of each variant of the events and the
free-running screen (both started with the multiple shooting: they do not depend on its
result, :func:`etid.fitting.optimum.prepare`) and the runs of the search. Every part has its
own seed and the results are taken in order, so the fit is the one made in one process.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from etid._io import code_version
from etid._pool import Tasks, serial_blas
from etid._pool import tasks as pool_tasks
from etid.constants import KIND_EVERSION, PRESET_EVTMOD
from etid.errors import EtidError
from etid.fitting import optimum
from etid.fitting.covariance import decision_covariance
from etid.fitting.noise import noise_ratios
from etid.fitting.objective import ExactObjective
from etid.fitting.options import FitOptions
from etid.fitting.polish import Polished, burst_polish, polish
from etid.fitting.problem import FitProblem, make_problem
from etid.fitting.result import (
    Costs,
    FitResult,
    OptimumRecord,
    PolishRecord,
    RunRecord,
    Scores,
    ScreenRecord,
    SolverRecord,
    StageRecord,
    StartRecord,
)
from etid.fitting.shooting import ShootingNLP, StageResult, initial_states
from etid.fitting.starts import distinct, screen
from etid.model import exact
from etid.model.registry import MODEL_NAMES, NUISANCE_NAMES, REGISTRY
from etid.model.sensors import author_nuisance, nuisance_values
from etid.model.smooth import Smoothing
from etid.parameter_sets import parameter_set
from etid.trials import Trial, load_trial

Progress = Callable[[str], None]
code_version()  # the code's version as imported (recorded in every result)


def _quiet(_: str) -> None:
    return None


@dataclass
class FitRun:
    """What :func:`run_fit` did: the records of each step and the values it ended at."""

    screen: ScreenRecord
    starts: list[StartRecord]
    stages: list[StageRecord]
    smooth: StageResult
    """The multiple-shooting stage result that scores best on the exact simulator."""
    ipopt_exact: tuple[float, dict[str, float]]
    """(exact cost, values) of the best multiple-shooting result."""
    final: dict[str, float]
    sigma: dict[str, float]
    sigma_floor: dict[str, float] = field(default_factory=dict)
    polish: PolishRecord | None = None
    optimum: OptimumRecord | None = None
    wall_time_s: float = 0.0


def _stage_record(
    stage: Smoothing, build_time_s: float, r: StageResult, exact_cost: float
) -> StageRecord:
    return StageRecord(
        smoothing=r.smoothing,
        mode_time_constant_s=stage.mode_time_constant_s,
        status=r.status,
        success=r.success,
        iterations=r.iterations,
        smooth_cost=r.cost,
        exact_cost=exact_cost,
        build_time_s=build_time_s,
        wall_time_s=r.wall_time_s,
    )


def _first_stage_nlp(problem: FitProblem) -> ShootingNLP:
    s, tau, h, it = problem.options.stages[0]
    return ShootingNLP(problem, Smoothing(s, tau), h, it)


def _solve_first_stage(
    problem: FitProblem, i: int, start: Mapping[str, float], nlp: ShootingNLP | None
) -> tuple[float, dict[str, float], StageResult, float]:
    """Stage 1 from start ``i`` (a task of :func:`run_fit`; ``nlp``: the stage's NLP when run
    here, built anew in a worker): (exact cost, values with the profiled nuisance, result,
    the NLP's build time [s])."""
    nlp = nlp or _first_stage_nlp(problem)
    X0 = initial_states(problem, nlp.model, start, from_measurements=bool(i % 2))
    r = nlp.solve(start, X0)
    c_ex, v_ex = problem.profiled(r.values)
    return c_ex, v_ex, r, nlp.build_time_s


def run_fit(problem: FitProblem, progress: Progress = _quiet, tasks: Tasks | None = None) -> FitRun:
    """Fit one problem (see the module docstring); the records of every step. ``tasks``:
    where the independent starts and runs go (default: here, one after the other; the
    result is the same)."""
    tasks = tasks or Tasks()
    t_all = time.perf_counter()
    opt = problem.options
    rng = np.random.default_rng(opt.seed)

    t0 = time.perf_counter()
    screened = screen(problem, rng)
    screen_rec = ScreenRecord(len(screened), screened[0][0], time.perf_counter() - t0)
    progress(
        f"screened {len(screened)} points on the exact simulator: best cost "
        f"{screened[0][0]:.3g} ({screen_rec.wall_time_s:.1f} s)"
    )
    starts = [v for _, v in screened[: opt.n_starts]]
    if problem.start is not None and opt.reference_start:
        starts.append(problem.start_values())

    stages = [Smoothing(s, tau) for s, tau, _, _ in opt.stages]
    max_steps = [h for _, _, h, _ in opt.stages]
    max_iters = [it for _, _, _, it in opt.stages]

    # stage 1 from every start; nodes from the start's exact simulation, or (every other
    # start) from the measurements
    first = _first_stage_nlp(problem) if tasks.serial else None  # in a worker: built there
    started = [tasks.start(_solve_first_stage, problem, i, s, first) for i, s in enumerate(starts)]
    prepared = None
    if opt.search == "global":  # what the global search can do before its start is known
        prepared = optimum.prepare(problem, int(rng.integers(1 << 31)), tasks=tasks)
    if not tasks.serial:
        progress(
            f"multiple shooting from {len(starts)} starts in {tasks.workers} worker processes"
            + (", the search's forced starts and screen beside it" if prepared else "")
        )
    solved = [t.result() for t in started]
    start_recs: list[StartRecord] = []
    stage1: list[tuple[float, dict[str, float], StageResult]] = []
    for i, (c_ex, v_ex, r, _) in enumerate(solved):
        start_recs.append(
            StartRecord(
                start=i,
                nodes_from="measurements" if i % 2 else "simulation",
                status=r.status,
                iterations=r.iterations,
                smooth_cost=r.cost,
                exact_cost=c_ex,
                wall_time_s=r.wall_time_s,
            )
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
    smooth_best = last  # the stage result that scores best on the exact simulator
    build_s = first.build_time_s if first is not None else solved[0][3]
    stage_recs = [_stage_record(stages[0], build_s, last, best[0])]
    candidates = [(c, v) for c, v, _ in stage1[: opt.n_polish]]
    sigma_floor: dict[str, float] = {}
    if opt.reweight:
        sigma_floor = dict(problem.sigma_floor)
        sigma = problem.reestimate_sigma(exact_best[1])
        exact_best = problem.profiled(exact_best[1])
        candidates = [problem.profiled(v) for _, v in candidates]
        progress(
            "noise levels from the residuals: "
            + ", ".join(f"{k} {v:.3g}" for k, v in sigma.items())
        )

    # continuation from the best start
    for stage, h, it in zip(stages[1:], max_steps[1:], max_iters[1:], strict=True):
        nlp = ShootingNLP(problem, stage, h, it)
        r = nlp.solve(last.values, last.states)
        c_ex, v_ex = problem.profiled(r.values)
        stage_recs.append(_stage_record(stage, nlp.build_time_s, r, c_ex))
        progress(
            f"smoothing {stage.smoothing:g}: {r.status} in {r.iterations} it, smooth cost "
            f"{r.cost:.3g}, exact {c_ex:.3g} ({r.wall_time_s:.1f} s)"
        )
        if np.isfinite(r.cost):
            last = r
        candidates.append((c_ex, v_ex))
        if c_ex < exact_best[0]:
            exact_best = (c_ex, v_ex)
            smooth_best = r

    polish_rec = None
    final = exact_best[1]
    if opt.polish and opt.search != "global":  # the global search takes the polish's part
        seeds = distinct(problem, candidates, opt.n_polish)
        polished: list[Polished] = []
        for c0, v0 in seeds:
            pol = polish(problem, v0, opt.polish_maxfev)
            progress(
                f"polish (Nelder–Mead, exact simulator): cost {c0:.3g} → {pol.cost:.3g} in "
                f"{pol.nfev} evaluations ({pol.wall_time_s:.1f} s)"
            )
            polished.append(pol)
        bursts = burst_polish(problem, seeds[0][1], rng, opt.n_burst_starts, opt.polish_maxfev)
        if bursts:
            best_burst = min(bursts, key=lambda d: d.cost)
            progress(
                f"bursting starts ({len(bursts)}, data thresholds): best cost "
                f"{best_burst.cost:.3g} ({sum(b.wall_time_s for b in bursts):.1f} s)"
            )
            polished.extend(bursts)
        pol = min(polished, key=lambda d: d.cost)
        polish_rec = PolishRecord(pol.cost, pol.nfev, pol.message, pol.wall_time_s, len(polished))
        if pol.cost <= exact_best[0]:
            final = pol.values
    optimum_rec = None
    if prepared is not None:
        final, optimum_rec = _global_search(problem, final, screened, prepared, progress, tasks)
    return FitRun(
        screen=screen_rec,
        starts=start_recs,
        stages=stage_recs,
        smooth=smooth_best,
        ipopt_exact=exact_best,
        final=final,
        sigma=dict(problem.sigma),
        sigma_floor=sigma_floor,
        polish=polish_rec,
        optimum=optimum_rec,
        wall_time_s=time.perf_counter() - t_all,
    )


def _global_search(
    problem: FitProblem,
    shooting_final: dict[str, float],
    screened: list[tuple[float, dict[str, float]]],
    prepared: optimum.Prepared,
    progress: Progress,
    tasks: Tasks,
) -> tuple[dict[str, float], OptimumRecord]:
    """The global stage (:mod:`etid.fitting.optimum`): independent runs of the search (a
    teacher-forced fit at the switching events read off the reel, the thresholds from its
    drive pressure, a free-running local search), the multiple-shooting result and the
    screen's best points as proposals; the best point by the profiled likelihood J wins (the
    shooting result if the search did not beat it). The verdict: reached when at least two
    runs agree, with each signal's residual RMS against the data's own noise."""
    opt = problem.options
    start = {**problem.start_values(), **shooting_final}
    res = optimum.search(
        problem,
        start,
        n_runs=opt.n_runs,
        seed=prepared.seed,
        proposals=[shooting_final] + [v for _, v in screened[:10]],
        progress=progress,
        tasks=tasks,
        prepared=prepared,
    )
    J_shoot, _ = ExactObjective(problem, start).full_values(shooting_final)
    names = (*problem.free, *problem.nuisance)
    final = {k: res.values[k] for k in names} if res.J <= J_shoot else shooting_final
    ratios = noise_ratios(problem, final)
    verdict = optimum.verdict_text(res, ratios)
    progress(f"{verdict} (J {res.J:.5g}; multiple shooting {J_shoot:.5g})")
    record = OptimumRecord(
        J=float(min(res.J, J_shoot)),
        J_shooting=float(J_shoot),
        runs=[
            RunRecord(
                J=float(r.J),
                start_J=float(r.start_J),
                nfev=int(r.nfev),
                wall_time_s=float(r.wall_time_s),
                stages={k: float(v) for k, v in r.stages.items()},
            )
            for r in res.runs
        ],
        n_runs=len(res.runs),
        n_agree=int(res.n_agree),
        reached=bool(res.reached),
        nfev=int(res.nfev),
        wall_time_s=float(res.wall_time_s),
        verdict=verdict,
        events=int(res.events),
        noise_ratio={k: float(v) for k, v in ratios.items()},
    )
    return final, record


# ---- public API ----------------------------------------------------------------------------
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


def _solver_record(run: FitRun) -> SolverRecord:
    last = run.stages[-1]
    summary = (
        f"IPOPT multiple shooting, {len(run.starts)} starts × {len(run.stages)} stages "
        f"(last: {last.status}, {last.iterations} it)"
    )
    if run.optimum is not None:
        summary += (
            f", then {run.optimum.n_runs} runs of the global search (forced fit, thresholds, "
            f"CMA-ES) on the exact simulator ({run.optimum.nfev} simulations)"
        )
    if run.polish is not None:
        summary += f", Nelder–Mead polish {run.polish.nfev} evaluations"
    return SolverRecord(
        summary=summary,
        status=last.status,
        iterations=int(
            sum(s.iterations for s in run.stages) + sum(s.iterations for s in run.starts[1:])
        ),
        screen=run.screen,
        starts=run.starts,
        stages=run.stages,
        polish=run.polish,
        optimum=run.optimum,
    )


def fit(
    problem: FitProblem,
    progress: Progress = _quiet,
    data_dir: str | Path | None = None,
    jobs: int = 1,
) -> FitResult:
    """Fit a problem and validate it on the exact simulator (see the module docstring).
    ``jobs`` > 1: the independent starts and runs in that many worker processes (the same
    result, sooner). BLAS runs in one thread here (:func:`etid._pool.serial_blas`)."""
    with serial_blas(), pool_tasks(jobs) as tasks:
        run = run_fit(problem, progress, tasks)
    final = run.final
    values = {n: final[n] for n in problem.free}
    nuisance = nuisance_values({k: final[k] for k in problem.nuisance})
    ps = problem.parameter_set(values)
    rmse = {
        "smooth": problem.scores(run.smooth.smooth_predictions),
        "exact_ipopt": problem.exact_scores(run.ipopt_exact[1]),
        "exact": problem.exact_scores(final),
    }
    hand = hand_tuned_scores(problem, data_dir)
    if hand is not None:
        rmse["hand_tuned"] = hand
    decision = {**values, **{k: nuisance[k] for k in problem.nuisance}}
    cov = decision_covariance(problem, decision)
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
        cost=Costs(smooth=float(run.smooth.cost), exact=float(problem.evaluate(final)[0])),
        sigma=dict(run.sigma),
        weights=dict(problem.weights),
        solver=_solver_record(run),
        wall_time_s=float(run.wall_time_s),
        version=code_version(),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        units={n: REGISTRY[n].unit for n in (*MODEL_NAMES, *NUISANCE_NAMES)},
        covariance=cov.covariance.tolist(),
        covariance_names=list(cov.names),
        **problem.statistics(decision),
    )


def fit_trial(
    trial: str | Trial,
    options: FitOptions | None = None,
    *,
    data_dir: str | Path | None = None,
    progress: Progress = _quiet,
    jobs: int = 1,
) -> FitResult:
    """``etid fit --trial ID`` as a function: load, fit, validate (``jobs``: see :func:`fit`).

    >>> from etid.fitting.fit import fit_trial
    >>> result = fit_trial("demo")            # doctest: +SKIP
    >>> print(result.summary())               # doctest: +SKIP
    """
    t = trial if isinstance(trial, Trial) else load_trial(trial, data_dir)
    return fit(make_problem(t, options), progress, data_dir, jobs)
