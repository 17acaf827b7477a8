"""Switching events read off the reel, and the teacher-forced stage of the global search.

Why. Whether and when the tip stops is decided by the drive pressure crossing its thresholds
(eq. 19). A small change of a threshold, or of anything that shapes the drive pressure, moves
every later burst, or adds or removes one: the free-running likelihood is a landscape of narrow
basins, one per sequence of bursts, and the right one is a sliver of the parameter space. With
the housing split the drive pressure is not even sensed (the sensor reads the housing, the tip
is driven by the tube), so the thresholds cannot be read off the pressure record.

How. The data show the switching directly: GROWING ends where the reel decelerates at the stop
decay rate (L̈ = −α·L̇, eq. 12) or comes to rest, and begins where it accelerates again
(:func:`find_events`). A *teacher-forced* run switches the tip at those times whatever its
thresholds say (:class:`~etid.fitting.objective.Schedule`): its likelihood is smooth in the
source and mechanics, and the switching times are refined as search variables with them
(:func:`forced_fit`). The thresholds are then what the forced run's drive pressure was at its
switching times (:func:`thresholds_at_events`, by least squares through the model's own
threshold law with its taper and crossover lock), and the free-running search starts from
there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal
from scipy.stats import qmc

from etid.constants import SPLIT_HOUSING, SWITCH_FORCE
from etid.fitting.cmaes import STALL_J, cmaes
from etid.fitting.noise import second_difference_noise
from etid.fitting.objective import THRESHOLDS, ExactObjective, Schedule, search_names
from etid.fitting.problem import FitProblem
from etid.model import exact, physics
from etid.model.options import ModelOptions

GO, STOP = "go", "stop"
STOP_SPEED_M_S = 0.02
"""The tip is at rest below this reel speed (or a few noise levels, if higher)."""
DECELERATION_FRACTION = 0.5
"""A moving tip is STUCK where it decelerates faster than this fraction of the stop decay,
L̈ < −½·α·L̇ (eq. 12); growing tips decelerate far more slowly (drag, end stop)."""
MIN_RUN_SAMPLES = 3
"""Runs of motion or rest shorter than this are noise (a stop seen as a deceleration may be
as short as one sample: the brief stops of the housing split last 30–40 ms)."""
STOP_HALF_WIDTH_S = 0.08
"""How far the forced stage may move a stop from where it was read (a sharp deceleration)."""
MIN_REST_SAMPLES = 10
"""Samples at rest that give the length's noise for :func:`with_brief_stops`."""
BRIEF_STOP_SIGMAS = 6.0
"""A dip of the reel speed is a brief stop when more prominent than this many times the
speed's noise (:func:`with_brief_stops`)."""
GO_HALF_WIDTH_S = 0.25
"""… and a start of growth: the speed rises slowly out of the noise of a tip at rest (the
restart after a full stop is read 0.1–0.15 s late on synthetic trials)."""


@dataclass(frozen=True)
class Events:
    """Switching events in data time [s]: ``kinds[m]`` is :data:`GO` (STUCK → GROWING) or
    :data:`STOP`; they alternate, starting with a go."""

    times: np.ndarray
    kinds: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.times)

    def without_last(self) -> Events:
        return Events(self.times[:-1], self.kinds[:-1])


def reel_kinematics(t: np.ndarray, L: np.ndarray, half: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Reel speed and acceleration [m/s, m/s²] at each sample: a quadratic fitted by least
    squares to the 2·half + 1 samples around it (the samples are unevenly spaced)."""
    n = len(t)
    v, a = np.zeros(n), np.zeros(n)
    for i in range(n):
        lo, hi = max(0, i - half), min(n, i + half + 1)
        c = np.polyfit(t[lo:hi] - t[i], L[lo:hi], min(2, hi - lo - 1))
        v[i] = c[-2] if len(c) > 1 else 0.0
        a[i] = 2.0 * c[-3] if len(c) > 2 else 0.0
    return v, a


def _runs(b: np.ndarray) -> list[tuple[int, int, bool]]:
    """(start, end, value) of the runs of equal values of a boolean array."""
    edges = np.flatnonzero(np.diff(b.astype(int))) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(b)]])
    return [(int(s), int(e), bool(b[s])) for s, e in zip(starts, ends, strict=True)]


def _reel(problem: FitProblem) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The reel's speed and acceleration at each sample (:func:`reel_kinematics`), the noise of
    that speed [m/s] (the length's point-to-point noise through the quadratic's slope) and the
    speed below which the tip is at rest [m/s]."""
    t, L = problem.t, problem.y["length"]
    v, a = reel_kinematics(t, L)
    noise_L = second_difference_noise(np.diff(L, 2))
    h = float(np.median(np.diff(t)))
    return v, a, _speed_noise(noise_L, h), max(STOP_SPEED_M_S, 3.0 * noise_L / h)


def _speed_noise(noise_L: float, h: float) -> float:
    """Noise [m/s] of :func:`reel_kinematics`'s speed from the length's noise [m] at sample
    spacing ``h`` [s]: the slope of a 5-sample quadratic weighs the samples by k/Σk², 1/√10."""
    return noise_L / (h * math.sqrt(10.0))


def find_events(problem: FitProblem) -> Events:
    """The switching events of the data (see the module docstring): STUCK where the reel is at
    rest or decelerates at the stop decay rate, GROWING elsewhere; runs shorter than
    :data:`MIN_RUN_SAMPLES` are merged into their neighbours (except stops seen as a
    deceleration). A start is dated where the speed, extrapolated back at its acceleration,
    was zero; a stop at the last sample before the deceleration."""
    t = problem.t
    if len(t) < 2 * MIN_RUN_SAMPLES:
        return Events(np.array([]), ())
    v, a, _, v_rest = _reel(problem)
    alpha = float(problem.base["alpha_stop"])
    moving = v > v_rest
    decel = moving & (a < -DECELERATION_FRACTION * alpha * np.maximum(v, 0.0))
    stuck = ~moving | decel
    for s, e, val in _runs(stuck):
        if not val and e - s < MIN_RUN_SAMPLES:
            stuck[s:e] = True
    for s, e, val in _runs(stuck):
        if val and s > 0 and e - s < MIN_RUN_SAMPLES and not decel[s:e].any():
            stuck[s:e] = False
    times, kinds = [], []
    for s, _, val in _runs(stuck):
        if s == 0:
            continue
        if val:
            if kinds:  # a stop before any start is the noise of the rest at the start
                times.append(t[s - 1] if decel[s] else t[s])
                kinds.append(STOP)
        else:
            t_go = t[s] - v[s] / max(a[s], 1e-6)
            times.append(float(np.clip(t_go, t[max(s - 3, 0)], t[s])))
            kinds.append(GO)
    return Events(np.array(times, float), tuple(kinds))


def stops_briefly(mo: ModelOptions) -> bool:
    """Whether the model's tip stops briefly (two compartments with the housing split: the
    tube's own small volume drives the tip and refills in tens of milliseconds), so that the
    reel's reading misdates its stops (:func:`with_brief_stops`)."""
    return mo.compartments == 2 and mo.split == SPLIT_HOUSING


def own_events(problem: FitProblem, values: Mapping[str, float], dt: float) -> Events:
    """The switching of the free-running model at ``values``: the data times [s] at which its
    tip goes GROWING (:data:`GO`) or STUCK (:data:`STOP`), simulated at the step ``dt`` over
    the data's span (a tip growing from the start goes at the first step)."""
    p = problem.model_vector(values)
    t_start = float(values.get("t_start", 0.0))
    n = int(np.ceil((problem.t[-1] - t_start) / dt)) + 2
    rec = np.arange(n, dtype=np.int64)
    rows = exact.run(p, problem.model_options, dt, n, rec, specialised=True)
    growing = rows[:, exact.C_MODE] < 2
    growing[0] = False  # the schedule's tip is STUCK from the start
    steps = np.flatnonzero(growing[1:] != growing[:-1]) + 1
    kinds = tuple(GO if growing[k] else STOP for k in steps)
    return Events(t_start + steps * dt, kinds)


def with_brief_stops(problem: FitProblem, events: Events) -> Events | None:
    """The events with the brief stops :func:`find_events` misdates or misses, or None where
    there are none or the model makes none. With two compartments and the housing split the
    tip is driven by the tube's own small volume, which refills in tens of milliseconds: the
    tip stops for 20–90 ms while the reel keeps paying out (where the drive compartment holds
    the housing, the synthetic trials' stops last 0.2–0.4 s and bring the reel to rest; the
    lab's recordings, fitted with the supply-line split, show tens of speed dips per trial
    that are not taken for stops): the reel's speed dips by a quarter and recovers, never
    reaching rest and often decelerating too little, smeared over five samples, to read as a
    stop. Such a stop then gets its restart at the same instant (dated as where the speed
    would have reached zero), or is not seen at all, and a forced run switched at those times
    is forced to the wrong switching (synthetic trial 19, Table 1 bounds: J −4.9 at the truth
    against −23.8 free-running). Here every dip of the reel speed more prominent than
    :data:`BRIEF_STOP_SIGMAS` times its noise, while moving, is a stop that ends at the sample
    before the speed's minimum and begins half-way from the speed's last maximum before the
    dip (the five-sample quadratic smears the dip over both sides: on trial 19 these dates are
    within 10 ms of the truth's); a dip of a stop that was read re-dates that stop's
    restart."""
    t = problem.t
    if not stops_briefly(problem.model_options):
        return None  # the drive compartment holds the housing's volume: stops are long
    if len(t) < 2 * MIN_RUN_SAMPLES or not len(events):
        return None
    v, _, noise_v, v_rest = _reel(problem)
    # the length's noise where the reel is at rest, if it rests long enough: the kinks of
    # closely spaced brief stops inflate the point-to-point scatter of a moving reel
    rest = (v[1:-1] <= v_rest) & (v[:-2] <= v_rest) & (v[2:] <= v_rest)
    if rest.sum() >= MIN_REST_SAMPLES:
        noise_L = second_difference_noise(np.diff(problem.y["length"], 2)[rest])
        noise_v = min(noise_v, _speed_noise(noise_L, float(np.median(np.diff(t)))))
    dips, _ = signal.find_peaks(-v, prominence=BRIEF_STOP_SIGMAS * noise_v)
    times = list(events.times)
    kinds = list(events.kinds)
    changed = False
    for i in dips:
        if v[i] <= v_rest or i < 2:
            continue
        t_go = float(t[i - 1])
        j = i
        while j > 0 and v[j - 1] > v[j]:
            j -= 1
        t_max = float(t[j])
        t_stop = 0.5 * (t_max + t_go)
        k = int(np.searchsorted(times, t[i], side="right"))  # read events before the dip
        if k == 0 or kinds[k - 1] != GO:
            continue  # before any growth, or inside a stop that was read
        h = float(t[i] - t[i - 1])
        if k >= 2 and kinds[k - 2] == STOP and t_max - times[k - 1] < 2.0 * h:
            if t_go > times[k - 1]:  # the dip of a read stop whose restart was dated with it
                times[k - 1] = t_go
                changed = True
            continue
        if t_max <= times[k - 1] or (k < len(times) and t_go >= times[k]):
            continue  # not clear of the growth's own start and end
        times[k:k] = [t_stop, max(t_go, t_stop + Schedule.MIN_GAP_S)]
        kinds[k:k] = [STOP, GO]
        changed = True
    return Events(np.array(times, float), tuple(kinds)) if changed else None


def forced_objective(
    problem: FitProblem, start: Mapping[str, float], events: Events, dt: float | None = None
) -> ExactObjective:
    """J of teacher-forced runs at the data's events: the free parameters but the thresholds,
    the start time, and each switching time within :data:`STOP_HALF_WIDTH_S` or
    :data:`GO_HALF_WIDTH_S` of where it was read."""
    names = [n for n in search_names(problem) if n not in THRESHOLDS]
    half = np.array([GO_HALF_WIDTH_S if k == GO else STOP_HALF_WIDTH_S for k in events.kinds])
    return ExactObjective(problem, start, names, Schedule(events.times, half), dt=dt)


def forced_screen(
    obj: ExactObjective, n_starts: int, maxfevals: int, seed: int
) -> list[tuple[float, np.ndarray]]:
    """Short CMA-ES runs of a forced objective from a Latin hypercube of starts (the switching
    times where they were read, with steps a third of their range); (J, u) of each, best
    first."""
    n_par = len(obj.names)
    n_ev = obj.dim - n_par
    stds = np.concatenate([np.ones(n_par), np.full(n_ev, 0.3)])
    U = 0.1 + 0.8 * qmc.LatinHypercube(d=n_par, seed=np.random.default_rng(seed)).random(n_starts)
    out = []
    for k, u0 in enumerate(U):
        out.append(
            cmaes(obj, np.concatenate([u0, np.full(n_ev, 0.5)]), 0.25, maxfevals, seed + k, stds)
        )
    out.sort(key=lambda x: x[0])
    return out


def forced_refine(
    obj: ExactObjective,
    u0: np.ndarray,
    maxfevals: int,
    seed: int,
    rounds: int = 1,
    quick: ExactObjective | None = None,
) -> tuple[float, np.ndarray]:
    """A forced fit continued from a start: CMA-ES on everything, then ``rounds`` of the
    switching times alone (the parameters held: a start whose times were misread, e.g. a
    brief stop merged with the restart after it, otherwise drags the mechanics along) followed
    by everything again; (best J, best u). ``quick``: the same forced objective at a coarser
    step, for the first CMA-ES run only (its end is scored again on ``obj``, and everything is
    searched again on ``obj`` even where there are no switching times to refine)."""
    J, u = cmaes(quick or obj, u0, 0.05, maxfevals, seed, stall=STALL_J)
    if quick is not None:
        J = obj(u)
    n_par = len(obj.names)
    if obj.schedule is None or obj.schedule.half is None:
        if quick is None:
            return J, u
        Jr, ur = cmaes(obj, u, 0.05, maxfevals // 2, seed + 7, stall=STALL_J)
        return (Jr, ur) if Jr < J else (J, u)
    for r in range(rounds):
        times_only = ExactObjective(
            obj.problem, obj.values(u), [], Schedule(obj.schedule.times, obj.schedule.half), obj.dt
        )
        _, ut = cmaes(
            times_only, u[n_par:], 0.1, maxfevals // 3, seed + 101 * (r + 1), stall=STALL_J
        )
        uc = np.concatenate([u[:n_par], ut])
        Jr, ur = cmaes(obj, uc, 0.05, maxfevals // 2, seed + 7 * r, stall=STALL_J)
        if Jr < J:
            J, u = Jr, ur
    return J, u


def read_thresholds(
    P_drive: np.ndarray,
    L: np.ndarray,
    is_go: np.ndarray,
    kept: Mapping[str, float],
    bounds: Mapping[str, tuple[float, float]],
    L0: float,
    lock_fraction: float,
) -> dict[str, float]:
    """The thresholds named in ``bounds`` that switch the tip where a forced run switched it:
    the drive pressure ``P_drive`` [Pa] at each switching event at length ``L`` [m] is the
    break-away threshold at a go and the stop threshold at a stop
    (:func:`etid.model.physics.pressure_thresholds`, with the crossover lock); the other
    thresholds at their ``kept`` values. Robust least squares within ``bounds``, started from
    the kept values and from the linear reading: the same law without the lock is affine in
    the thresholds, so its least squares is solved exactly. The lock's smooth step makes the
    fit non-convex, and once a trial taper locks the thresholds their residuals no longer
    depend on it (recovery wide 01, an ad-hoc probe at 0a54507's parent: from taper 0 the fit
    stopped at residuals 0, 326, −301 Pa, a free-running J of −14.2; from the linear reading,
    residuals 0 and J −28.0)."""
    free = list(bounds)

    def at_events(x: np.ndarray, lock: float) -> np.ndarray:
        """Each event's threshold [Pa] with the free thresholds at ``x``."""
        th = {**kept, **dict(zip(free, x, strict=True))}
        return np.array(
            [
                physics.pressure_thresholds(
                    LL, L0, th["PBA_static"], th["PHalt_dyn"], th["threshold_taper"], lock
                )[0 if go else 1]
                for LL, go in zip(L, is_go, strict=True)
            ]
        )

    lo = np.array([bounds[n][0] for n in free])
    hi = np.array([bounds[n][1] for n in free])
    x0 = np.clip([kept[n] for n in free], lo, hi)
    if "PBA_static" in free:
        i = free.index("PBA_static")
        x0[i] = np.clip(np.max(P_drive[is_go]), lo[i], hi[i])
    if "PHalt_dyn" in free:
        i = free.index("PHalt_dyn")
        x0[i] = np.clip(np.min(P_drive[~is_go]), lo[i], hi[i])
    # without the lock the law is affine: its columns are the unit thresholds' contributions
    zero = np.zeros(len(free))
    base = at_events(zero, 0.0)
    A = np.column_stack([at_events(e, 0.0) - base for e in np.eye(len(free))])
    linear = np.clip(np.linalg.lstsq(A, P_drive - base, rcond=None)[0], lo, hi)
    sol = min(
        (
            optimize.least_squares(
                lambda x: at_events(x, lock_fraction) - P_drive,
                x,
                bounds=(lo, hi),
                loss="soft_l1",
                f_scale=physics.SCALE_PRESSURE_PA,
            )
            for x in (x0, linear)
        ),
        key=lambda r: r.cost,
    )
    return {n: float(x) for n, x in zip(free, sol.x, strict=True)}


def thresholds_at_events(
    problem: FitProblem, values: Mapping[str, float], events: Events, dt: float | None = None
) -> dict[str, float]:
    """Thresholds from a forced run: its drive pressure at each switching time is the
    break-away threshold at a go and the stop threshold at a stop, at the length reached
    (:func:`etid.model.physics.pressure_thresholds`: P₂ = PBA − taper·L, P₁ = PHalt + taper·L,
    with the crossover lock), fitted by :func:`read_thresholds`; a threshold the events do
    not show keeps its value (the stop threshold, without stops, is set below the
    drive pressure of the growth). The forced run is simulated at the step ``dt`` (default:
    the fit's)."""
    mo = problem.model_options
    if mo.switching == SWITCH_FORCE or len(events) == 0:
        return {}
    dt = float(dt or problem.options.dt_exact_s)
    p = problem.model_vector(values)
    t_start = float(values.get("t_start", 0.0))
    toggles = np.clip(np.rint((events.times - t_start) / dt), 1, None).astype(np.int64)
    samples = np.clip(np.rint((problem.t - t_start) / dt), 0, None).astype(np.int64)
    rec = np.concatenate([toggles - 1, samples])
    order = np.argsort(rec, kind="stable")
    rows = np.empty((len(rec), exact.N_COLUMNS))
    n = int(max(rec.max(), toggles.max())) + 2
    rows[order] = exact.run_batch(
        p[None], mo, dt, n, rec[order][None], toggles[None], specialised=True
    )[0]
    P_drive, L = rows[: len(toggles), exact.C_P2], rows[: len(toggles), exact.C_L]
    is_go = np.array([k == "go" for k in events.kinds])
    free = [n for n in THRESHOLDS if n in problem.free]
    out = {n: float(values.get(n, problem.base[n])) for n in THRESHOLDS}
    if is_go.all():
        free = [n for n in free if n != "PHalt_dyn"]  # no stop: the stop threshold is unseen
    if len(events) < 3:
        free = [n for n in free if n != "threshold_taper"]
    if not free:
        return {}
    bounds = {n: problem.bounds(n) for n in free}
    out.update(read_thresholds(P_drive, L, is_go, out, bounds, mo.L0_m, mo.threshold_lock_fraction))
    if is_go.all() and "PHalt_dyn" in problem.free:
        growing = rows[len(toggles) :, exact.C_MODE] < 2
        if growing.any():
            below = float(np.min(rows[len(toggles) :, exact.C_P2][growing])) - 1000.0
            out["PHalt_dyn"] = min(out["PHalt_dyn"], below)
    gap = problem.options.min_threshold_gap_Pa
    out["PHalt_dyn"] = min(out["PHalt_dyn"], out["PBA_static"] - gap)
    return {n: float(np.clip(out[n], *problem.bounds(n))) for n in THRESHOLDS if n in problem.free}
