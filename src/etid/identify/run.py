"""``identify``: from a saved fit to its profiles, intervals, verdicts and trade-offs.

Steps:

1. The problem the fit solved (:func:`etid.fitting.problem.problem_from_result`: same data,
   options and noise levels) and its likelihood (:mod:`etid.identify.likelihood`).
2. **Refine** the fit's values on the likelihood (the fit minimised a weighted cost; the
   likelihood weighs each signal by its noise level only), from the fit's values.
3. **Noise correction** at the refined optimum (:mod:`etid.identify.noise`) and the
   thresholds.
4. **Local analysis** (:mod:`etid.identify.local`).
5. **Profiles** (:mod:`etid.identify.profile`), in parallel over parameters (processes, or a
   Dask cluster), each saved as it finishes: a profile already computed for the same fit
   (content checksum) and options is reused.
6. Intervals and verdicts against the lowest χ² seen anywhere (a profile that finds a lower
   point than the refined optimum moves the reference, and says so in ``chi2_ref``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from etid._io import code_version
from etid._pool import default_jobs, one_thread_each, process_pool
from etid.errors import EtidError
from etid.fitting.problem import FitProblem, problem_from_result
from etid.fitting.result import FitResult
from etid.identify import local, noise
from etid.identify import profile as prof
from etid.identify.likelihood import Likelihood
from etid.identify.result import IdentifyOptions, IdentifyResult, PairRecord

MAX_RESTARTS = 2
"""Times the profiles restart from a lower point one of them found."""
LIKELIHOOD = (
    "Gaussian, per-signal noise level sigma (maximum likelihood: the residual RMS at the "
    "optimum), samples independent (corrected by the effective sample size); the measured "
    "signals only (pressure, flow, reel length: the reel speed is the length's derivative); "
    "offsets and flow gain profiled out in closed form; exact simulator at the "
    "identification's step (options.dt_exact_s; None: the fit's)"
)


def fit_checksum(fit: FitResult) -> str:
    """The fit's content checksum (as its file records it)."""
    return fit.to_dict()["content_sha256"]


def identify_path(fit_path: str | Path) -> Path:
    """``<fit>.identify.json`` beside the fit file."""
    p = Path(fit_path)
    return p.with_name(p.stem + ".identify.json")


def _profile_task(
    problem: FitProblem,
    name: str,
    optimum: dict[str, float],
    chi2_opt: float,
    thr: noise.Thresholds,
    se_z: float | None,
    popts: prof.ProfileOptions,
) -> prof.ProfileRecord:
    return prof.profile(problem, name, optimum, chi2_opt, thr, se_z, popts)


def set_sigma(lik: Likelihood, values: dict[str, float]) -> dict[str, float]:
    """Each fitted signal's noise level ← its residual RMS at ``values`` (the maximum
    likelihood estimate of one σ per signal), in the likelihood's problem."""
    old = lik.problem.sigma
    blocks = lik.blocks(values)
    new = {s: float(old[s] * np.sqrt(np.mean(r**2))) for s, r in blocks.items()}
    lik.problem.sigma.update({s: v for s, v in new.items() if v > 0})
    return dict(lik.problem.sigma)


def refine(
    lik: Likelihood, values: dict[str, float], options: IdentifyOptions
) -> tuple[dict[str, float], float, int]:
    """The likelihood's optimum near a fit: minimise with the fit's noise levels, re-estimate
    them (:func:`set_sigma`), minimise again, re-estimate once more (χ² = samples there)."""
    nfev = 0
    best = dict(values)
    for k in range(2):
        # local (per-variable steps), exploratory (a simplex of 2 % of each range), local
        for rounds, explore in ((options.refine_rounds, False), (1, True), (2, False)):
            m = (
                lik.explore(best, 3 * options.nm_maxfev)
                if explore
                else lik.minimise(best, rounds=rounds if k == 0 else 1, nm_maxfev=options.nm_maxfev)
            )
            nfev += m.nfev
            if m.chi2 <= lik.chi2(best):
                best = m.values
        set_sigma(lik, best)
    return best, lik.chi2(best), nfev


def profile_names(problem: FitProblem, options: IdentifyOptions) -> list[str]:
    """The parameters to profile: those asked for, else every free one (and the nuisance on
    request)."""
    if options.params:
        for n in options.params:
            if n not in problem.decision_names:
                raise EtidError(
                    f"--params {n!r}: expected a decision variable of the fit "
                    f"({', '.join(problem.decision_names)})"
                )
        return list(options.params)
    names = list(problem.free)
    if options.nuisance:
        names += list(problem.nuisance)
    return names


def pair_profile(
    problem: FitProblem,
    names: tuple[str, str],
    best: dict[str, float],
    rec_x: prof.ProfileRecord,
    rec_y: prof.ProfileRecord,
    options: IdentifyOptions,
    correlation: float,
) -> PairRecord:
    """χ² on a grid of two parameters (spanning their profiles' corrected simultaneous
    intervals, or the explored range where open), the others re-optimised, each point
    warm-started from its neighbour along the row."""
    t0 = time.perf_counter()
    lik = Likelihood(problem, held=names)

    def span(rec: prof.ProfileRecord) -> np.ndarray:
        lo, hi = rec.ci.get("simultaneous", [None, None])
        lo = rec.values[0] if lo is None else lo
        hi = rec.values[-1] if hi is None else hi
        return np.linspace(lo, hi, options.pair_points)

    xs, ys = span(rec_x), span(rec_y)
    grid = np.zeros((len(ys), len(xs)))
    start_row = dict(best)
    for j, yv in enumerate(ys):
        start = dict(start_row)
        for i, xv in enumerate(xs):
            start[names[0]], start[names[1]] = float(xv), float(yv)
            m = lik.minimise(start, options.rounds, options.trf_nfev, options.nm_maxfev // 2)
            grid[j, i] = m.chi2
            start = dict(m.values)
            if i == 0:
                start_row = dict(m.values)
    return PairRecord(
        list(names), xs.tolist(), ys.tolist(), grid.tolist(), correlation, time.perf_counter() - t0
    )


def identify(
    fit: FitResult,
    trial: Any,
    options: IdentifyOptions | None = None,
    *,
    fit_file: str | Path | None = None,
    **kw: Any,
) -> IdentifyResult:
    """Identify one saved fit on its trial (see the module docstring): the problem it solved,
    started from its values, keyed by its checksum. Keywords: those of
    :func:`identify_problem`."""
    problem = problem_from_result(fit, trial)
    return identify_problem(
        problem, fit.values, options, key=fit_checksum(fit), fit_file=fit_file, **kw
    )


def likelihood_problem(problem: FitProblem, options: IdentifyOptions) -> FitProblem:
    """The problem whose likelihood is profiled: the fit's, on the measured signals only
    (:meth:`~etid.fitting.problem.FitProblem.measured_only`: the reel speed is the length's
    derivative, counting it again would narrow every interval that timing sets), at the
    identification's simulator step. A copy: the fit's problem is left as it was, but for its
    noise levels (shared, re-estimated by the identification)."""
    p = problem.measured_only()
    if options.dt_exact_s is not None:  # a finer exact simulator than the fit's
        p.options = replace(p.options, dt_exact_s=float(options.dt_exact_s))
    return p


def identify_problem(
    problem: FitProblem,
    start: dict[str, float],
    options: IdentifyOptions | None = None,
    *,
    key: str,
    fit_file: str | Path | None = None,
    out: str | Path | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    say: Callable[[str], None] | None = None,
) -> IdentifyResult:
    """Identify a problem from start values (a fit's; the module docstring's steps). ``key``
    names what was started from (a fit's checksum); ``out``: the result file, written after
    every profile, and read first to reuse what it holds for the same key and options."""
    t_all = time.perf_counter()
    c_all = time.process_time()
    options = options or IdentifyOptions()
    say = say or (lambda _m: None)
    problem = likelihood_problem(problem, options)
    lik = Likelihood(problem)
    checksum = key
    digest = options.profile_digest()
    previous = _previous(out, checksum, digest)

    fit_values = dict(start)
    chi2_fit = lik.chi2(fit_values)
    if previous is not None:
        optimum, chi2_opt, nfev = dict(previous.optimum), previous.chi2_opt, previous.refine_nfev
        say(f"reusing the refined optimum of {out} (χ² {chi2_opt:.6g})")
    else:
        t0 = time.perf_counter()
        optimum, chi2_opt, nfev = refine(lik, fit_values, options)
        say(
            f"refined the fit on the likelihood (noise levels re-estimated): χ² at the fit "
            f"{chi2_fit:.6g} (fit's σ) → {chi2_opt:.6g} ({nfev} evaluations, "
            f"{time.perf_counter() - t0:.1f} s)"
        )
    if previous is not None:
        problem.sigma.update(previous.sigma)
    nc = noise.correction(lik.blocks(optimum))
    thr = noise.Thresholds(len(problem.decision_names), nc.tau_pooled)
    say(
        "noise correction: τ = "
        + ", ".join(f"{s} {t:.1f}" for s, t in nc.tau.items())
        + f"; pooled τ̄ = {nc.tau_pooled:.1f} → Δχ² thresholds {thr.pointwise:.1f} (pointwise), "
        f"{thr.simultaneous:.1f} (simultaneous)"
    )
    loc = local.local_analysis(problem, optimum, nc.tau_pooled)
    if options.smooth_check:
        _check_smooth(problem, optimum, loc, say)

    result = IdentifyResult(
        trial_id=problem.trial.id,
        fit_file=str(fit_file) if fit_file else None,
        fit_sha256=checksum,
        data_sha256=problem.trial.sha256,
        options=options.to_dict(),
        profile_digest=digest,
        likelihood=LIKELIHOOD,
        signals=list(lik.signals),
        sigma={s: float(problem.sigma[s]) for s in lik.signals},
        n_data=int(lik.n * len(lik.signals)),
        estimated=list(problem.decision_names),
        bounds={n: [float(b) for b in problem.bounds(n)] for n in problem.decision_names},
        fit_values=fit_values,
        chi2_fit=float(chi2_fit),
        optimum=dict(optimum),
        chi2_opt=float(chi2_opt),
        chi2_ref=float(chi2_opt),
        best=dict(optimum),
        noise=nc.to_dict(),
        thresholds=thr.to_dict(),
        local=loc,
        profiles={},
        refine_nfev=int(nfev),
        chi2_fit_ml=float(lik.chi2(fit_values)),
        version=code_version(),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    names = profile_names(problem, options)
    if previous is not None:
        result.profiles = {n: r for n, r in previous.profiles.items()}
        if previous.pair is not None:
            result.pair = previous.pair
    popts = options.profile_options()
    for attempt in range(MAX_RESTARTS + 1):
        todo = [n for n in names if n not in result.profiles]
        if len(todo) < len(names):
            say(f"reusing {len(names) - len(todo)} profiles of {out}")
        tasks = [
            (problem, n, result.optimum, result.chi2_opt, thr, loc.se_z.get(n), popts) for n in todo
        ]
        _run_profiles(tasks, result, thr, out, jobs, scheduler, progress, len(names))
        gain = result.chi2_opt - result.chi2_ref
        if gain <= restart_tolerance(thr) or attempt == MAX_RESTARTS:
            break
        # a profile found a clearly lower point: the optimum moves there, the profiles restart
        m = lik.minimise(result.best, rounds=2, nm_maxfev=3 * options.nm_maxfev)
        say(
            f"a profile found χ² {result.chi2_ref:.6g} < the optimum's {result.chi2_opt:.6g}: "
            f"restarting the profiles from there (refined to {m.chi2:.6g})"
        )
        if m.chi2 <= result.chi2_ref:
            result.optimum, result.chi2_opt = dict(m.values), float(m.chi2)
        else:
            result.optimum, result.chi2_opt = dict(result.best), float(result.chi2_ref)
        result.restarts += 1
        result.profiles = {}
        nc = noise.correction(lik.blocks(result.optimum))
        thr = noise.Thresholds(len(problem.decision_names), nc.tau_pooled)
        loc = local.local_analysis(problem, result.optimum, nc.tau_pooled)
        if options.smooth_check:
            _check_smooth(problem, result.optimum, loc, say)
        result.noise, result.thresholds, result.local = nc.to_dict(), thr.to_dict(), loc
        result.chi2_ref, result.best = result.chi2_opt, dict(result.optimum)
    result.profiles = {n: result.profiles[n] for n in names if n in result.profiles} | {
        n: r for n, r in result.profiles.items() if n not in names
    }
    _finalise(result, thr)
    if options.pair and result.pair is None:
        free = [n for n in problem.free if n in result.profiles]
        if len(free) >= 2:
            a, b, r = loc.most_correlated_pair(free)
            say(f"two-parameter profile of {a} and {b} (local correlation {r:+.2f})")
            result.pair = pair_profile(
                problem, (a, b), result.best, result.profiles[a], result.profiles[b], options, r
            )
    result.wall_time_s = float(
        (previous.wall_time_s if previous is not None else 0.0) + time.perf_counter() - t_all
    )
    in_workers = n_workers_used(jobs, scheduler, len(names))
    result.cpu_time_s = float(
        (previous.cpu_time_s if previous is not None else 0.0)
        + (time.process_time() - c_all)
        + (sum(r.cpu_time_s for r in result.profiles.values()) if in_workers else 0.0)
    )
    if out is not None:
        result.save(out)
    return result


def _check_smooth(
    problem: FitProblem, values: dict[str, float], loc: local.LocalRecord, say: Callable
) -> None:
    """Fill ``loc.smooth`` (:func:`etid.identify.local.smooth_check`), or say why not."""
    try:
        loc.smooth = local.smooth_check(problem, values)
    except (RuntimeError, ValueError) as exc:  # CasADi failed on this model
        say(f"smooth-model check skipped: {' '.join(str(exc).split())[:200]}")
        return
    worst = min(loc.smooth.cosine.items(), key=lambda kv: kv[1])
    say(
        f"sensitivities: exact simulator vs smooth model (CasADi, smoothing "
        f"{loc.smooth.smoothing:g}): lowest cosine {worst[1]:.3f} ({worst[0]})"
    )


def n_workers_used(jobs: int | None, scheduler: str | None, n: int) -> bool:
    """Whether profiles run in other processes (their CPU time is then added)."""
    return bool(scheduler) or default_jobs(n, jobs) > 1


def restart_tolerance(thr: noise.Thresholds) -> float:
    """A profile point this much below the optimum moves it (half the corrected pointwise
    threshold, at least the naive one); smaller gains only move the reference minimum."""
    return max(0.5 * thr.pointwise, thr.pointwise_naive)


def _run_profiles(
    tasks: list[tuple],
    result: IdentifyResult,
    thr: noise.Thresholds,
    out: str | Path | None,
    jobs: int | None,
    scheduler: str | None,
    progress: bool,
    total: int,
) -> None:
    """Run profile tasks (processes, Dask, or in-process for one job), saving each result."""

    def finished(rec: prof.ProfileRecord) -> None:
        result.profiles[rec.name] = rec
        _finalise(result, thr)
        if out is not None:
            result.save(out)

    with tqdm(
        total=total,
        initial=total - len(tasks),
        desc=f"identify {result.trial_id}",
        unit="profile",
        disable=not progress,
    ) as bar:
        n_jobs = default_jobs(len(tasks), jobs)
        if scheduler and tasks:
            from dask.distributed import Client
            from dask.distributed import as_completed as dask_completed

            with Client(scheduler) as client:
                futures = [client.submit(_profile_task, *t, pure=False) for t in tasks]
                for fut in dask_completed(futures):
                    finished(fut.result())
                    bar.update()
        elif n_jobs > 1:
            with process_pool(n_jobs, one_thread_each) as pool:
                futures = [pool.submit(_profile_task, *t) for t in tasks]
                for fut in as_completed(futures):
                    finished(fut.result())
                    bar.update()
        else:
            for t in tasks:
                finished(_profile_task(*t))
                bar.update()


def _finalise(result: IdentifyResult, thr: noise.Thresholds) -> None:
    """Reference minimum over the optimum and every profile point; intervals and verdicts."""
    best_c, best_v = result.chi2_opt, dict(result.optimum)
    for rec in result.profiles.values():
        i = int(np.argmin(rec.chi2))
        if rec.chi2[i] < best_c:
            best_c = float(rec.chi2[i])
            best_v = {rec.name: rec.values[i], **{k: v[i] for k, v in rec.paths.items()}}
    result.chi2_ref, result.best = best_c, best_v
    for rec in result.profiles.values():
        prof.analyse(rec, thr, best_c, restart_tolerance(thr))
        lo, hi = rec.ci.get("pointwise", [None, None])
        lo = rec.bounds[0] if lo is None else lo
        hi = rec.bounds[1] if hi is None else hi
        v = best_v.get(rec.name, rec.value_opt)
        rec.missed_best = not (lo - 1e-9 * abs(lo) <= v <= hi + 1e-9 * abs(hi))


def _previous(out: str | Path | None, checksum: str, digest: str) -> IdentifyResult | None:
    """A saved identification of the same fit with the same profile options, else None."""
    if out is None or not Path(out).is_file():
        return None
    try:
        prev = IdentifyResult.load(out)
    except EtidError:
        return None
    if prev.fit_sha256 != checksum or prev.profile_digest != digest:
        return None
    if prev.likelihood != LIKELIHOOD:  # written by an etid with another likelihood
        return None
    return prev


def summary(result: IdentifyResult) -> str:
    """A text report: the noise correction, the verdicts in words, the local directions."""
    nc = result.noise
    thr = result.thresholds
    lines = [
        f"[[etid identify: {result.trial_id}]]",
        f"  likelihood  {result.likelihood}",
        f"  χ²          fit {result.chi2_fit_ml:.6g} → refined {result.chi2_opt:.6g}; lowest "
        f"seen {result.chi2_ref:.6g} ({result.n_data} samples, {len(result.estimated)} "
        "variables; noise levels re-estimated)",
        "  noise       "
        + ", ".join(
            f"{s}: τ {nc['tau'][s]:.1f} (N_eff {nc['n_effective'][s]:.0f})" for s in nc["tau"]
        )
        + f"; pooled τ̄ {nc['tau_pooled']:.1f}",
        f"  thresholds  Δχ² pointwise {thr['pointwise_naive']:.2f} naive / "
        f"{thr['pointwise']:.1f} corrected; simultaneous (k={thr['k']}) "
        f"{thr['simultaneous_naive']:.1f} / {thr['simultaneous']:.1f}",
        f"  wall time   {result.wall_time_s:.0f} s",
        "[[parameters]]",
    ]
    for row in result.parameters():
        lo, hi = row["ci95"]
        nlo, nhi = row["ci95_naive"]

        def f(v: float | None) -> str:
            return "open" if v is None else f"{v:.4g}"

        lines.append(
            f"  {row['name']:16s} {row['value']:<11.5g} {row['unit']:8s} 95% [{f(lo)}, {f(hi)}]"
            f" (naive [{f(nlo)}, {f(nhi)}])  {row['verdict']}{'  JAGGED' if row['jagged'] else ''}"
        )
    lines.append("[[in words]]")
    lines += [f"  {row['words']}" for row in result.parameters()]
    if result.local is not None:
        lines.append("[[local directions]] (range units: 1 = a whole bound range)")
        lines += [f"  sloppiest: {d.text}" for d in result.local.sloppy]
        lines += [f"  stiffest:  {d.text}" for d in result.local.stiff]
    return "\n".join(lines)


def trade_offs(result: IdentifyResult, n: int = 3) -> dict[str, list[tuple[str, float]]]:
    """Per profile, the others that move most along it: (name, change over the corrected
    pointwise interval in fractions of their bound range), largest first."""
    out: dict[str, list[tuple[str, float]]] = {}
    for name, rec in result.profiles.items():
        x = np.asarray(rec.values)
        lo, hi = rec.ci.get("pointwise", [None, None])
        lo = x[0] if lo is None else lo
        hi = x[-1] if hi is None else hi
        inside = (x >= lo - 1e-12) & (x <= hi + 1e-12)
        if inside.sum() < 3:
            inside[:] = True
        moves = []
        for other, path in rec.paths.items():
            if not _informative(result, other):
                continue  # a parameter without effect wanders along any profile
            b = result.bounds.get(other, [np.nan, np.nan])
            span = float(b[1] - b[0])
            p = np.asarray(path)[inside]
            if len(p) >= 2 and np.isfinite(span) and span > 0:
                moves.append((other, float((p.max() - p.min()) / span)))
        moves.sort(key=lambda t: -t[1])
        out[name] = moves[:n]
    return out


def _informative(result: IdentifyResult, name: str) -> bool:
    """Whether a variable has any effect: not flat along its own profile, and a finite local
    standard error."""
    rec = result.profiles.get(name)
    if rec is not None and rec.verdict == prof.STRUCTURAL:
        return False
    if result.local is not None and name in result.local.stderr:
        return bool(np.isfinite(result.local.stderr[name]))
    return True


def identify_many(
    items: Sequence[tuple[FitResult, Any, Path]],
    options: IdentifyOptions,
    **kw: Any,
) -> list[IdentifyResult]:
    """Identify several fits one after the other (each parallel over its parameters)."""
    return [identify(f, t, options, fit_file=p, out=identify_path(p), **kw) for f, t, p in items]
