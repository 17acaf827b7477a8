"""The objective of the global search: the profiled likelihood on the exact simulator.

    J(θ) = ½ Σ_s w_s · log(mean_i r_s,i(θ)²),

where r_s are the residuals of signal s (pressure, flow, reel length and, on start-stop trials,
the reel speed) with the offsets and the flow gain profiled out in closed form, and w_s the
problem's signal weights. Maximising the Gaussian likelihood over each signal's variance σ_s²
gives σ_s² = mean(r_s²); what remains is J. Its minimiser is the fixed point of the re-weighting
"noise level = residual RMS" (:meth:`etid.fitting.problem.FitProblem.reestimate_sigma`), but J
needs no noise level at all: it cannot lock in a bad first guess of the noise, and values of J
from any stage are comparable, so the best point ever seen is kept.

:class:`ExactObjective` evaluates J for many points at once, each with its own start time, in
one call of the exact simulator (:func:`etid.model.exact.run_batch`), in the unit coordinates of
:class:`SearchSpace`. With a :class:`Schedule` the tip is switched between STUCK and GROWING at
given times instead of by its thresholds (a teacher-forced run, :mod:`etid.fitting.events`),
and the switching times are search coordinates too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from etid.fitting.problem import FitProblem
from etid.model import exact, sensors
from etid.model.registry import MODEL_INDEX

BAD = 1e6
"""J of a point the simulator cannot score (unordered thresholds, not finite)."""
LOG_SEARCH = ("Rsource", "Kdrag", "K2drag", "Tau_coulomb", "threshold_taper")
"""Searched on a log scale (their bounds span orders of magnitude with ``--bounds wide``)."""
LOG_FLOOR = 1e-3
"""A log-searched parameter whose lower bound is 0 is searched from this fraction of its upper
bound (e.g. Kdrag from 0.1 N·s/m with the wide bounds)."""
THRESHOLDS = ("PBA_static", "PHalt_dyn", "threshold_taper")
"""The switching thresholds (eq. 19 with the taper)."""


def search_names(problem: FitProblem) -> list[str]:
    """Decision variables of the exact-simulator search: free parameters and t_start (the
    other nuisance values are profiled)."""
    return list(problem.free) + (["t_start"] if "t_start" in problem.nuisance else [])


def profiled_J(
    problem: FitProblem, rows: np.ndarray, P_atm: float, fixed: Mapping[str, float]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """J of simulator rows (n_sets × n_samples × columns) at the data's samples, with the
    pressure and length offsets and the flow gain profiled (least squares, clipped to their
    bounds) where they are nuisance parameters of the problem, else as in ``fixed``; returns
    (J per set, the profiled values per set)."""
    out = exact.outputs(rows)
    y = problem.y
    n = rows.shape[0]
    nu = {k: np.full(n, v) for k, v in sensors.nuisance_values(fixed).items()}
    with np.errstate(all="ignore"):
        Pg = sensors.pressure_reading(out["P_sensor"], P_atm, 0.0)
        if "P_offset" in problem.nuisance:
            m = np.mean(y["pressure"][None, :] - Pg, axis=1)
            nu["P_offset"] = np.clip(m, *problem.bounds("P_offset"))
        if "L_offset" in problem.nuisance:
            m = np.mean(y["length"][None, :] - out["L"], axis=1)
            nu["L_offset"] = np.clip(m, *problem.bounds("L_offset"))
        f = out["f_source"]
        if "flow_gain" in problem.nuisance:
            ff = np.sum(f * f, axis=1)
            g = np.where(ff > 0, np.sum(f * y["flow"][None, :], axis=1) / ff, 1.0)
            nu["flow_gain"] = np.clip(g, *problem.bounds("flow_gain"))
        length = sensors.length_reading(out["L"], nu["L_offset"][:, None])
        pred = {
            "pressure": Pg + nu["P_offset"][:, None],
            "flow": sensors.flow_reading(f, nu["flow_gain"][:, None]),
            "length": length,
            "speed": sensors.processed_speed(length.T, problem.t).T,
        }
        J = np.zeros(n)
        for s, w in problem.weights.items():
            if w == 0.0:
                continue
            ms = np.mean((pred[s] - y[s][None, :]) ** 2, axis=1)
            J += 0.5 * w * np.log(np.maximum(ms, 1e-300))
    J[~np.isfinite(J)] = BAD
    return J, nu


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


@dataclass(frozen=True)
class Schedule:
    """A mode schedule: the tip is STUCK from the start; the first event switches it to
    GROWING, the next to STUCK, and so on, from data time ``release_s`` on (before it the
    thresholds decide). With ``half``, the event times are searched: event m at
    ``times[m] + (u − ½)·2·half[m]`` for its unit coordinate u, kept in order (at least
    :data:`MIN_GAP_S` apart); without, they are fixed."""

    times: np.ndarray
    half: np.ndarray | None = None
    release_s: float = -math.inf

    MIN_GAP_S = 2e-3

    @property
    def n_coords(self) -> int:
        return 0 if self.half is None else len(self.times)

    def event_times(self, u: np.ndarray) -> np.ndarray:
        """The event times [s] of the event coordinates ``u`` (one point, or one per row)."""
        if self.half is None:
            times = np.asarray(self.times, float)
            u = np.asarray(u)
            return times if u.ndim < 2 else np.tile(times, (len(u), 1))
        ev = self.times + (np.clip(np.asarray(u, float), 0.0, 1.0) - 0.5) * 2.0 * self.half
        for m in range(1, ev.shape[-1]):
            ev[..., m] = np.maximum(ev[..., m], ev[..., m - 1] + self.MIN_GAP_S)
        return ev

    def u_of(self, times: np.ndarray) -> np.ndarray:
        if self.half is None:
            return np.zeros(0)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = 0.5 + (np.asarray(times, float) - self.times) / (2.0 * self.half)
        return np.clip(np.nan_to_num(u, nan=0.5), 0.0, 1.0)


class ExactObjective:
    """J on the exact simulator for points u of the unit search space (the variables
    ``names``, then a schedule's event coordinates), evaluated in batches at the step ``dt``
    (default: the fit's); keeps the best point it has seen (:attr:`best`: J, values with the
    profiled nuisance, event times or None)."""

    def __init__(
        self,
        problem: FitProblem,
        base_values: Mapping[str, float],
        names: Sequence[str] | None = None,
        schedule: Schedule | None = None,
        dt: float | None = None,
    ) -> None:
        self.problem = problem
        self.names = list(names) if names is not None else search_names(problem)
        self.space = SearchSpace(problem, self.names)
        self.schedule = schedule
        self.fixed = {k: v for k, v in base_values.items() if k not in self.names}
        self.nfev = 0
        self.best: tuple[float, dict[str, float], np.ndarray | None] = (
            math.inf,
            dict(base_values),
            None,
        )
        self.dt = float(dt or problem.options.dt_exact_s)
        self.P_atm = float(problem.base["Patm"])
        self.p_base = problem.model_vector(self.fixed)
        self.columns = [(i, MODEL_INDEX[n]) for i, n in enumerate(self.names) if n in MODEL_INDEX]
        self.i_t_start = self.names.index("t_start") if "t_start" in self.names else None

    @property
    def dim(self) -> int:
        return len(self.names) + (self.schedule.n_coords if self.schedule else 0)

    def values(self, u: np.ndarray) -> dict[str, float]:
        x = self.space.values(np.asarray(u, float)[: len(self.names)])
        return {**self.fixed, **{n: float(x[i]) for i, n in enumerate(self.names)}}

    def event_times(self, u: np.ndarray) -> np.ndarray | None:
        """The schedule's event times [s] at ``u`` (one point, or one per row); None without
        a schedule."""
        if self.schedule is None:
            return None
        return self.schedule.event_times(np.asarray(u, float)[..., len(self.names) :])

    def z_of(self, values: Mapping[str, float], times: np.ndarray | None = None) -> np.ndarray:
        """Unit coordinates of values (and of event times, with a schedule: its own times
        when none are given)."""
        u = self.space.u_of(np.array([values[n] for n in self.names], float))
        if self.schedule is None:
            return u
        ev = self.schedule.times if times is None else times
        return np.concatenate([u, self.schedule.u_of(ev)])

    def batch(self, U: Sequence[np.ndarray]) -> list[float]:
        """J of many points in one run of the simulator (each with its own t_start)."""
        pr = self.problem
        U = np.atleast_2d(np.asarray(U, float))
        X = self.space.values(U[:, : len(self.names)])
        P = np.tile(self.p_base, (len(U), 1))
        for i, c in self.columns:
            P[:, c] = X[:, i]
        if self.i_t_start is not None:
            ts = X[:, self.i_t_start]
        else:
            ts = np.full(len(U), float(self.fixed.get("t_start", 0.0)))
        gap = pr.options.min_threshold_gap_Pa
        ok = P[:, MODEL_INDEX["PBA_static"]] - P[:, MODEL_INDEX["PHalt_dyn"]] >= gap - 1e-6
        out = np.full(len(U), BAD)
        if not ok.any():
            return out.tolist()
        P, ts, Uok = P[ok], ts[ok], U[ok]
        steps = np.rint((pr.t[None, :] - ts[:, None]) / self.dt)
        steps = np.clip(steps, 0, None).astype(np.int64)
        schedules = events = release = None
        if self.schedule is not None:
            events = self.event_times(Uok)
            schedules = np.clip(np.rint((events - ts[:, None]) / self.dt), 0, None)
            schedules = schedules.astype(np.int64)
            r = np.clip((self.schedule.release_s - ts) / self.dt, -1.0, float(steps.max() + 2))
            release = np.rint(r).astype(np.int64)
        rows = exact.run_batch(
            P,
            pr.model_options,
            self.dt,
            steps[:, -1] + 2,
            steps,
            schedules,
            release,
            specialised=True,
        )
        self.nfev += len(P)
        J, nu = profiled_J(pr, rows, self.P_atm, self.fixed)
        out[ok] = J
        k = int(np.argmin(J))
        if J[k] < self.best[0]:
            v = self.values(Uok[k])
            full = {**v, **{q: float(nu[q][k]) for q in pr.nuisance if q != "t_start"}}
            self.best = (float(J[k]), full, None if events is None else events[k].copy())
        return out.tolist()

    def __call__(self, u: np.ndarray) -> float:
        return self.batch([u])[0]

    def full_values(self, values: Mapping[str, float]) -> tuple[float, dict[str, float]]:
        """J of values (free-running, at the fit's step) and the values with the profiled
        nuisance filled in."""
        u = self.space.u_of(np.array([values[n] for n in self.names], float))
        v = {**values, **self.values(u)}
        pr = self.problem
        t0 = float(v.get("t_start", 0.0))
        rows = pr.exact_rows(pr.model_vector(v), t0)[None]
        J, nu = profiled_J(pr, rows, self.P_atm, v)
        return float(J[0]), {**v, **{q: float(nu[q][0]) for q in pr.nuisance if q != "t_start"}}
