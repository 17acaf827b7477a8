"""The refit of a nested effect: start at the current optimum with the effect off and grow it.

A candidate effect extends the current model; at its "off" value it *is* the current model,
so its best fit can never be worse. A refit that starts somewhere else (the effect's typical
value) on this hybrid model's likelihood — narrow basins, burst timings that compound — often
ends in another basin, worse than the current optimum. Here the refit follows the effect's
magnitude out of the current optimum instead:

1. **Off point.** The current optimum with the effect's parameters at their off values (the
   values the current model holds, or :attr:`~etid.diagnose.effects.Free.off`; derived ones
   by the effect's start rule). Its likelihood is the current model's.
2. **Scan** (:func:`scan`). The magnitude on a grid from off to each bound (geometric near
   off), the other parameters at the off point — one batch of the exact simulator — and each
   grid point again after one and two Gauss–Newton corrections of the other parameters with
   the Jacobian at the off point (what the current model absorbs of the effect; two more
   batches per damping). This is a cheap profile of the likelihood along the magnitude.
3. **Continuation** (:func:`continuation`). From the off point towards the best scanned
   magnitudes (the best of each side), in steps along the grid, the other parameters refitted
   at each fixed magnitude from the previous step's optimum (or the scan's correction, when
   that starts lower): the path stays in the current optimum's basin as the effect grows.
4. **Free refit.** Least squares of every parameter from the end of each path, from the
   off point and from the effect's typical values (the starts of the refit before this
   one); the best by −2 ln L. When even that is worse than the current model (only
   possible when off is a limit outside the bounds), the effect is reported at the current
   model (:func:`at_current`): nested, it cannot do worse.

An option switch without a parameter (``reel_dynamics``) is refitted by least squares from
the current optimum with the switch on.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from etid.diagnose.effects import Effect, Free
from etid.diagnose.evaluate import Evaluator, from_z, to_z
from etid.diagnose.refit import (
    Fit,
    fit_of,
    jacobian,
    local_fit,
    m2ll_batch,
    noise_sigmas,
    residual_vector,
)
from etid.diagnose.spec import ModelSpec
from etid.fitting.problem import FitProblem

Comove = Callable[[Mapping[str, float], float], dict[str, float]]
"""(values, change of the magnitude) → values moved along the absorbed direction."""
SCAN_FRACTIONS = (0.003, 0.01, 0.03, 0.07, 0.15, 0.25, 0.4, 0.55, 0.7, 0.85, 1.0)
"""Grid of the scan: fractions of the way from off to each bound (in the registry's O(1)
variable: logarithmic for log-scaled parameters)."""
PATH_FRACTIONS = (0.03, 0.07, 0.15, 0.25, 0.4, 0.55, 0.7, 0.85, 1.0)
"""The grid points the continuation steps through."""
DAMPING = (0.03, 1.0)
"""Levenberg–Marquardt dampings (× diag JᵀJ) of the scan's Gauss–Newton corrections."""
PATIENCE = 2
"""Continuation steps without improvement after which a side is given up."""
STEP_NFEV = 15
"""Least-squares evaluations of each continuation step (at most)."""
STEP_FTOL = 1e-3
"""A continuation step's least squares stops when the cost changes less than this."""
REFINE = 2
"""Parabolic refinements of a side's profile about its best point."""
N_HINTS = 2
"""Scanned magnitudes better than the continuation's best that are refitted as well."""


@dataclass
class Scan:
    """The scan of one effect's magnitude: ``grid`` (physical values), ``m2ll`` the best
    −2 ln L at each grid point (over the raw and corrected points), ``z`` the other
    parameters' decision vector there, ``m2ll_off`` at the off point."""

    name: str
    grid: np.ndarray
    m2ll: np.ndarray
    z: np.ndarray
    m2ll_off: float
    z_off: np.ndarray
    side: np.ndarray
    """−1 below off, +1 above."""
    path: np.ndarray
    """Grid points the continuation steps through (:data:`PATH_FRACTIONS`, the starts)."""

    def values(self, problem: FitProblem, spec: ModelSpec, mask: np.ndarray, i: int) -> dict:
        """The values of grid point ``i`` (its other parameters and the magnitude)."""
        g = float(self.grid[i])
        ev = Evaluator(problem, spec.fixing({self.name: g}), mask)
        return {**ev.values(self.z[i]), self.name: g}


def off_value(f: Free, ev_current: Evaluator, relative_to: Mapping[str, float]) -> float:
    """The value of a freed parameter that gives the current model back."""
    if f.off is not None:
        return float(f.off) * (float(relative_to[f.name]) if f.relative else 1.0)
    return ev_current.held_value(f.name)


def off_point(
    e: Effect,
    spec: ModelSpec,
    current: Fit,
    relative_to: Mapping[str, float],
) -> dict[str, float]:
    """The candidate's values at the current optimum with the effect off (clipped into the
    candidate's bounds; derived parameters by the effect's start rule)."""
    ev_cur = current.evaluator
    v = dict(current.values)
    if e.start is not None:
        v.update({k: x for k, x in e.start(current.values, relative_to).items() if k not in v})
    for f in e.frees:
        lo, hi = spec.bound(f.name)
        v[f.name] = float(np.clip(off_value(f, ev_cur, relative_to), lo, hi))
    return v


def magnitude_grid(name: str, off: float, bounds: tuple[float, float]) -> tuple:
    """(values, sides, on the continuation's path) of the scan grid (:data:`SCAN_FRACTIONS`
    of the way to each bound)."""
    lo, hi = bounds
    z_off = to_z(name, off)
    values, sides, path = [], [], []
    for end, side in ((lo, -1), (hi, 1)):
        z_end = Evaluator._zb(name, end)
        if abs(z_end - z_off) < 1e-9:
            continue
        for fr in SCAN_FRACTIONS:
            values.append(float(np.clip(from_z(name, z_off + fr * (z_end - z_off)), lo, hi)))
            sides.append(side)
            path.append(fr in PATH_FRACTIONS)
    return np.array(values), np.array(sides), np.array(path)


def scan(
    problem: FitProblem,
    spec: ModelSpec,
    mask: np.ndarray,
    floor: Mapping[str, float],
    off: Mapping[str, float],
    name: str,
    extra: Sequence[float] = (),
    comove: Comove | None = None,
) -> Scan:
    """The likelihood along the magnitude ``name`` (module docstring, step 2); ``extra``:
    more grid values (the effect's own starts); ``comove``: how the other parameters move
    with the magnitude (:attr:`~etid.diagnose.effects.Effect.comoving`)."""
    off_val = float(off[name])
    grid, sides, on_path = magnitude_grid(name, off_val, spec.bound(name))
    for x in extra:
        if x != off_val and spec.bound(name)[0] <= x <= spec.bound(name)[1]:
            grid = np.append(grid, x)
            sides = np.append(sides, 1 if x > off_val else -1)
            on_path = np.append(on_path, True)
    ev = Evaluator(problem, spec.fixing({name: off_val}), mask)
    z0 = ev.z_of(off)
    fit0 = fit_of(ev, z0, floor, 1)
    sig = noise_sigmas(fit0, floor)
    m = len(grid)
    k = len(z0)
    best = np.full(m, np.inf)
    best_z = np.tile(z0, (m, 1))

    def evaluate(Z: np.ndarray) -> tuple[np.ndarray, object]:
        vals = [{**ev.values(Z[i]), name: float(grid[i])} for i in range(m)]
        pred = ev.predict_values(vals)
        return m2ll_batch(ev, pred, floor), pred

    Z = np.tile(z0, (m, 1))
    if comove is not None:
        Z = np.stack([ev.z_of(comove(off, float(g) - off_val)) for g in grid])
    cost, pred = evaluate(Z)
    better = cost < best
    best[better], best_z[better] = cost[better], Z[better]
    if k:
        _, J = jacobian(ev, z0, sig)
        J = np.where(np.isfinite(J), J, 0.0)
        JtJ = J.T @ J
        d = np.diag(JtJ).copy()
        d[d <= 0] = 1.0
        R0 = np.stack([residual_vector(ev, pred, sig, i) for i in range(m)])
        R0 = np.where(np.isfinite(R0), R0, 0.0)
        for mu in DAMPING:
            A = JtJ + mu * np.diag(d)
            Zc, R = Z.copy(), R0
            for _ in range(2):
                delta = -np.linalg.solve(A, J.T @ R.T).T
                Zc = np.clip(Zc + delta, ev.z_lo, ev.z_hi)
                cost, pred = evaluate(Zc)
                better = cost < best
                best[better], best_z[better] = cost[better], Zc[better]
                R = np.stack([residual_vector(ev, pred, sig, i) for i in range(m)])
                R = np.where(np.isfinite(R), R, 0.0)
    return Scan(name, grid, best, best_z, fit0.m2ll, z0, sides, on_path)


def scan_hints(sc: Scan, better_than: float, n: int = N_HINTS) -> list[int]:
    """Grid indices of the scan's best points below ``better_than`` (at most ``n``, on
    different sides first)."""
    order = [int(i) for i in np.argsort(sc.m2ll) if sc.m2ll[i] < better_than]
    picks: list[int] = []
    for side in (-1, 1):
        on_side = [i for i in order if sc.side[i] == side]
        if on_side:
            picks.append(on_side[0])
    picks.sort(key=lambda i: sc.m2ll[i])
    picks += [i for i in order if i not in picks]
    return picks[:n]


@dataclass
class Profile:
    """One side's continuation: the magnitudes reached, −2 ln L of the other parameters'
    refit at each, and the values at the best."""

    magnitudes: list[float]
    m2ll: list[float]
    best_values: dict[str, float]
    best_m2ll: float


def continuation(
    problem: FitProblem,
    spec: ModelSpec,
    mask: np.ndarray,
    floor: Mapping[str, float],
    off: Mapping[str, float],
    sc: Scan,
    side: int,
    patience: int = PATIENCE,
    comove: Comove | None = None,
    refine: int = REFINE,
) -> Profile:
    """The effect grown from off along one side of the grid (module docstring, step 3): at
    each magnitude the other parameters are refitted from the previous step's optimum (or
    from the scan's correction there when that starts lower); stops after ``patience``
    steps that do not improve on the best so far. Then ``refine`` parabolic steps on the
    profile between the best point's neighbours."""
    name = sc.name
    off_val = float(off[name])
    z_off = to_z(name, off_val)
    dist = np.abs(np.array([to_z(name, g) for g in sc.grid]) - z_off)
    steps = sorted(
        (i for i in range(len(sc.grid)) if sc.side[i] == side and sc.path[i]), key=lambda i: dist[i]
    )

    def step(g: float, start: Mapping[str, float], z_scan: np.ndarray | None):
        ev = Evaluator(problem, spec.fixing({name: g}), mask)
        v = comove(start, g - float(start[name])) if comove is not None else dict(start)
        starts = [fit_of(ev, ev.z_of(v), floor, 1)]
        if z_scan is not None:
            starts.append(fit_of(ev, z_scan, floor, 1))
        first = min(starts, key=lambda f: f.m2ll)
        fit = local_fit(ev, floor, [first.z], STEP_NFEV, sigma_rounds=1, ftol=STEP_FTOL)
        return fit.m2ll, {**fit.values, name: g}

    # the path: (z of the magnitude, −2 ln L, values), off first
    path: list[tuple[float, float, dict[str, float]]] = [(z_off, sc.m2ll_off, dict(off))]
    values, best, worse = dict(off), sc.m2ll_off, 0
    prof = Profile([], [], dict(off), sc.m2ll_off)
    for i in steps:
        g = float(sc.grid[i])
        m2ll, values = step(g, values, sc.z[i] if np.isfinite(sc.m2ll[i]) else None)
        path.append((to_z(name, g), m2ll, values))
        prof.magnitudes.append(g)
        prof.m2ll.append(m2ll)
        if m2ll < best - 1e-9:
            best, worse = m2ll, 0
        else:
            worse += 1
            if worse >= patience:
                break
    lo, hi = spec.bound(name)
    for _ in range(refine):
        path.sort(key=lambda p: p[0])
        k = min(range(len(path)), key=lambda j: path[j][1])
        if k == 0 or k == len(path) - 1:
            break
        (z0, f0, _), (z1, f1, v1), (z2, f2, _) = path[k - 1], path[k], path[k + 1]
        den = (z1 - z0) * (f1 - f2) - (z1 - z2) * (f1 - f0)
        if den == 0:
            break
        zv = z1 - 0.5 * ((z1 - z0) ** 2 * (f1 - f2) - (z1 - z2) ** 2 * (f1 - f0)) / den
        zv = float(np.clip(zv, z0 + 0.1 * (z1 - z0), z2 - 0.1 * (z2 - z1)))
        g = float(np.clip(from_z(name, zv), lo, hi))
        m2ll, v = step(g, v1, None)
        path.append((to_z(name, g), m2ll, v))
        prof.magnitudes.append(g)
        prof.m2ll.append(m2ll)
    _, prof.best_m2ll, prof.best_values = min(path, key=lambda p: p[1])
    return prof


def at_current(current: Fit, spec: ModelSpec, problem: FitProblem, mask, values) -> Fit:
    """The candidate reported at the current model (its off point or limit): the current
    model's predictions and likelihood under the candidate's spec and off values."""
    ev = Evaluator(problem, spec, mask)
    return replace(current, evaluator=ev, z=ev.z_of(values), values=dict(values), nfev=0)


def nested_refit(
    problem: FitProblem,
    spec: ModelSpec,
    e: Effect,
    mask: np.ndarray,
    floor: Mapping[str, float],
    current: Fit,
    relative_to: Mapping[str, float],
    extra_starts: Sequence[Mapping[str, float]] = (),
) -> Fit:
    """The candidate ``e`` (its ``spec``) refitted from the current optimum (module
    docstring); never worse than ``current`` for a nested effect. ``extra_starts``: full
    value sets also refitted in step 4 (the effect's typical values at the current optimum,
    the refit before this one: the result is never worse than theirs either)."""
    ev = Evaluator(problem, spec, mask)
    off = off_point(e, spec, current, relative_to)
    name = e.magnitude_name
    starts = [ev.z_of(off)]
    if name is not None:
        f = e.free(name)
        ref = float(relative_to[name]) if f.relative else 1.0
        extra = [s * ref for s in f.starts if s is not None]
        comove = None
        if e.comoving is not None:
            L_mid = float(np.median(problem.y["length"])) - current.values.get("L_offset", 0.0)
            ctx = {**relative_to, "L_mid_m": L_mid}
            rule = e.comoving

            def comove(v: Mapping[str, float], d: float) -> dict[str, float]:
                return rule(v, d, ctx)

        sc = scan(problem, spec, mask, floor, off, name, extra, comove)
        reached = sc.m2ll_off
        for side in sorted(set(sc.side.tolist())):
            prof = continuation(problem, spec, mask, floor, off, sc, side, comove=comove)
            if prof.best_m2ll < sc.m2ll_off:
                starts.append(ev.z_of(prof.best_values))
            reached = min(reached, prof.best_m2ll)
        # a scanned magnitude beyond what the continuation reached (another basin)
        for i in scan_hints(sc, reached):
            starts.append(ev.z_of(sc.values(problem, spec, mask, i)))
    starts += [ev.z_of(v) for v in extra_starts]
    best = local_fit(ev, floor, starts)
    if name is not None and best.m2ll > current.m2ll:
        return at_current(current, spec, problem, mask, off)
    return best
