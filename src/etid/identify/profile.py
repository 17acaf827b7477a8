"""Profile likelihoods: one parameter held at a grid of values, every other re-optimised.

From the optimum the parameter steps outwards, both ways, in its O(1) variable z. Each new
point is warm-started from its neighbour's optimum (extrapolated along the path of the last
two points) and re-optimised by :meth:`etid.identify.likelihood.Likelihood.minimise`. The step
adapts: halved when Δχ² between neighbours rises by more than half the pointwise threshold,
doubled when it rises by less than a tenth, between 0.2 % of the bound range (or
:attr:`ProfileOptions.min_step_se` local standard errors, when smaller) and a quarter of it.
A side stops one point past the simultaneous threshold, at a bound, or after ``max_points``.

From a profile (:func:`analyse`): the 95 % intervals (pointwise and simultaneous, naive and
corrected, :mod:`etid.identify.noise`), by linear interpolation of √Δχ² at the first
crossing on each side (an open end is None); jaggedness (a drop of Δχ² going outwards by more
than a tenth of the pointwise threshold: the hybrid model's switching, or an optimiser that
lost the branch); and the verdict (:func:`verdict`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from etid.fitting.problem import FitProblem
from etid.identify.likelihood import Likelihood
from etid.identify.noise import Thresholds

IDENTIFIABLE = "identifiable"
PRACTICAL = "practically_non_identifiable"
STRUCTURAL = "structurally_non_identifiable"
VERDICTS = (IDENTIFIABLE, PRACTICAL, STRUCTURAL)
FLAT_FRACTION = 0.1
"""A profile is flat when Δχ² stays below this fraction of the corrected pointwise threshold
over the whole range it explored (both bounds reached)."""
JAG_FRACTION = 0.1
"""Jagged: Δχ² falls, going outwards, by more than this fraction of the pointwise threshold."""


@dataclass
class ProfileOptions:
    """How far and how finely a profile is followed (see the module docstring)."""

    max_points: int = 14
    """Points per side."""
    first_step_se: float = 0.5
    """First step: this many corrected local standard errors (in z)."""
    min_step_fraction: float = 0.002
    max_step_fraction: float = 0.25
    """Step limits as fractions of the bound range (in z)."""
    min_step_se: float = 0.05
    """The smallest step is also at most this many local standard errors (in z): a
    threshold known to a few pascals in a range of 55 kPa would otherwise be stepped by
    110 Pa, one point past the threshold on each side and an interval read off a straight
    line through a parabola."""
    rounds: int = 1
    trf_nfev: int = 10
    nm_maxfev: int = 300
    follow_simultaneous: bool = True
    """Follow a side past the simultaneous threshold (else past 1.2 × the pointwise one)."""

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class ProfileRecord:
    """One parameter's profile: grid ``values`` (physical units, sorted), ``chi2`` at each,
    ``paths`` of every other decision variable along it, the optimum it started from
    (``value_opt``, ``chi2_opt``), ``bounds``, the analysis (``ci``: interval per threshold
    kind, ends None when open; ``jagged``, ``max_drop``, ``verdict``, ``open_sides``,
    ``flat``), evaluations and wall time."""

    name: str
    values: list[float]
    chi2: list[float]
    paths: dict[str, list[float]]
    value_opt: float
    chi2_opt: float
    bounds: list[float]
    ordered: list[bool] = field(default_factory=list)
    ci: dict[str, list[float | None]] = field(default_factory=dict)
    verdict: str = ""
    open_sides: list[str] = field(default_factory=list)
    flat: bool = False
    jagged: bool = False
    max_drop: float = 0.0
    chi2_ref: float = float("nan")
    missed_best: bool = False
    """The lowest point known (found by another profile) lies outside this profile's
    corrected interval: the profile followed another basin (multimodal likelihood)."""
    offset: float = 0.0
    """How far the profile's own minimum stays above the lowest χ² known (its inner
    optimisations did not come back down to it); when above the restart tolerance its
    intervals are taken relative to its own minimum and the words say so."""
    nfev: int = 0
    wall_time_s: float = 0.0
    cpu_time_s: float = 0.0
    """CPU time of the process that computed it (independent of the machine's load)."""


def _side(
    lik: Likelihood,
    name: str,
    optimum: Mapping[str, float],
    chi2_opt: float,
    direction: int,
    h0: float,
    thr: Thresholds,
    opts: ProfileOptions,
    se_z: float | None = None,
) -> tuple[list[tuple[float, float, dict, bool]], int]:
    """Points (value, χ², values, ordered) going one way from the optimum; ``se_z``: the
    local standard error in z, positive and finite, or None (it bounds the smallest step,
    :attr:`ProfileOptions.min_step_se`)."""
    p = lik.problem
    zlo, zhi = p.z_bounds([name])
    zlo, zhi = float(zlo[0]), float(zhi[0])
    span = zhi - zlo
    h_min, h_max = opts.min_step_fraction * span, opts.max_step_fraction * span
    if se_z is not None:
        h_min = min(h_min, opts.min_step_se * se_z)
    h = float(np.clip(h0, h_min, h_max))
    z = float(p.to_z(name, optimum[name]))
    others = lik.estimated
    trail: list[tuple[float, dict]] = [(z, dict(optimum))]
    out: list[tuple[float, float, dict, bool]] = []
    d_prev = 0.0
    nfev = 0
    while len(out) < opts.max_points:
        z_new = float(np.clip(z + direction * h, zlo, zhi))
        if abs(z_new - z) < 1e-12:
            break  # at the bound
        start = dict(trail[-1][1])
        if len(trail) >= 2:  # extrapolate the path of the others linearly in z
            (za, va), (zb, vb) = trail[-2], trail[-1]
            if abs(zb - za) > 1e-12:
                f = (z_new - zb) / (zb - za)
                lo, hi = lik.z_bounds(others)
                zo = lik.z_of(vb, others) + f * (lik.z_of(vb, others) - lik.z_of(va, others))
                start = lik.values_of(np.clip(zo, lo, hi), others, start)
        start[name] = float(p.from_z(name, z_new))
        m = lik.minimise(start, opts.rounds, opts.trf_nfev, opts.nm_maxfev)
        nfev += m.nfev
        d = m.chi2 - chi2_opt
        limit = 0.5 * (thr.pointwise if d_prev < thr.pointwise else thr.simultaneous)
        if d - d_prev > limit and h > 2 * h_min:
            h = max(h / 2, h_min)  # too big a rise: retry closer
            continue
        out.append((start[name], m.chi2, m.values, m.ordered))
        trail.append((z_new, m.values))
        z = z_new
        stop = thr.simultaneous * 1.02 if opts.follow_simultaneous else thr.pointwise * 1.2
        if d > stop and d > thr.pointwise * 1.2:
            break  # past the thresholds followed
        target = (
            thr.pointwise if d < thr.pointwise or not opts.follow_simultaneous else thr.simultaneous
        )
        if d - d_prev < 0.1 * target:
            h = min(2 * h, h_max)
        d_prev = max(d, d_prev)
    return out, nfev


def profile(
    problem: FitProblem,
    name: str,
    optimum: Mapping[str, float],
    chi2_opt: float,
    thr: Thresholds,
    se_z: float | None = None,
    options: ProfileOptions | None = None,
) -> ProfileRecord:
    """The profile of ``name`` from an optimum (see the module docstring); ``se_z`` is the
    local corrected standard error in z that sets the first step."""
    opts = options or ProfileOptions()
    t0 = time.perf_counter()
    c0 = time.process_time()
    lik = Likelihood(problem, held=(name,))
    zlo, zhi = problem.z_bounds([name])
    span = float(zhi[0] - zlo[0])
    if not (se_z is not None and np.isfinite(se_z) and se_z > 0):
        se_z = None  # no usable local standard error: steps from the bound range alone
    h0 = opts.first_step_se * se_z if se_z is not None else 0.05 * span
    pts = [(float(optimum[name]), float(chi2_opt), dict(optimum), lik.ordered(optimum))]
    nfev = 0
    for direction in (-1, 1):
        side, n = _side(lik, name, optimum, chi2_opt, direction, h0, thr, opts, se_z)
        pts += side
        nfev += n
    pts.sort(key=lambda x: x[0])
    names = [n for n in problem.decision_names if n != name]
    rec = ProfileRecord(
        name=name,
        values=[x[0] for x in pts],
        chi2=[x[1] for x in pts],
        paths={n: [float(x[2][n]) for x in pts] for n in names},
        value_opt=float(optimum[name]),
        chi2_opt=float(chi2_opt),
        bounds=list(problem.bounds(name)),
        ordered=[bool(x[3]) for x in pts],
        nfev=nfev,
        wall_time_s=time.perf_counter() - t0,
        cpu_time_s=time.process_time() - c0,
    )
    return rec


# ---- analysis --------------------------------------------------------------------------------
def _crossing(x: np.ndarray, d: np.ndarray, i0: int, step: int, level: float) -> float | None:
    """Walk from index i0 by ``step``; the x where d first exceeds ``level`` (None when it
    never does before the end), interpolated linearly in √Δχ²: exact for a parabola, whatever
    the spacing of the two points around the crossing (a straight line through Δχ² itself
    puts the end too close to the optimum by up to a factor √(Δχ²ⱼ/level))."""
    i = i0
    while 0 <= i + step < len(x):
        j = i + step
        if d[j] > level:
            si, sj = math.sqrt(max(float(d[i]), 0.0)), math.sqrt(float(d[j]))
            if sj == si:
                return float(x[j])
            f = (math.sqrt(level) - si) / (sj - si)
            return float(x[i] + np.clip(f, 0.0, 1.0) * (x[j] - x[i]))
        i = j
    return None


def interval(rec: ProfileRecord, level: float, chi2_ref: float) -> list[float | None]:
    """[lo, hi] where Δχ² = χ² − ``chi2_ref`` crosses ``level`` on each side of the
    profile's minimum (None: open, the bound reached first)."""
    x = np.asarray(rec.values)
    d = np.asarray(rec.chi2) - chi2_ref
    i0 = int(np.argmin(d))
    return [_crossing(x, d, i0, -1, level), _crossing(x, d, i0, 1, level)]


def _reaches(rec: ProfileRecord, side: int) -> bool:
    lo, hi = rec.bounds
    v = rec.values[0] if side < 0 else rec.values[-1]
    b = lo if side < 0 else hi
    return abs(v - b) <= 1e-9 * max(1.0, abs(b)) + 1e-12


def verdict(ci: list[float | None], flat: bool) -> str:
    """identifiable: closed on both sides; structurally non-identifiable: flat over the
    bounds; practically non-identifiable: open on one or both sides."""
    if flat:
        return STRUCTURAL
    if ci[0] is None or ci[1] is None:
        return PRACTICAL
    return IDENTIFIABLE


def analyse(
    rec: ProfileRecord, thr: Thresholds, chi2_ref: float, tolerance: float = math.inf
) -> ProfileRecord:
    """Fill in the intervals, jaggedness and verdict of a profile against the reference
    minimum ``chi2_ref`` (the lowest χ² known for the problem); a profile whose own minimum
    stays more than ``tolerance`` above it is measured from its own minimum (``offset``)."""
    rec.offset = float(min(rec.chi2) - chi2_ref)
    if rec.offset > tolerance:
        chi2_ref = float(min(rec.chi2))
    rec.chi2_ref = float(chi2_ref)
    levels = {
        "pointwise": thr.pointwise,
        "pointwise_naive": thr.pointwise_naive,
        "simultaneous": thr.simultaneous,
        "simultaneous_naive": thr.simultaneous_naive,
    }
    rec.ci = {k: interval(rec, lv, chi2_ref) for k, lv in levels.items()}
    d = np.asarray(rec.chi2) - chi2_ref
    i0 = int(np.argmin(d))
    drops = [0.0]
    for i in range(i0, len(d) - 1):  # going up
        drops.append(d[i] - d[i + 1])
    for i in range(i0, 0, -1):  # going down
        drops.append(d[i] - d[i - 1])
    running = []  # drops below the running maximum, going outwards
    for seq in (d[i0:], d[i0::-1]):
        peak = -np.inf
        for v in seq:
            peak = max(peak, v)
            running.append(peak - v)
    rec.max_drop = float(max(running)) if running else 0.0
    rec.jagged = rec.max_drop > JAG_FRACTION * thr.pointwise
    rec.flat = bool(
        _reaches(rec, -1) and _reaches(rec, 1) and float(np.max(d)) < FLAT_FRACTION * thr.pointwise
    )
    ci = rec.ci["pointwise"]
    rec.open_sides = [s for s, v in zip(("lower", "upper"), ci, strict=True) if v is None]
    rec.verdict = verdict(ci, rec.flat)
    return rec


def plain_words(rec: ProfileRecord, unit: str = "") -> str:
    """One line a reader can take away."""
    lo, hi = rec.ci.get("pointwise", [None, None])
    u = f" {unit}" if unit else ""

    def f(v: float | None) -> str:
        return "open" if v is None else f"{v:.4g}"

    jag = " The profile is jagged (mode switching): read it with care." if rec.jagged else ""
    if rec.missed_best:
        jag += (
            " The lowest χ² found (by another profile) lies outside this interval: the "
            "likelihood has another basin, and this profile followed the first."
        )
    if rec.chi2_ref > min(rec.chi2) - 1e-9 and rec.offset > 0:
        jag += (
            f" Its re-optimisations stayed {rec.offset:.3g} above the lowest χ² found: the "
            "interval is measured from its own minimum."
        )
    if rec.verdict == STRUCTURAL:
        return (
            f"{rec.name}: not determined at all: the likelihood is flat from bound to bound "
            f"({rec.bounds[0]:.4g}–{rec.bounds[1]:.4g}{u}); the others absorb it.{jag}"
        )
    if rec.verdict == PRACTICAL:
        i0 = int(np.argmin(rec.chi2))
        pinned = [
            side
            for side, b in zip(("lower", "upper"), rec.bounds, strict=True)
            if abs(rec.values[i0] - b) <= 1e-9 * max(1.0, abs(b))
        ]
        if len(rec.open_sides) == 1 and pinned == rec.open_sides:
            side = pinned[0]
            b = rec.bounds[0 if side == "lower" else 1]
            other = f(hi if side == "lower" else lo)
            return (
                f"{rec.name}: pinned at its {side} bound {b:.4g}{u}: the data would take it "
                f"further; within the bounds the 95 % interval ends at {other}{u}.{jag}"
            )
        sides = " and ".join(rec.open_sides)
        plural = "s" if len(rec.open_sides) > 1 else ""
        return (
            f"{rec.name}: not bounded by the data at the {sides} end: the 95 % interval "
            f"[{f(lo)}, {f(hi)}]{u} reaches the {sides} bound{plural}.{jag}"
        )
    return f"{rec.name}: identified, 95 % interval [{f(lo)}, {f(hi)}]{u}.{jag}"
