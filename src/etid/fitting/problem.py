"""A fit problem: one trial, model options, which parameters are free, bounds, weights.

Like pyPESTO's ``Problem``: everything needed to evaluate a cost, but no optimiser. The same
problem is scored by the exact simulator (:meth:`FitProblem.exact_cost`, nuisance offsets and
gain profiled out in closed form) and fitted by multiple shooting (:mod:`etid.shooting`).

Decision variables are O(1): ``z = (value − offset)/typical`` (``log(value/typical)`` for
log-scaled parameters); reports are in physical units.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etid.constants import (
    FLOW,
    KIND_FIXED_VOLUME,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    ROLE_KNOWN,
    T,
)
from etid.data import Trial, find_bursts
from etid.data.rig import brake_torque_prior
from etid.errors import EtidError
from etid.fitting.noise import noise_level
from etid.fitting.options import FitOptions
from etid.fitting.result import FitResult, Scores
from etid.model import exact, sensors
from etid.model.options import ModelOptions, preset
from etid.model.registry import BOUNDS_TABLE, MODEL_INDEX, NUISANCE_NAMES, REGISTRY
from etid.model.sensors import AUTHOR_FLOW_GAIN_MAY, DERIVED_SIGNALS, SIGNALS, nuisance_values
from etid.parameter_sets import ParameterSet
from etid.simulate import n_steps_for


def is_start_stop(data: Any) -> bool:
    """At least two complete growth bursts in the reel speed (:func:`etid.data.find_bursts`)."""
    return len(find_bursts(data).ends) >= 2


def _reel_speed(data: Any) -> np.ndarray:
    """The reel's speed [m/s]: the file's processed derivative, else a finite difference."""
    v = data[L_DOT_REEL].to_numpy(float)
    if np.all(np.isfinite(v)):
        return v
    return np.gradient(data[L_REEL].to_numpy(float), data[T].to_numpy(float))


@dataclass
class FitProblem:
    """Data, model and free parameters of one fit."""

    trial: Trial
    options: FitOptions
    model_options: ModelOptions
    base: ParameterSet
    """Known values (rig) and defaults; free entries are overwritten by the fit."""
    start: ParameterSet | None = None
    t: np.ndarray = field(init=False)
    y: dict[str, np.ndarray] = field(init=False)
    sigma: dict[str, float] = field(init=False)
    sigma_floor: dict[str, float] = field(init=False)
    weights: dict[str, float] = field(init=False)
    """Signal weights in force: the options', with the reel speed dropped unless the trial is
    start-stop (at least two complete growth bursts)."""

    def __post_init__(self) -> None:
        data = self.trial.window(self.options.t_end_s).data
        if len(data) < 10:
            raise EtidError(f"trial {self.trial.id}: fewer than 10 samples in the fit window")
        self.t = data[T].to_numpy(float)
        self.y = {
            "pressure": data[P_GAUGE].to_numpy(float),
            "flow": data[FLOW].to_numpy(float),
            "length": data[L_REEL].to_numpy(float),
            "speed": _reel_speed(data),
        }
        self.weights = dict(self.options.weight)
        if not is_start_stop(data):
            self.weights["speed"] = 0.0  # the speed only carries burst timing
        f = self.options.noise_floor_fraction
        self.sigma_floor = {s: noise_level(v, f) for s, v in self.y.items()}
        self.sigma = dict(self.sigma_floor)

    # ---- parameters and their O(1) scaling --------------------------------------------------
    @property
    def free(self) -> tuple[str, ...]:
        return self.options.free

    @property
    def nuisance(self) -> tuple[str, ...]:
        return self.options.nuisance

    @property
    def decision_names(self) -> tuple[str, ...]:
        return self.free + self.nuisance

    def bounds(self, name: str) -> tuple[float, float]:
        if name == "flow_gain":
            return tuple(self.trial.info.flow_gain_prior)
        if name == "Tau_coulomb" and self.options.bounds == BOUNDS_TABLE:
            prior = brake_torque_prior(self.trial.info.friction)
            if prior is not None:
                return prior
        return REGISTRY[name].bounds_for(self.options.bounds)

    @staticmethod
    def to_z(name: str, value):
        p = REGISTRY[name]
        if p.scale == "log":
            return np.log(value / p.magnitude)
        return (value - p.offset) / p.magnitude

    @staticmethod
    def from_z(name: str, z):
        p = REGISTRY[name]
        if p.scale == "log":
            import casadi as ca

            exp = ca.exp if isinstance(z, ca.MX | ca.SX) else np.exp
            return p.magnitude * exp(z)
        return p.offset + p.magnitude * z

    def z_bounds(self, names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        names = names or self.decision_names
        lo = np.array(
            [
                self.to_z(n, self.bounds(n)[0])
                if not (REGISTRY[n].scale == "log" and self.bounds(n)[0] <= 0)
                else -30.0
                for n in names
            ]
        )
        hi = np.array([self.to_z(n, self.bounds(n)[1]) for n in names])
        return lo, hi

    def start_values(self) -> dict[str, float]:
        """Start of the fit: the start set (if any) or registry defaults, clipped to bounds;
        the nuisance start is the author's convention for the trial's campaign."""
        vals: dict[str, float] = {}
        for n in self.free:
            v = self.start[n] if self.start is not None else REGISTRY[n].default
            lo, hi = self.bounds(n)
            vals[n] = float(np.clip(v, lo, hi))
        nu = nuisance_values({"flow_gain": self.author_flow_gain})
        for n in self.nuisance:
            lo, hi = self.bounds(n)
            vals[n] = float(np.clip(nu[n], lo, hi))
        return vals

    @property
    def author_flow_gain(self) -> float:
        return AUTHOR_FLOW_GAIN_MAY if self.trial.info.campaign == "2024-05" else 1.0

    def parameter_set(self, values: Mapping[str, float], name: str | None = None) -> ParameterSet:
        """The base set with (free) values applied."""
        model_vals = {k: v for k, v in values.items() if REGISTRY[k].in_model}
        return self.base.with_values(name=name or f"etid fit {self.trial.id}", **model_vals)

    def model_vector(self, values: Mapping[str, float]) -> np.ndarray:
        p = self.base.model_vector().copy()
        for k, v in values.items():
            if k in MODEL_INDEX:
                p[MODEL_INDEX[k]] = v
        return p

    # ---- exact simulator --------------------------------------------------------------------
    def n_steps(self, t_start: float) -> int:
        return n_steps_for(
            float(self.t[-1] - t_start) + 2 * self.options.dt_exact_s, self.options.dt_exact_s
        )

    def sample_steps(self, t_start: float) -> np.ndarray:
        dt = self.options.dt_exact_s
        return np.clip(np.rint((self.t - t_start) / dt).astype(np.int64), 0, None)

    def exact_rows(self, p: np.ndarray, t_start: float) -> np.ndarray:
        """Exact-simulator rows at the data's sample times (model time t − t_start)."""
        return exact.run(
            p,
            self.model_options,
            self.options.dt_exact_s,
            self.n_steps(t_start),
            self.sample_steps(t_start),
            specialised=True,
        )

    def exact_rows_batch(self, P: np.ndarray, t_start: float) -> np.ndarray:
        return exact.run_batch(
            P,
            self.model_options,
            self.options.dt_exact_s,
            self.n_steps(t_start),
            self.sample_steps(t_start),
            specialised=True,
        )

    def predictions(self, rows: np.ndarray, P_atm: float, nu: Mapping[str, float]) -> dict:
        """Sensor readings (:func:`etid.model.sensors.readings`) of simulator rows at the
        data's sample times (the speed as the lab's processing reads it)."""
        return sensors.readings(exact.outputs(rows), nu, P_atm, self.t)

    def profile_nuisance(
        self,
        rows: np.ndarray,
        P_atm: float,
        t_start: float,
        fixed: Mapping[str, float] | None = None,
    ) -> dict[str, float]:
        """Best offsets and gain for given simulator rows (closed-form least squares, clipped
        to bounds); parameters not in ``options.nuisance`` keep ``fixed`` or their defaults."""
        nu = nuisance_values(fixed or {})
        nu["t_start"] = t_start
        out = exact.outputs(rows)
        Pg = sensors.pressure_reading(out["P_sensor"], P_atm, 0.0)
        f = out["f_source"]
        L = out["L"]
        if "P_offset" in self.nuisance:
            nu["P_offset"] = float(
                np.clip(np.mean(self.y["pressure"] - Pg), *self.bounds("P_offset"))
            )
        if "L_offset" in self.nuisance:
            nu["L_offset"] = float(np.clip(np.mean(self.y["length"] - L), *self.bounds("L_offset")))
        if "flow_gain" in self.nuisance:
            ff = float(np.dot(f, f))
            g = float(np.dot(f, self.y["flow"]) / ff) if ff > 0 else 1.0
            nu["flow_gain"] = float(np.clip(g, *self.bounds("flow_gain")))
        return nu

    def residual_rms(self, pred: Mapping[str, np.ndarray]) -> dict[str, float]:
        return {s: float(np.sqrt(np.mean((pred[s] - self.y[s]) ** 2))) for s in SIGNALS}

    def data_noise(self) -> dict[str, float]:
        """The data's own point-to-point noise per signal (:func:`noise_level` without the
        range floor), in the units of :attr:`y`."""
        return {s: noise_level(self.y[s], 0.0) for s in SIGNALS}

    def exact_predictions(
        self, values: Mapping[str, float], profile: bool = False
    ) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        """(sensor readings, nuisance values) of decision values on the exact simulator, at the
        data's samples: the offsets and gain as given, or profiled out with ``profile``."""
        p = self.model_vector(values)
        nu_given = {k: v for k, v in values.items() if k in NUISANCE_NAMES}
        t0 = float(nu_given.get("t_start", 0.0))
        rows = self.exact_rows(p, t0)
        P_atm = p[MODEL_INDEX["Patm"]]
        nu = (
            self.profile_nuisance(rows, P_atm, t0, nu_given)
            if profile
            else nuisance_values(nu_given)
        )
        return self.predictions(rows, P_atm, nu), nu

    def reestimate_sigma(self, values: Mapping[str, float]) -> dict[str, float]:
        """Noise levels from the residuals of a fit (maximum likelihood with one unknown
        variance per signal), floored by the data's own noise estimate; updates the problem."""
        rms = self.residual_rms(self.exact_predictions(values)[0])
        self.sigma = {s: max(rms[s], self.sigma_floor[s]) for s in SIGNALS}
        return dict(self.sigma)

    def weighted_cost(self, pred: Mapping[str, np.ndarray]) -> float:
        w = self.weights
        c = 0.0
        for s in SIGNALS:
            if w.get(s, 0.0) == 0.0:
                continue
            r = (pred[s] - self.y[s]) / self.sigma[s]
            c += w[s] * float(np.mean(r * r))
        return c

    def fitted_signals(self) -> tuple[str, ...]:
        """The signals with a non-zero weight."""
        return tuple(s for s in SIGNALS if self.weights.get(s, 0.0) != 0.0)

    def measured_only(self) -> FitProblem:
        """The same problem without the derived signals (:data:`DERIVED_SIGNALS`, weight 0):
        what a likelihood counts. A shallow copy: the noise levels are the same dict."""
        p = copy.copy(self)
        p.weights = {s: (0.0 if s in DERIVED_SIGNALS else w) for s, w in self.weights.items()}
        return p

    def residual_vector(self, pred: Mapping[str, np.ndarray], weighted: bool = True) -> np.ndarray:
        """The residuals of the fitted signals, concatenated in ``SIGNALS`` order: weighted,
        √(w_s/N)·(ŷ − y)/σ_s, whose sum of squares is :meth:`weighted_cost`; or, unweighted,
        the noise-normalised (ŷ − y)/σ_s of the likelihood."""
        n = len(self.t)
        parts = []
        for s in self.fitted_signals():
            w = np.sqrt(self.weights[s] / n) if weighted else 1.0
            parts.append(w * (pred[s] - self.y[s]) / self.sigma[s])
        return np.concatenate(parts)

    def residuals(
        self, values: Mapping[str, float], profile: bool = False, weighted: bool = True
    ) -> np.ndarray:
        """The residual vector (:meth:`residual_vector`) of decision values on the exact
        simulator (offsets and gain as given, or profiled out with ``profile``): the vector a
        Jacobian is taken of."""
        return self.residual_vector(self.exact_predictions(values, profile)[0], weighted)

    def statistics(self, values: Mapping[str, float]) -> dict[str, float]:
        """``n_data``, ``n_free``, ``chi2``, ``aic``, ``bic`` of decision values on the exact
        simulator (see :class:`~etid.fitting.result.FitResult`)."""
        pred = self.exact_predictions(values)[0]
        chi2, minus_2_log_l, n = 0.0, 0.0, 0
        for s in self.fitted_signals():
            r = (pred[s] - self.y[s]) / self.sigma[s]
            chi2 += float(np.dot(r, r))
            minus_2_log_l += float(np.dot(r, r)) + len(r) * np.log(2.0 * np.pi * self.sigma[s] ** 2)
            n += len(r)
        k = len(self.decision_names)
        return {
            "n_data": n,
            "n_free": k,
            "chi2": chi2,
            "aic": minus_2_log_l + 2.0 * k,
            "bic": minus_2_log_l + k * float(np.log(n)),
        }

    def thresholds_ordered(self, values: Mapping[str, float], gap: float | None = None) -> bool:
        """Whether the break-away threshold is at least ``gap`` (default: the options' minimum
        gap, Pa) above the stop threshold."""
        gap = self.options.min_threshold_gap_Pa if gap is None else gap
        pba = values.get("PBA_static", self.base["PBA_static"])
        ph = values.get("PHalt_dyn", self.base["PHalt_dyn"])
        return pba - ph >= gap - 1e-6

    def scores(self, pred: Mapping[str, np.ndarray]) -> Scores:
        """RMSE per signal of sensor readings, in the report's units (:class:`Scores`)."""
        return self.in_report_units(self.residual_rms(pred))

    def in_report_units(self, per_signal: Mapping[str, float]) -> Scores:
        """Per-signal magnitudes in the units of :attr:`y` (an RMS, a noise level) converted to
        the report's units (:class:`Scores`: kPa, L/min on the author's flow scale, mm, mm/s)."""
        flow_scale = 1.0 / self.author_flow_gain / M3_S_PER_LPM
        v = per_signal
        return Scores(
            v["pressure"] / 1e3, v["flow"] * flow_scale, v["length"] * 1e3, v["speed"] * 1e3
        )

    def evaluate(self, values: Mapping[str, float], profile: bool = True) -> tuple[float, dict]:
        """(cost, nuisance) of free values with the exact simulator."""
        pred, nu = self.exact_predictions(values, profile)
        cost = self.weighted_cost(pred)
        return (cost if np.isfinite(cost) else 1e30), nu

    def profiled(self, values: Mapping[str, float]) -> tuple[float, dict[str, float]]:
        """(cost, decision values) on the exact simulator with the offsets and gain profiled
        out: the values carry the profiled nuisance."""
        cost, nu = self.evaluate(values, profile=True)
        full = {
            **{k: v for k, v in values.items() if k not in NUISANCE_NAMES},
            **{k: nu[k] for k in self.nuisance},
        }
        return cost, full

    def exact_scores(self, values: Mapping[str, float]) -> Scores:
        """RMSE per signal of decision values on the exact simulator (offsets as given)."""
        return self.scores(self.exact_predictions(values)[0])


def base_parameter_set(
    trial: Any, options: ModelOptions, fixed: Mapping[str, float] | None = None
) -> ParameterSet:
    """Known values of the trial's rig over registry defaults, and ``fixed`` values over both."""
    known = {k: v for k, v in trial.rig.items() if k in REGISTRY and REGISTRY[k].in_model}
    for k in known:
        if REGISTRY[k].role != ROLE_KNOWN and k not in ("Lmax", "Tau_coulomb"):
            raise EtidError(f"rig of {trial.id}: {k!r} is a free parameter, not a known one")
    known.update(dict(fixed or {}))
    return ParameterSet(
        known,
        name=f"rig of {trial.id}",
        source="experiments/rig.toml",
        structure={"compartments": options.compartments, "split": options.split},
    )


def model_options_for(options: FitOptions) -> ModelOptions:
    """Model options of a fit: the preset, with the fit's compartments and split, and (by
    default) the rig's physical start at atmospheric pressure."""
    overrides: dict[str, Any] = {"compartments": options.compartments}
    if options.physical_start:
        overrides["initial_moles_exclude_supply_line"] = False  # P(0) = Patm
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
            "fitted by `etid report fills` (etid.analysis.fills), not by `etid fit`"
        )
    options = options or FitOptions()
    mo = model_options_for(options)
    base = base_parameter_set(trial, mo, dict(options.fixed))
    return FitProblem(trial, options, mo, base, start=start)


def problem_from_result(result: FitResult, trial: Trial) -> FitProblem:
    """The problem a saved fit solved, on its trial, with the noise levels frozen as fitted
    (so that its cost and residuals are those the fit minimised)."""
    if trial.sha256 != result.data_sha256:
        raise EtidError(
            f"fit of {result.trial_id}: the data changed since the fit (sha256 "
            f"{trial.sha256[:12]}…, fitted {result.data_sha256[:12]}…): expected the same file"
        )
    problem = make_problem(trial, FitOptions.from_dict(result.fit_options))
    problem.sigma = {**problem.sigma, **result.sigma}
    return problem
