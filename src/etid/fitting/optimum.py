"""The global search on the exact simulator, and its verdict on whether it reached the optimum.

The objective is the profiled likelihood J (:mod:`etid.fitting.objective`). One *run* of the
search, from its own random seed:

1. **Teacher-forced fit** (:mod:`etid.fitting.events`): the tip is switched at the switching
   times read off the reel, and the source, mechanics, start time and the switching times
   themselves are fitted by CMA-ES (the ``cma`` package) from a Latin hypercube of starts, the
   best few distinct ones continued (alternating with the switching times alone,
   :func:`etid.fitting.events.forced_refine`) before the runs' starts are chosen, in turn
   from each variant of the events (:func:`_by_variant`). The forced likelihood has no
   thresholds, so none of the free-running likelihood's narrow basins (one per sequence of
   bursts).
2. **Thresholds** from the forced run's drive pressure at its switching times, then searched
   alone by CMA-ES with the forced values held.
3. **Local search**, free-running: CMA-ES with small steps (the basin of the optimum is a few
   thousandths of the bounds wide in some directions), twice, at the fit's step.

The CMA-ES runs that continue a search (the continued forced starts, the local searches) stop
once they stall (:data:`etid.fitting.cmaes.STALL_J`: the best J improved by less than 0.01
over their last 2·(10 + 30n/λ) generations, 84 for 12 variables); the screens, the threshold
and end-stop searches and the free-running runs' coarse CMA-ES run have no such stop.

Steps 1–2 run at :data:`COARSE_DT_S` (twice the fit's step: J at the truth of the synthetic
trials changes by less than 0.6), but for the forced screen and the first CMA-ES run of each
continued forced start, at :data:`SCREEN_DT_S`; step 3 at the fit's step.

**Free-running runs**, besides: a Latin-hypercube screen of the free-running J, and CMA-ES from
its :data:`N_FREE_RUNS` best distinct points (at the coarse step, then the local search at the
fit's). On recordings the model cannot follow the data's switching as a forced run does: the
thresholds that reproduce the forced run's switching may lie in a worse basin than thresholds
that give up one burst's timing for the rest (tube3_t3: J −7.53 from the forced runs, −9.58 from
the screen). Where the data show no start of growth these are the only runs. The best point of
every run or proposal is finished by a last search of what a forced run does not see
(:data:`UNSEEN_WHEN_FORCED`, at the fit's step: a local search with small steps does not leave
the basin of a misplaced end stop; its end-stop start from :data:`FINAL_END_STOP_SEEDS` seeds)
and a last local search. Where the tip stops briefly (two compartments, housing split) the two
best runs are first refined by their own switching (:func:`own_switching_refine`), each
independently, so that the verdict's agreement is that of refined runs.

**Verdict** (:func:`verdict`): the optimum is taken as reached when at least two independent
runs end within :data:`AGREE_TOL` of the best J, and the fit then reports for each signal
its residual RMS against the data's own noise (:mod:`etid.fitting.noise`), naming the signals
that are not at the noise level.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy.stats import qmc

from etid._pool import Started, Tasks
from etid.fitting import events as ev
from etid.fitting.cmaes import cmaes, local_search
from etid.fitting.objective import BAD, THRESHOLDS, ExactObjective, Schedule, search_names
from etid.fitting.problem import FitProblem

AGREE_TOL = 0.25
"""Runs whose J is within this of the best agree (with the default weights, Σw ≈ 5: about
5 % of the RMS of every signal)."""
COARSE_DT_S = 5e-4
"""Step of the forced and threshold stages [s] (the fit's is 2.5e-4 s)."""
SCREEN_DT_S = 1e-3
"""Step of the forced screen's short runs [s], and of the first CMA-ES run of each continued
forced start (:func:`etid.fitting.events.forced_refine` with ``quick``): the screen's runs only
rank the starts, and their ends are scored again at :data:`COARSE_DT_S` (on tube1_t4 the twelve
ends rank the same at both steps, J within 0.02); a continued start is searched again at
:data:`COARSE_DT_S` after its first run (``benchmarks/probe_forced_starts.py``)."""

Progress = Callable[[str], None]


UNSEEN_WHEN_FORCED = (*THRESHOLDS, "Lmax")
"""What a forced run does not determine: the thresholds, and the end stop's length when the
forced run stops the tip before it (a last stop in the data may be either)."""
END_STOP_OVERSHOOT = 1.03
"""A tip held by the end stop comes to rest a few per cent beyond Lmax ((L/Lmax)¹⁷ force)."""
FORCED_AGREE_TOL = 0.05
"""Continued forced starts that end within this of the best forced J agree (a tenth of
:data:`AGREE_TOL`: the forced likelihood is smooth, so one basin ends at one J)."""
FINAL_END_STOP_SEEDS = 4
"""Seeds of the last search's end-stop start (:func:`unseen_search`): the basin of a tip held
by the end stop is narrow, and one CMA-ES run from Lmax where the tip ends finds it by chance
(recovery wide 27 at the reverted commit badd7bc: 3.20× the truth's RMSE, and from that fit's
point 3 of 6 seeds found the basin, an ad-hoc probe; with four seeds, 1.01× in
``benchmarks/results/recovery_wide_v14.md``)."""
N_FREE_RUNS = 2
"""Free-running runs from the screen of the free-running J (module docstring), besides the
forced ones."""
FREE_SIGMA = 0.1
"""Initial CMA-ES step of a free-running run, in unit coordinates."""
FREE_MIN_DIST = 0.15
"""Free-running runs start at least this far apart (unit coordinates, largest difference)."""


def unseen_search(
    problem: FitProblem,
    values: Mapping[str, float],
    maxfevals: int,
    seed: int,
    dt: float,
    *,
    end_stop_seeds: int = 1,
) -> tuple[float, dict[str, float]]:
    """The free parameters of :data:`UNSEEN_WHEN_FORCED` alone by CMA-ES on the free-running
    J, the rest held: from ``values``, and from Lmax where the data's tip ends up (the end
    stop's interpretation of a last stop), the latter with ``end_stop_seeds`` seeds; the best
    of them. Each CMA-ES run has ``maxfevals // 2`` simulations (all of them when Lmax is not
    free)."""
    names = [n for n in UNSEEN_WHEN_FORCED if n in problem.free]
    obj = ExactObjective(problem, values, names, dt=dt)
    if not names:
        return obj(np.zeros(0)), dict(values)
    starts = [dict(values)]
    if "Lmax" in names:
        L_end = float(problem.y["length"][-1] - values.get("L_offset", 0.0))
        starts += [{**values, "Lmax": L_end / END_STOP_OVERSHOOT}] * end_stop_seeds
    each = maxfevals // min(len(starts), 2)
    for k, v in enumerate(starts):
        cmaes(obj, obj.z_of(v), 0.02, each, seed + k)
    return obj.best[0], {**values, **obj.best[1]}


@dataclass
class RunResult:
    """One run of the search from one start."""

    J: float
    values: dict[str, float]
    start_J: float
    nfev: int
    wall_time_s: float
    stages: dict[str, float] = field(default_factory=dict)
    """J after each stage (screen, forced, thresholds or coarse, local; own where the run
    was refined by its own switching, :func:`_refine_best_runs`)."""


@dataclass
class SearchResult:
    J: float
    values: dict[str, float]
    runs: list[RunResult]
    n_agree: int
    events: int
    nfev: int
    wall_time_s: float

    @property
    def reached(self) -> bool:
        return self.n_agree >= 2


DEFAULT_BUDGET = {
    "screen_starts": 12,
    "refined_starts": 4,
    "min_refined": 3,
    "screen_fevals": 800,
    "forced_fevals": 5000,
    "unseen_fevals": 800,
    "local_fevals": 3000,
    "final_fevals": 3000,
    "free_screen": 4000,
    "free_fevals": 3000,
    "own_rounds": 4,
    "own_forced_fevals": 3000,
}
"""Exact-simulator runs per stage (see :func:`search`)."""


@dataclass
class _Start:
    """A run's start: a point of the (forced or free-running) objective of its kind."""

    J: float
    u: np.ndarray
    obj: ExactObjective
    events: ev.Events | None
    refined: bool = False
    """Whether the forced fit was already continued from it (:func:`ev.forced_refine`)."""


def _variant_starts(
    problem: FitProblem,
    start: Mapping[str, float],
    events: ev.Events,
    budget: Mapping[str, int],
    seed: int,
) -> tuple[list[tuple[float, np.ndarray]], list[tuple[float, np.ndarray]], int]:
    """The starts of one variant of the events (a task of :func:`_starts`): short forced runs
    from a Latin hypercube at :data:`SCREEN_DT_S`, their ends scored at :data:`COARSE_DT_S`,
    best first; the best distinct ones continued, at least ``budget["min_refined"]`` of them,
    until two agree; (screened, continued, simulations)."""
    obj = ev.forced_objective(problem, start, events, COARSE_DT_S)
    quick = ev.forced_objective(problem, start, events, SCREEN_DT_S)
    ends = ev.forced_screen(quick, budget["screen_starts"], budget["screen_fevals"], seed)
    scores = obj.batch([u for _, u in ends]) if ends else []
    screened = sorted(zip(scores, (u for _, u in ends), strict=True), key=lambda x: x[0])
    # the best screened starts are continued before the runs are chosen: the screen's ranking
    # is a poor guide to where a forced fit ends (different mechanics basins, some a few
    # tenths apart in J: two continued starts may agree on a basin that is not the best, e.g.
    # recovery wide 01 with seed 11, −27.03 and −27.07 where the third ends at −28.06); once
    # at least ``min_refined`` are continued and two agree on the best J, that basin is taken
    # as found
    chosen = _distinct([_Start(J, u, obj, events) for J, u in screened], budget["refined_starts"])
    refined: list[tuple[float, np.ndarray]] = []
    for i, s in enumerate(chosen):
        refined.append(
            ev.forced_refine(obj, s.u, budget["forced_fevals"], seed + 31 * i, quick=quick)
        )
        J_best = min(J for J, _ in refined)
        agree = sum(1 for J, _ in refined if J - J_best <= FORCED_AGREE_TOL)
        if agree >= 2 and len(refined) >= budget["min_refined"]:
            break
    return screened, refined, obj.nfev + quick.nfev


def _starts(
    problem: FitProblem,
    start: Mapping[str, float],
    prepared: Prepared,
) -> tuple[list[_Start], int]:
    """Starts of the runs, best first, and the simulations they cost: for each variant of the
    events, :func:`_variant_starts` (started by :func:`prepare`)."""
    out: list[_Start] = []
    nfev = 0
    for e, task in zip(prepared.variants, prepared.variant_starts, strict=True):
        screened, refined, n = task.result()
        obj = ev.forced_objective(problem, start, e, COARSE_DT_S)
        out.extend(_Start(J, u, obj, e, refined=True) for J, u in refined)
        out.extend(_Start(J, u, obj, e) for J, u in screened)
        nfev += n
    out.sort(key=lambda s: s.J)
    return out, nfev


def _free_screen(
    problem: FitProblem, start: Mapping[str, float], budget: Mapping[str, int], seed: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """A Latin-hypercube screen of the free-running J at the coarse step (a task of
    :func:`prepare`): (J, points, simulations)."""
    obj = ExactObjective(problem, start, dt=COARSE_DT_S)
    U = qmc.LatinHypercube(d=obj.dim, seed=np.random.default_rng(seed)).random(
        budget["free_screen"]
    )
    return np.array(obj.batch(U)), U, obj.nfev


def _free_starts(
    problem: FitProblem, start: Mapping[str, float], prepared: Prepared
) -> tuple[list[_Start], int]:
    """Starts of the free-running runs (:func:`_free_screen`, started by :func:`prepare`),
    best first, and the simulations of the screen."""
    J, U, nfev = prepared.free_screen.result()
    obj = ExactObjective(problem, start, dt=COARSE_DT_S)
    return [_Start(float(J[i]), U[i], obj, None) for i in np.argsort(J)], nfev


def _by_variant(starts: Sequence[_Start]) -> list[_Start]:
    """The starts taken in turn from each variant of the events (each variant's best first,
    the variants in the order of their best J): forced J of different variants do not rank
    the runs, since the variants constrain the tip differently. The events as read stop the
    tip where the data's tip stops, the variant without the last stop leaves that stop to
    the end stop, so a variant may fit better forced and still have no thresholds that
    reproduce it. Measured only together with the other changes of commit 0a54507 (README,
    recovery ``_v12``); on wide 16 it sent three of six forced runs to a variant whose forced
    fits end near J −15 (the best −23.45)."""
    groups: dict[int, list[_Start]] = {}
    for s in sorted(starts, key=lambda s: s.J):
        groups.setdefault(id(s.obj), []).append(s)
    out: list[_Start] = []
    for k in range(max((len(g) for g in groups.values()), default=0)):
        out.extend(g[k] for g in groups.values() if k < len(g))
    return out


def _distinct(starts: Sequence[_Start], n: int, min_dist: float = 0.05) -> list[_Start]:
    """Up to n starts (best first) at least ``min_dist`` apart in their parameters' unit
    coordinates (or of different event variants)."""
    out: list[_Start] = []
    for s in starts:
        k = len(s.obj.names)
        if s.J >= BAD:
            continue
        if all(s.obj is not o.obj or np.max(np.abs(s.u[:k] - o.u[:k])) >= min_dist for o in out):
            out.append(s)
        if len(out) == n:
            break
    return out


def one_run(
    problem: FitProblem, start: Mapping[str, float], s: _Start, budget: Mapping[str, int], seed: int
) -> RunResult:
    """One run from a start (module docstring, steps 1–3): the forced fit continued, its
    thresholds, their search, and the free-running local search at the fit's step."""
    t0 = time.perf_counter()
    stages = {"screen": s.J}
    n0 = s.obj.nfev
    if s.events is not None:
        if s.refined:
            Jf, uf = s.J, s.u
        else:
            Jf, uf = ev.forced_refine(s.obj, s.u, budget["forced_fevals"], seed)
        forced = s.obj.values(uf)
        times = s.obj.event_times(uf)
        stages["forced"] = Jf
        v = {**start, **forced}
        v.update(ev.thresholds_at_events(problem, v, ev.Events(times, s.events.kinds), COARSE_DT_S))
        J, v = unseen_search(problem, v, budget["unseen_fevals"], seed, COARSE_DT_S)
        stages["thresholds"] = J
        candidate = v
    else:
        Jc, uc = cmaes(s.obj, s.u, FREE_SIGMA, budget["free_fevals"], seed)
        candidate = {**start, **s.obj.values(uc)}
        stages["coarse"] = Jc
    nfev = s.obj.nfev - n0 + budget["unseen_fevals"]
    fine = ExactObjective(problem, candidate)
    u0 = fine.z_of(candidate)
    J0 = fine(u0)
    stages["local"] = local_search(fine, u0, budget["local_fevals"], seed + 13)
    nfev += fine.nfev
    J, values = fine.full_values(fine.best[1])
    return RunResult(J, values, J0, nfev, time.perf_counter() - t0, stages)


def own_switching_refine(
    problem: FitProblem,
    values: Mapping[str, float],
    J: float,
    budget: Mapping[str, int],
    seed: int,
) -> tuple[float, dict[str, float], int, int]:
    """The result refined by its own switching, where the tip stops briefly
    (:func:`etid.fitting.events.stops_briefly`): the events read off the reel date brief
    stops to tens of milliseconds, while the free-running J needs the thresholds to a few
    pascals, so a search may end with the mechanics fitted to a switching a little off the
    one its thresholds make. Each round reads the free-running model's own switching times
    (:func:`etid.fitting.events.own_events`), fits the parameters but the thresholds with the
    tip forced to exactly those times (CMA-ES, :data:`COARSE_DT_S`), takes the better of the
    thresholds searched from the kept ones and from the forced run's drive pressure at those
    times (:func:`unseen_search`), and ends with the local search at the fit's step. A round
    is kept only if it lowers J; the rounds stop at the first that does not (at most
    ``budget["own_rounds"]``). Returns (J, values, rounds kept, simulations).

    The recovery benchmark's housing-split trials without it (commit 3fa5a29,
    ``benchmarks/results/recovery_table_v8r_housing.csv``) and with it (a6afd7e, ``_v10_``):
    Table 1 bounds, trial 27 from 2.29× to 1.00× the truth's RMSE, 04 from 2.56× to 1.89×,
    14 from 1.08× to 0.87×; wide bounds, trial 08 from 1.49× to 1.34×."""
    names = [n for n in search_names(problem) if n not in THRESHOLDS]
    best_J, best = J, dict(values)
    nfev = kept = 0
    for r in range(budget["own_rounds"]):
        own = ev.own_events(problem, best, COARSE_DT_S)
        if ev.GO not in own.kinds:
            break
        s = seed + 131 * r
        forced = ExactObjective(problem, best, names, Schedule(own.times), dt=COARSE_DT_S)
        cmaes(forced, forced.z_of(best), 0.05, budget["own_forced_fevals"], s)
        v = {**best, **forced.best[1]}
        nfev += forced.nfev
        kept_thresholds = unseen_search(problem, v, budget["unseen_fevals"], s + 1, COARSE_DT_S)
        at_events = {**v, **ev.thresholds_at_events(problem, v, own, COARSE_DT_S)}
        read = unseen_search(problem, at_events, budget["unseen_fevals"], s + 2, COARSE_DT_S)
        nfev += 2 * budget["unseen_fevals"]
        candidate = min(kept_thresholds, read, key=lambda x: x[0])[1]
        fine = ExactObjective(problem, candidate)
        local_search(fine, fine.z_of(candidate), budget["final_fevals"], s + 3)
        nfev += fine.nfev
        Jr, vr = fine.full_values(fine.best[1])
        if Jr >= best_J:
            break
        best_J, best, kept = Jr, vr, kept + 1
    return best_J, best, kept, nfev


N_OWN_REFINED = 2
"""The best runs refined by their own switching (:func:`_refine_best_runs`): two, so that
the verdict's agreement is that of two refined runs."""


def _refine_best_runs(
    problem: FitProblem,
    runs: list[RunResult],
    budget: Mapping[str, int],
    seed: int,
    tasks: Tasks,
    progress: Progress | None,
) -> int:
    """The :data:`N_OWN_REFINED` best runs, each refined by its own switching
    (:func:`own_switching_refine`, independently, in ``tasks``): their J, values and
    simulations updated in place, the refined J recorded as their stage ``own``. Returns the
    simulations run."""
    best = sorted(range(len(runs)), key=lambda i: runs[i].J)[:N_OWN_REFINED]
    refined = tasks.map(
        own_switching_refine,
        [(problem, runs[i].values, runs[i].J, budget, seed + 31 * k) for k, i in enumerate(best)],
    )
    nfev = 0
    for i, (J, values, kept, n) in zip(best, refined, strict=True):
        r = runs[i]
        if progress:
            progress(
                f"run {i + 1} refined by its own switching: J {r.J:.4g} → {J:.4g} "
                f"({kept} round{'s' if kept != 1 else ''} kept, {n} simulations)"
            )
        r.stages["own"] = J
        r.J, r.values, r.nfev = J, values, r.nfev + n
        nfev += n
    return nfev


@dataclass
class Prepared:
    """What the search computes before its start is known (:func:`prepare`)."""

    events: ev.Events
    variants: list[ev.Events]
    """The events read off the reel, without a last stop (it may be the end stop), and with
    the brief stops the reading misdates or misses (:func:`etid.fitting.events.with_brief_stops`),
    where there are any."""
    variant_starts: list[Started]
    """:func:`_variant_starts` of each variant."""
    free_screen: Started
    """:func:`_free_screen`."""
    seed: int
    budget: dict[str, int]


def prepare(
    problem: FitProblem,
    seed: int,
    budget: Mapping[str, int] | None = None,
    tasks: Tasks | None = None,
) -> Prepared:
    """Start the parts of :func:`search` that do not depend on its start, so that in a pool
    they run while the start is still being found (the multiple shooting): the forced starts
    of each variant of the events, and the screen of the free-running J. Neither depends on
    the start: every free parameter but the thresholds is searched, a forced run's tip follows
    its schedule whatever the thresholds say, and the offsets and flow gain are profiled."""
    tasks = tasks or Tasks()
    budget = {**DEFAULT_BUDGET, **(budget or {})}
    events = ev.find_events(problem)
    variants = [events] if ev.GO in events.kinds else []
    if len(events) > 1 and events.kinds[-1] == ev.STOP:
        variants.append(events.without_last())  # a last stop may be the end stop (Lmax)
    brief = ev.with_brief_stops(problem, events) if variants else None
    if brief is not None:
        variants.append(brief)  # the brief stops of the housing split, dated off the speed's dips
    base = problem.start_values()
    return Prepared(
        events=events,
        variants=variants,
        variant_starts=[
            tasks.start(_variant_starts, problem, base, e, budget, seed + 1000 * k)
            for k, e in enumerate(variants)
        ],
        free_screen=tasks.start(_free_screen, problem, base, budget, seed + 4241),
        seed=seed,
        budget=budget,
    )


def search(
    problem: FitProblem,
    start: Mapping[str, float],
    *,
    n_runs: int = 2,
    seed: int = 0,
    budget: Mapping[str, int] | None = None,
    proposals: Sequence[Mapping[str, float]] = (),
    progress: Progress | None = None,
    tasks: Tasks | None = None,
    prepared: Prepared | None = None,
) -> SearchResult:
    """Forced runs from ``n_runs`` distinct starts (:func:`_starts`, taken in turn from each
    variant of the events, each variant's best first: :func:`_by_variant`), one more while
    fewer than two agree (up to twice as many), and :data:`N_FREE_RUNS` free-running runs
    (:func:`_free_starts`); the best point of any run, or of the ``proposals`` (e.g. a
    multiple-shooting fit), finished by :func:`unseen_search` and a last local search. Without
    starts of growth in the data, ``n_runs`` free-running runs only. ``tasks``: where the
    independent runs and forced starts run (default: one after the other, here); the result
    is the same. ``prepared``: :func:`prepare` called earlier with the same ``seed``,
    ``budget`` and ``tasks`` (default: now)."""
    t0 = time.perf_counter()
    tasks = tasks or Tasks()
    if prepared is None:
        prepared = prepare(problem, seed, budget, tasks)
    budget, seed, events = prepared.budget, prepared.seed, prepared.events
    variants = prepared.variants
    if progress:
        progress(
            f"switching events read off the reel: {len(events)} "
            f"({sum(k == ev.GO for k in events.kinds)} starts of growth)"
        )
    starts, nfev = _starts(problem, start, prepared)
    if progress and starts:
        progress(
            f"{len(starts)} short forced runs: best J "
            + ", ".join(f"{s.J:.4g}" for s in starts[:4])
            + f" ({time.perf_counter() - t0:.1f} s)"
        )
    runs: list[RunResult] = []

    def record(batch: Sequence[_Start], results: Sequence[RunResult]) -> None:
        nonlocal nfev
        for s, r in zip(batch, results, strict=False):
            runs.append(r)
            nfev += r.nfev
            if progress:
                progress(
                    f"run {len(runs)} ({'forced' if s.events is not None else 'free-running'}): "
                    + " → ".join(f"{name} J {J:.4g}" for name, J in r.stages.items())
                    + f" ({r.nfev} simulations, {r.wall_time_s:.1f} s)"
                )

    def enough(done: Sequence[RunResult]) -> bool:
        return len(done) >= n_runs and _n_agree(done, min(r.J for r in done)) >= 2

    forced = _distinct(_by_variant(starts), 2 * n_runs)
    record(
        forced,
        tasks.until(
            one_run,
            [(problem, start, s, budget, seed + 7919 * (i + 1)) for i, s in enumerate(forced)],
            enough,
            first=n_runs,
        ),
    )
    free, n_free = _free_starts(problem, start, prepared)
    nfev += n_free  # the screen's simulations (points that break the gap are not run)
    if progress:
        progress(
            f"{len(free)} free-running points screened: best J "
            + ", ".join(f"{s.J:.4g}" for s in free[:4])
        )
    free_runs = _distinct(free, N_FREE_RUNS if variants else n_runs, FREE_MIN_DIST)
    n0 = len(runs)
    record(
        free_runs,
        tasks.map(
            one_run,
            [
                (problem, start, s, budget, seed + 7919 * (n0 + i + 1))
                for i, s in enumerate(free_runs)
            ],
        ),
    )
    if ev.stops_briefly(problem.model_options):
        nfev += _refine_best_runs(problem, runs, budget, seed + 7717, tasks, progress)
    # the best point of any run or proposal: what a forced run does not see searched again,
    # at the fit's step, then the last local search
    fine = ExactObjective(problem, start)
    for p in proposals:
        fine(fine.z_of({**start, **p}))
    best = min(runs, key=lambda r: r.J)
    if best.J <= fine.best[0]:
        fine(fine.z_of(best.values))
    _, v = unseen_search(
        problem,
        fine.best[1],
        budget["unseen_fevals"],
        seed + 4243,
        fine.dt,
        end_stop_seeds=FINAL_END_STOP_SEEDS,
    )
    fine(fine.z_of(v))
    local_search(fine, fine.z_of(fine.best[1]), budget["final_fevals"], seed + 99991)
    J, values = fine.full_values(fine.best[1])
    nfev += fine.nfev
    return SearchResult(
        J=J,
        values=values,
        runs=runs,
        n_agree=_n_agree(runs, J),
        events=len(events),
        nfev=nfev,
        wall_time_s=time.perf_counter() - t0,
    )


def _n_agree(runs: Sequence[RunResult], J_best: float) -> int:
    return sum(1 for r in runs if r.J - J_best <= AGREE_TOL and r.J < BAD)


NOISE_RATIO_NAMED = 5.0
"""A signal whose residual RMS exceeds this many times the data's point-to-point noise is
named in the verdict: correlated noise alone leaves a few times it (the truth of the
lab-like synthetic trials: 90 % of them below 4.2×, ``benchmarks/results/noise.md``)."""


FORCED_GAP_NAMED = 1.5
"""A forced stage that ends this far below the optimum's J is named in the verdict: the
data's own switching, imposed on the model, fits much better than any thresholds found
reproduce it. On the recovery benchmark's housing-split trials (``forced_gap`` in
``benchmarks/results/recovery_*_v10_housing.csv``) the one fit beyond 1.5× the truth's RMSE
(Table 1 bounds, trial 04, 1.89×) has a gap of 1.6, the fits within 1.2× at most 1.12; on
the lab's trials seven of twelve fits are above it, up to 8.6 (``scripts/forced_gap.py``)."""


class _SearchOutcome(Protocol):
    J: float
    runs: Sequence[Any]


def forced_gap(result: _SearchOutcome) -> float | None:
    """How far the best forced stage of any run ended below the optimum's J (None when no
    run had a forced stage). Takes a :class:`SearchResult` or the saved
    :class:`etid.fitting.result.OptimumRecord`."""
    forced = [r.stages["forced"] for r in result.runs if "forced" in r.stages]
    return result.J - min(forced) if forced else None


def verdict_text(result: SearchResult, noise_ratio: Mapping[str, float]) -> str:
    """The search's verdict in words: reached only when at least two independent runs end
    within :data:`AGREE_TOL` of the best J; a forced stage far below the optimum
    (:func:`forced_gap`); then each fitted signal's residual RMS over the data's
    point-to-point noise, naming those above :data:`NOISE_RATIO_NAMED`."""
    n, k = len(result.runs), result.n_agree
    if result.reached:
        head = f"optimum reached: {k} of {n} independent runs agree within {AGREE_TOL:g} in J"
    else:
        head = (
            f"optimum NOT confirmed: {k} of {n} independent runs end within {AGREE_TOL:g} of "
            "the best J"
        )
        gap = min((r.J for r in result.runs), default=result.J) - result.J
        if gap > AGREE_TOL:
            head += (
                f" (the last search from the best run went {gap:.2g} lower, into a basin no "
                "run reached on its own)"
            )
    forced = forced_gap(result)
    if forced is not None and forced >= FORCED_GAP_NAMED:
        head += (
            f"; the data's own switching, imposed, fits {forced:.2g} lower in J than the "
            "thresholds reproduce it (a threshold basin not found, or the threshold law's "
            "mismatch)"
        )
    if not noise_ratio:
        return head
    ratios = ", ".join(f"{s} {r:.2g}×" for s, r in noise_ratio.items())
    high = [s for s, r in noise_ratio.items() if r > NOISE_RATIO_NAMED]
    tail = (
        f"; above {NOISE_RATIO_NAMED:g}× the noise: {', '.join(high)}"
        if high
        else f"; every signal within {NOISE_RATIO_NAMED:g}× the noise"
    )
    return f"{head}; residual RMS / point-to-point noise: {ratios}{tail}"
