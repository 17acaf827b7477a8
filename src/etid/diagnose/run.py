"""``diagnose``: one trial from the baseline to a verdict.

1. Fit the baseline (:func:`etid.diagnose.spec.baseline_spec`) globally on the fitted samples
   (all but the last ``held_out_fraction`` of the window), and decompose its residuals.
2. Refit every applicable candidate effect from it — differential evolution seeded with the
   current optimum and the effect's starts, then least squares — in parallel processes;
   score, rank and select the best significant one (:mod:`etid.diagnose.selection`); repeat
   from the extended model until nothing significant is left.
3. The verdict: the first selected effect when it explains the gap, ``unexplained`` when a
   structured residual remains that no candidate explains, ``none`` when the baseline already
   fits to the noise; intervals of the selected effects' parameters from the exact
   simulator's Jacobian with the residual-correlation correction; the shrink per signal and
   phase on fitted and held-out data; a sparse-regression hint when something is unexplained.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import nullcontext
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from etid._io import code_version
from etid._pool import default_jobs, one_thread_each, process_pool
from etid.constants import DEMO_TRIAL, KIND_EVERSION, PA_PER_PSI
from etid.data import Trial, find_bursts, threshold_estimates
from etid.diagnose.effects import LIBRARY
from etid.diagnose.effects.base import BurstReadings
from etid.diagnose.evaluate import SIGNALS, Evaluator
from etid.diagnose.likelihood import rmse
from etid.diagnose.nested import at_current, nested_refit
from etid.diagnose.refit import Fit, global_fit, jacobian, local_fit
from etid.diagnose.residuals import UNITS, Decomposition, decompose
from etid.diagnose.result import DiagnoseResult
from etid.diagnose.selection import (
    EXPLAINS,
    Score,
    applicable,
    explaining_signals,
    mark_significant,
    probe_values,
    rank,
    score,
    signatures,
)
from etid.diagnose.sparse import sparse_hint
from etid.diagnose.spec import ModelSpec, baseline_spec
from etid.errors import EtidError
from etid.fitting.covariance import covariance
from etid.fitting.options import FitOptions
from etid.fitting.problem import FitProblem, make_problem
from etid.model.registry import REGISTRY

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Settings:
    """How hard a diagnosis works (saved with the result)."""

    t_end_s: float = 8.0
    held_out_fraction: float = 0.25
    seed: int = 0
    jobs: int | None = None
    baseline_screen: int = 384
    baseline_local: int = 6
    baseline_seed_local: int = 6
    candidate_screen: int = 128
    candidate_local: int = 3
    max_rounds: int = 3
    n_global: int = 2
    """Leading candidates of each round refitted globally (the multi-start search of
    :func:`etid.diagnose.refit.global_fit`), besides those searched from the data."""
    progress_bar: bool = False
    """A bar of the candidate refits on stderr."""
    transfer: bool = True
    """Score the leading candidates on a held-out trial of the same tube (real trials)."""

    @classmethod
    def fast(cls, **kw: Any) -> Settings:
        """A quick look (``ETID_FAST``, the tests): smaller searches, two rounds."""
        base = dict(
            baseline_screen=128,
            baseline_local=3,
            baseline_seed_local=3,
            n_global=1,
            candidate_screen=48,
            candidate_local=2,
            max_rounds=2,
        )
        base.update(kw)
        return cls(**base)


def _quiet(_: str) -> None:
    return None


# ---- problem, masks and floors ---------------------------------------------------------------
def problem_for(trial: Trial, settings: Settings) -> FitProblem:
    if trial.info.kind != KIND_EVERSION and trial.id != DEMO_TRIAL and trial.info.kind:
        if trial.info.kind == "fixed-volume":
            raise EtidError(
                f"trial {trial.id} is a fixed-volume fill: there is no eversion to diagnose "
                "(its source is fitted by `etid report fills`)"
            )
    return make_problem(trial, FitOptions(compartments=1, bounds="wide", t_end_s=settings.t_end_s))


REDO_GAIN = 10.0
"""Improvement of the current model (−2 ln L) that makes a round start again from it."""
HELD_OUT_SEGMENTS = (2, 5)
N_SEGMENTS = 8


def fit_mask(t: np.ndarray, held_out_fraction: float = 0.25) -> np.ndarray:
    """Fitted samples: all but held-out time segments — of ``N_SEGMENTS`` equal segments of
    the window, segments 3 and 6 (a quarter of it; not the start, whose valve opening
    everything depends on, and not the end, whose end stop fixes Lmax)."""
    if held_out_fraction <= 0:
        return np.ones(len(t), bool)
    seg = np.minimum(((t - t[0]) / (t[-1] - t[0]) * N_SEGMENTS).astype(int), N_SEGMENTS - 1)
    return ~np.isin(seg, HELD_OUT_SEGMENTS)


FLOOR_FRACTION = 0.2
"""Noise floor of the likelihood as a fraction of the data's point-to-point noise: only a
guard against ln 0 (the point-to-point estimate overstates quantised signals such as the
logged flow, and a higher floor would let a fit ignore a signal below it)."""


def noise(problem: FitProblem) -> dict[str, float]:
    """The data's own point-to-point noise per signal (no range floor)."""
    return problem.data_noise()


def floors(problem: FitProblem) -> dict[str, float]:
    """The likelihood's noise floors (``FLOOR_FRACTION`` of :func:`noise`)."""
    return {s: FLOOR_FRACTION * v for s, v in noise(problem).items()}


def data_starts(problem: FitProblem) -> list[dict[str, float]]:
    """Starts from the data (the seed's manual procedure, §5): thresholds from the bursts;
    Psource from the supply setting when recorded and from the highest pressure; the rest
    over their plausible decades."""
    P_atm = problem.base["Patm"]
    th = burst_thresholds(problem)
    supply = problem.trial.info.supply_psi
    P_max = P_atm + float(np.max(problem.y["pressure"]))
    sources = {P_max + 2000.0, P_max + 10_000.0}
    if supply:
        sources.add(P_atm + PA_PER_PSI * supply)
    L_end = float(np.max(problem.y["length"]))
    out = []
    for Ps in sorted(sources):
        for Rs in (6e7, 1.2e8, 2e8):
            for Kd in (0.5, 2.0, 6.0):
                for tau, shift in ((2e-3, 0.0), (8e-3, 800.0)):
                    out.append(
                        {
                            "Psource": Ps,
                            "Rsource": Rs,
                            "Kdrag": Kd,
                            "PBA_static": th["PBA_static"] - shift,
                            "PHalt_dyn": th["PHalt_dyn"] + shift,
                            "Tau_coulomb": tau,
                            "Lmax": L_end + 0.05,
                            "t_start": -0.15,
                        }
                    )
    return out


def burst_readings(problem: FitProblem) -> BurstReadings:
    """The pressure peak before each burst's onset and the valley during each ended burst
    [Pa gauge], with the measured length there [m] (the seed's manual procedure, §5)."""
    P_atm = problem.base["Patm"]
    data = problem.trial.window(problem.options.t_end_s).data
    b = find_bursts(data)
    t, P, L = problem.t, problem.y["pressure"], problem.y["length"]
    L_on, peaks, L_end, valleys = [], [], [], []
    ends = list(b.ends) + [t[-1]] * (len(b.onsets) - len(b.ends))
    for on, end in zip(b.onsets, ends, strict=True):
        before = (t >= on - 0.3) & (t <= on + 0.05)
        during = (t >= on) & (t <= end + 0.1)
        if before.any():
            L_on.append(float(np.interp(on, t, L)))
            peaks.append(float(P[before].max()))
        if during.any() and end < t[-1]:
            L_end.append(float(np.interp(end, t, L)))
            valleys.append(float(P[during].min()))
    return BurstReadings(
        np.array(L_on), np.array(peaks), np.array(L_end), np.array(valleys), float(P_atm)
    )


def burst_thresholds(problem: FitProblem) -> dict[str, float]:
    """Break-away and stop thresholds [Pa abs] read off the bursts: the mean pressure peak
    before each onset and the mean valley of each burst (:func:`burst_readings`); the data's
    own threshold estimates otherwise."""
    P_atm = problem.base["Patm"]
    b = burst_readings(problem)
    peaks, valleys = list(b.P_peak_gauge_Pa), list(b.P_valley_gauge_Pa)
    th = (
        {}
        if peaks and valleys
        else threshold_estimates(problem.trial.window(problem.options.t_end_s).data, P_atm)
    )
    pba = P_atm + float(np.mean(peaks)) if peaks else th.get("PBA_static", P_atm + 11_000.0)
    phalt = P_atm + float(np.mean(valleys)) if valleys else th.get("PHalt_dyn", pba - 4000.0)
    return {"PBA_static": pba, "PHalt_dyn": min(phalt, pba - 500.0)}


# ---- refits (in worker processes) ---------------------------------------------------------------
def _seeds(spec: ModelSpec, current: Mapping[str, float], base: Mapping[str, float]) -> list:
    """Start values for a refit: the current optimum with each of the new parameters' starts
    (an effect's own start rule first, e.g. force thresholds from the pressure ones)."""
    derived: dict[str, float] = {}
    for eid in spec.effects:
        rule = LIBRARY[eid].start
        if rule is not None:
            derived.update(rule(current, base))
    new = [n for n in spec.free if n not in current and n in spec.starts]
    seeds = []
    combos = max((len(spec.starts[n]) for n in new), default=1)
    for i in range(max(combos, 1)):
        v = {**dict(current), **{k: x for k, x in derived.items() if k not in current}}
        for n in new:
            st = spec.starts[n]
            if st:
                v[n] = st[min(i, len(st) - 1)]
            elif n not in v:
                v[n] = base.get(n, REGISTRY[n].default)
        seeds.append(v)
    return seeds


LOCAL_SEEDS = 4
"""A multi-start refit also descends from this many of its first starts (the candidate's
nested optimum and its typical starts; further ones, e.g. the data starts, are screened)."""


def refit(
    problem: FitProblem,
    spec: ModelSpec,
    mask: np.ndarray,
    floor: Mapping[str, float],
    seeds: Sequence[Mapping[str, float]],
    seed: int,
    n_screen: int,
    n_local: int,
) -> Fit:
    """Global (multi-start) then local refit of ``spec`` from ``seeds``; local only when
    ``n_screen`` is 0."""
    ev = Evaluator(problem, spec, mask)
    full = [{**_defaults(ev), **s} for s in seeds]
    if n_screen > 0 and len(ev.names):
        best = global_fit(ev, floor, full, seed, n_screen, n_local, jitter=0.3)
        local = local_fit(ev, floor, [ev.z_of(s) for s in full[:LOCAL_SEEDS]])
        return best if best.m2ll <= local.m2ll else local
    return local_fit(ev, floor, [ev.z_of(s) for s in full])


def _defaults(ev: Evaluator) -> dict[str, float]:
    out = {}
    for n in ev.names:
        lo, hi = ev.spec.bound(n)
        if n in ev.problem.base:
            v = float(ev.problem.base[n])
        else:
            v = float(REGISTRY[n].default)
        out[n] = float(np.clip(v, lo, hi))
    return out


def _refit_job(args: tuple) -> tuple[str, dict[str, float], float, bool]:
    """One candidate's refit in a worker: (id, values, −2 ln L, reported at the current
    model). ``n_screen`` 0: the nested refit from the current optimum
    (:func:`etid.diagnose.nested.nested_refit`); else a multi-start search seeded with
    ``seeds`` (the leading candidates)."""
    (
        trial,
        settings,
        spec,
        cur_spec,
        cur_values,
        mask,
        floor,
        eid,
        base_values,
        seed,
        n_screen,
        seeds,
    ) = args
    problem = problem_for(trial, settings)
    current = fit_at(problem, cur_spec, mask, floor, cur_values)
    if n_screen == 0:
        ev = Evaluator(problem, spec, mask)
        typical = [{**_defaults(ev), **s} for s in _seeds(spec, current.values, base_values)]
        fit = nested_refit(problem, spec, LIBRARY[eid], mask, floor, current, base_values, typical)
    else:
        fit = refit(problem, spec, mask, floor, seeds, seed, n_screen, settings.candidate_local)
    return eid, fit.values, fit.m2ll, fit.nfev == 0 and fit.m2ll == current.m2ll


def _refit_all(
    jobs: list[tuple], settings: Settings, pool: ProcessPoolExecutor | None
) -> dict[str, tuple[dict[str, float], bool]]:
    """Run refit jobs (in the pool when there is one), with a progress bar on stderr."""
    out: dict[str, tuple[dict[str, float], bool]] = {}
    with tqdm(
        total=len(jobs),
        desc="candidates",
        unit="fit",
        file=sys.stderr,
        disable=not settings.progress_bar,
        leave=False,
    ) as bar:
        if pool is None:
            for job in jobs:
                eid, values, _, at_cur = _refit_job(job)
                out[eid] = (values, at_cur)
                bar.update()
        else:
            for fut in as_completed([pool.submit(_refit_job, j) for j in jobs]):
                eid, values, _, at_cur = fut.result()
                out[eid] = (values, at_cur)
                bar.update()
    return out


def fit_at(problem: FitProblem, spec: ModelSpec, mask: np.ndarray, floor, values) -> Fit:
    """A Fit object at given values (no optimisation)."""
    ev = Evaluator(problem, spec, mask)
    full = {**_defaults(ev), **values}
    z = ev.z_of(full)
    given = {k: v for k, v in values.items() if k in spec.profiled}
    pred = ev.predict_values([{**ev.values(z), **given}])
    from etid.diagnose.likelihood import mean_squares, minus_two_log_l

    ms = mean_squares(ev.residuals(pred), mask)
    m2ll = minus_two_log_l(ms, {s: float(mask.sum()) for s in SIGNALS}, floor)
    return Fit(
        ev, z, {**ev.values(z), **{k: pred.nuisance[0][k] for k in spec.profiled}}, m2ll, pred, 0
    )


# ---- intervals ---------------------------------------------------------------------------------
def intervals(
    problem: FitProblem, fit: Fit, names: Sequence[str], floor: Mapping[str, float]
) -> dict[str, list[float]]:
    """95 % intervals of ``names`` from the exact simulator's central-difference Jacobian with
    the AR(1) correction (:func:`etid.fitting.covariance.covariance`), every free parameter
    explicit (none profiled)."""
    ev = Evaluator(problem, fit.evaluator.spec, fit.evaluator.fit_mask, explicit=True)
    z = ev.z_of(fit.values)
    from etid.diagnose.likelihood import mean_squares

    ms = mean_squares(fit.residuals, ev.fit_mask)
    sig = {s: float(np.sqrt(max(ms[s], floor[s] ** 2))) for s in SIGNALS}
    r, J = jacobian(ev, z, sig)
    n = int(ev.fit_mask.sum())
    cov = covariance(J, r, ev.names, [n] * len(SIGNALS))
    out = {}
    for i, name in enumerate(ev.names):
        if name not in names:
            continue
        se = float(np.sqrt(max(cov.covariance[i, i], 0.0)))
        lo = max(z[i] - 1.96 * se, ev.z_lo[i])
        hi = min(z[i] + 1.96 * se, ev.z_hi[i])
        out[name] = [float(problem.from_z(name, lo)), float(problem.from_z(name, hi))]
    return out


# ---- the diagnosis -----------------------------------------------------------------------------
def _signal_rmse(fit: Fit, mask: np.ndarray) -> dict[str, float]:
    """RMSE per signal in kPa, L/min (as logged) and mm."""
    r = rmse(fit.residuals, mask)
    return {s: float(r[s] * UNITS[s][1]) for s in SIGNALS}


def _decompose(problem: FitProblem, fit: Fit, mask: np.ndarray) -> Decomposition:
    data = problem.trial.window(problem.options.t_end_s).data
    y = {s: problem.y[s] for s in SIGNALS}
    yhat = {s: fit.pred.y[s][0] for s in SIGNALS}
    return decompose(data, problem.t, y, yhat, fit.pred.modes[0], mask, noise(problem))


def diagnose(
    trial: Trial,
    settings: Settings | None = None,
    known: Mapping[str, float] | None = None,
    baseline_effects: Sequence[str] = (),
    sibling: Trial | None = None,
    progress: Progress = _quiet,
    candidates: Sequence[str] | None = None,
) -> DiagnoseResult:
    """Diagnose one trial (module docstring); ``sibling``: a held-out trial of the same tube;
    ``candidates``: restrict the library (default: every effect)."""
    t_all = time.perf_counter()
    settings = settings or Settings()
    known = dict(known or {})
    problem = problem_for(trial, settings)
    mask = fit_mask(problem.t, settings.held_out_fraction)
    floor = floors(problem)
    base_values = {n: float(problem.base[n]) for n in REGISTRY if REGISTRY[n].in_model}
    spec0 = baseline_spec(known, baseline_effects, base_values)

    progress(f"baseline ({spec0.describe()}): global fit of {len(spec0.decision)} parameters")
    ev0 = Evaluator(problem, spec0, mask)
    starts = data_starts(problem)  # the data's starts and bursts, for every round's searches
    readings = burst_readings(problem)
    seeds0 = [{**_defaults(ev0), **s} for s in starts]
    base_fit = global_fit(
        ev0,
        floor,
        seeds0,
        settings.seed,
        settings.baseline_screen,
        settings.baseline_local,
        n_seed_local=settings.baseline_seed_local,
    )
    base_dec = _decompose(problem, base_fit, mask)
    progress(
        "baseline: "
        + "; ".join(base_dec.words[s] for s in SIGNALS)
        + f" ({time.perf_counter() - t_all:.0f} s)"
    )

    library = [LIBRARY[e] for e in (candidates or LIBRARY)]
    current, spec = base_fit, spec0
    rounds: list[list[Score]] = []
    selected: list[dict[str, Any]] = []
    n_jobs = settings.jobs or default_jobs(2)
    workers = process_pool(n_jobs, one_thread_each) if n_jobs > 1 else nullcontext(None)
    sib_problem = (
        problem_for(sibling, settings) if sibling is not None and settings.transfer else None
    )
    with workers as pool:
        for rnd in range(settings.max_rounds):
            cands = [e for e in library if applicable(e, spec, known)]
            if not cands:
                break
            specs = {e.id: spec.with_effect(e, base_values) for e in cands}
            dec = base_dec if rnd == 0 else _decompose(problem, current, mask)
            structured = explaining_signals(dec.structure)
            sig = signatures(
                current,
                {e.id: (specs[e.id], probe_values(e, specs[e.id], current.values)) for e in cands},
                floor,
            )
            t0 = time.perf_counter()
            earlier: dict[str, Fit] = {}
            for attempt in range(2):
                fits, lead = _refit_round(
                    trial,
                    settings,
                    problem,
                    specs,
                    cands,
                    current,
                    spec,
                    base_values,
                    mask,
                    floor,
                    pool,
                    settings.seed + 101 * (rnd + 1) + 13 * attempt,
                    progress,
                    rnd,
                    readings,
                    starts,
                )
                # a candidate's refit from before the current model improved stands when it
                # is better: it fits the same extended model (from another basin)
                for eid, f in earlier.items():
                    if f.m2ll < fits[eid].m2ll:
                        fits[eid] = f
                earlier = dict(fits)
                # a refit that found a better optimum of the current model itself (its effect
                # off) improves the current model; the round is redone from it once
                improved = _improve_current(problem, spec, mask, floor, current, fits, lead)
                if improved is None:
                    break
                gain = current.m2ll - improved.m2ll
                progress(f"round {rnd + 1}: current model improved by {gain:.1f} (−2 ln L)")
                current = improved
                redo = gain > REDO_GAIN
                if rnd == 0:
                    base_fit = improved
                    base_dec = _decompose(problem, base_fit, mask)
                dec = _decompose(problem, current, mask)
                structured = explaining_signals(dec.structure)
                sig = signatures(
                    current,
                    {
                        e.id: (specs[e.id], probe_values(e, specs[e.id], current.values))
                        for e in cands
                    },
                    floor,
                )
                if not redo:
                    break
            scores = _scores(fits, current, floor, structured, sig)
            if sib_problem is not None:
                _transfer(sib_problem, scores, specs, fits, current, spec, floor)
            mark_significant(scores)
            ranked = rank(scores)
            rounds.append(ranked)
            best = ranked[0]
            progress(
                f"round {rnd + 1} ({time.perf_counter() - t0:.0f} s): best {best.effect} "
                f"ΔBIC {best.delta_bic:.1f}, p {best.p_value:.2g}, held-out {best.held_out:.1f}"
                + ("" if best.significant else " — not significant")
            )
            if not best.significant:
                break
            before = current
            current, spec = fits[best.effect], specs[best.effect]
            selected.append(
                {
                    "effect": best.effect,
                    "score": best,
                    "before": before,
                    "after": current,
                }
            )

    final_dec = _decompose(problem, current, mask)
    result = _result(
        trial,
        problem,
        settings,
        known,
        spec0,
        spec,
        base_fit,
        current,
        base_dec,
        final_dec,
        selected,
        rounds,
        mask,
        floor,
    )
    result.wall_time_s = time.perf_counter() - t_all
    progress(f"verdict {result.verdict} ({result.wall_time_s:.0f} s)")
    return result


def _refit_round(
    trial,
    settings,
    problem,
    specs,
    cands,
    current: Fit,
    cur_spec: ModelSpec,
    base_values,
    mask,
    floor,
    pool,
    seed: int,
    progress: Progress,
    rnd: int,
    readings: BurstReadings,
    base_starts: list[dict[str, float]],
) -> tuple[dict[str, Fit], list[Score]]:
    """Every candidate refitted by continuation from the current optimum (nested: never
    worse than it), then the leading ones by a multi-start search seeded with their optimum,
    and those that change the switching (:attr:`Effect.search_from_data`) by one seeded with
    the data's starts ``base_starts`` too, their own values read off ``readings`` (each kept
    when better)."""

    def job(eid: str, i: int, n_screen: int, seeds: list) -> tuple:
        return (
            trial,
            settings,
            specs[eid],
            cur_spec,
            current.values,
            mask,
            floor,
            eid,
            base_values,
            seed + i,
            n_screen,
            seeds,
        )

    jobs = [job(e.id, i, 0, []) for i, e in enumerate(cands)]
    progress(f"round {rnd + 1}: refitting {len(jobs)} candidates from the current optimum")
    fits = _fits_of(problem, specs, mask, floor, current, _refit_all(jobs, settings, pool))
    sig0 = dict.fromkeys(fits, 0.0)
    scores = _scores(fits, current, floor, list(SIGNALS), sig0)
    lead = sorted(scores, key=lambda x: -x.delta_bic)[: settings.n_global]
    # effects that change the switching: also searched from the data's starts
    from_data: dict[str, list[dict[str, float]]] = {}
    for sc in scores:
        e = LIBRARY[sc.effect]
        if not e.search_from_data:
            continue
        start = e.data_start(readings) if e.data_start is not None else {}
        if start is not None:
            from_data[sc.effect] = [{**s, **start} for s in base_starts]
    led = {sc.effect for sc in lead}
    lead += [sc for sc in scores if sc.effect in from_data and sc.effect not in led]
    gjobs = [
        job(
            sc.effect,
            500 + i,
            settings.candidate_screen,
            [
                fits[sc.effect].values,
                *_seeds(specs[sc.effect], current.values, base_values),
                *from_data.get(sc.effect, []),
            ],
        )
        for i, sc in enumerate(lead)
        if settings.candidate_screen > 0
    ]
    for eid, f in _fits_of(
        problem, specs, mask, floor, current, _refit_all(gjobs, settings, pool)
    ).items():
        if f.m2ll < fits[eid].m2ll:
            fits[eid] = f
    return fits, lead


def _fits_of(problem, specs, mask, floor, current: Fit, results: Mapping) -> dict[str, Fit]:
    """The workers' refits, evaluated here (those reported at the current model: its fit)."""
    out = {}
    for eid, (vals, at_cur) in results.items():
        if at_cur:
            out[eid] = at_current(current, specs[eid], problem, mask, vals)
        else:
            out[eid] = fit_at(problem, specs[eid], mask, floor, vals)
    return out


def _scores(fits, current: Fit, floor, structured, sig) -> list[Score]:
    return [
        score(eid, current, fits[eid], LIBRARY[eid].n_extra, floor, structured, sig[eid])
        for eid in fits
    ]


def _off_values(values: Mapping[str, float], eid: str) -> dict[str, float]:
    names = set(LIBRARY[eid].parameter_names)
    return {k: v for k, v in values.items() if k not in names}


def _improve_current(problem, spec, mask, floor, current: Fit, fits, lead) -> Fit | None:
    """The current model polished from the leading candidates' optima with their effect off,
    if that beats its own optimum."""
    ev = Evaluator(problem, spec, mask)
    starts = [
        ev.z_of({**current.values, **_off_values(fits[s.effect].values, s.effect)})
        for s in lead
        if set(LIBRARY[s.effect].parameter_names) or True
    ]
    best = local_fit(ev, floor, starts)
    return best if best.m2ll < current.m2ll - 1e-6 * abs(current.m2ll) else None


def _transfer(sib: FitProblem, scores, specs, fits, current: Fit, spec: ModelSpec, floor0) -> None:
    """Held-out trial: each leading candidate's physics on the sibling trial, with its
    per-trial values (start time, length zero, Psource, offsets and gain) refitted."""
    mask = np.ones(len(sib.t), bool)
    floor = floors(sib)
    lead = sorted(scores, key=lambda s: -s.delta_bic)[:4]
    ref = _transfer_fit(sib, spec, current.values, mask, floor)
    for s in lead:
        other = _transfer_fit(sib, specs[s.effect], fits[s.effect].values, mask, floor)
        from etid.diagnose.selection import likelihood_ratio

        s.held_out_trial = likelihood_ratio(ref, other, mask, floor)[0]


PER_TRIAL = ("Psource", "t_start")


def _transfer_fit(sib: FitProblem, spec: ModelSpec, values, mask, floor) -> Fit:
    free = tuple(n for n in spec.free if n in PER_TRIAL or n in spec.profiled)
    fixed = {**spec.fixed, **{k: v for k, v in values.items() if k not in free}}
    tspec = replace(spec, free=free, fixed=fixed)
    ev = Evaluator(sib, tspec, mask)
    start = {**_defaults(ev), **{k: v for k, v in values.items() if k in free}}
    return local_fit(ev, floor, [ev.z_of(start)], max_nfev=15)


def _phase_table(base_dec: Decomposition, final_dec: Decomposition) -> list[dict[str, Any]]:
    """RMSE per signal and phase, fitted and held out, before and after."""
    rows = []
    for s in SIGNALS:
        k = UNITS[s][1]
        for phase in sorted(set(base_dec.frame["phase"])):
            for part in ("fitted", "held out"):
                sel = (base_dec.frame["phase"] == phase) & (
                    base_dec.frame["fitted"] == (part == "fitted")
                )
                if not sel.any():
                    continue
                b = base_dec.frame.loc[sel, f"{s}_resid"].to_numpy()
                f = final_dec.frame.loc[sel, f"{s}_resid"].to_numpy()
                rb, rf = float(np.sqrt(np.mean(b**2))) * k, float(np.sqrt(np.mean(f**2))) * k
                rows.append(
                    {
                        "signal": s,
                        "phase": phase,
                        "samples": part,
                        "n": int(sel.sum()),
                        "baseline": rb,
                        "final": rf,
                        "shrink": rf / rb if rb > 0 else float("nan"),
                        "unit": UNITS[s][0],
                    }
                )
    return rows


def _result(
    trial,
    problem,
    settings,
    known,
    spec0,
    spec,
    base_fit,
    final,
    base_dec,
    final_dec,
    selected,
    rounds,
    mask,
    floor,
) -> DiagnoseResult:
    sel_out = []
    for item in selected:
        sc: Score = item["score"]
        names = list(LIBRARY[sc.effect].parameter_names)
        iv = intervals(problem, final, names, floor) if names else {}
        before, after = item["before"], item["after"]
        rb, ra = _signal_rmse(before, mask), _signal_rmse(after, mask)
        hb, ha = _signal_rmse(before, ~mask), _signal_rmse(after, ~mask)
        sel_out.append(
            {
                "effect": sc.effect,
                "parameters": {n: float(final.values[n]) for n in names if n in final.values},
                "interval": iv,
                "shrink": {s: ra[s] / rb[s] if rb[s] > 0 else float("nan") for s in SIGNALS},
                "shrink_held_out": {
                    s: ha[s] / hb[s] if hb[s] > 0 else float("nan") for s in SIGNALS
                },
                "score": sc.to_dict(),
            }
        )
    structured_left = final_dec.structured
    if sel_out:
        first = selected[0]["score"]
        verdict = first.effect if first.explains >= EXPLAINS else "unexplained"
    else:
        verdict = "unexplained" if base_dec.structured else "none"
    located_dec = final_dec if structured_left else None
    if verdict == "unexplained" and located_dec is None:
        located_dec = base_dec
    located = located_dec.located.to_dict() if located_dec and located_dec.located else None
    hint = None
    if structured_left or verdict == "unexplained":
        hint = sparse_hint(final_dec, final)
    ranking = [s.to_dict() for s in rounds[0]] if rounds else []
    return DiagnoseResult(
        trial_id=trial.id,
        data_sha256=trial.sha256,
        data_file=str(trial.path) if trial.path else None,
        verdict=verdict,
        selected=sel_out,
        located=located,
        located_words=(located_dec.located.words if located_dec and located_dec.located else ""),
        ranking=ranking,
        rounds=[[s.to_dict() for s in r] for r in rounds],
        rmse={
            "baseline": _signal_rmse(base_fit, mask),
            "final": _signal_rmse(final, mask),
            "held_out_baseline": _signal_rmse(base_fit, ~mask),
            "held_out_final": _signal_rmse(final, ~mask),
        },
        phases=_phase_table(base_dec, final_dec),
        words={"baseline": base_dec.words, "final": final_dec.words},
        structure={
            "baseline": {s: _struct(base_dec, s) for s in SIGNALS},
            "final": {s: _struct(final_dec, s) for s in SIGNALS},
        },
        hint=hint,
        baseline=spec0.to_dict(),
        final_model=spec.to_dict(),
        baseline_values=dict(base_fit.values),
        final_values=dict(final.values),
        known=dict(known),
        settings=asdict(settings),
        wall_time_s=0.0,
        frames={"baseline": base_dec.frame, "final": final_dec.frame},
        version=code_version(),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )


def _struct(dec: Decomposition, s: str) -> dict[str, float]:
    st = dec.structure[s]
    return {
        "p_value": float(st.p_value),
        "ratio": float(st.ratio),
        "structured": bool(st.structured),
        "runs_p": float(st.runs_p),
        "ljung_box_p": float(st.ljung_box_p),
        "rho1": float(st.rho1),
        "noise_ratio": float(st.noise_ratio),
    }
