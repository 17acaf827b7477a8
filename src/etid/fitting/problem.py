"""A fit problem: one trial, model options, which parameters are free, bounds, weights.

Like pyPESTO's ``Problem``: everything needed to evaluate a cost, but no optimiser. The same
problem is scored by the exact simulator (:meth:`FitProblem.exact_cost`, nuisance offsets and
gain profiled out in closed form) and fitted by multiple shooting (:mod:`etid.shooting`).

Decision variables are O(1): ``z = (value − offset)/typical`` (``log(value/typical)`` for
log-scaled parameters); reports are in physical units.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from etid.constants import (
    FLOW,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    ROLE_KNOWN,
    T,
)
from etid.data.bursts import find_bursts
from etid.data.rig import brake_torque_prior
from etid.errors import EtidError
from etid.fitting.options import FitOptions
from etid.model import exact
from etid.model.options import ModelOptions
from etid.model.registry import BOUNDS_TABLE, MODEL_INDEX, NUISANCE_NAMES, REGISTRY
from etid.model.sensors import AUTHOR_FLOW_GAIN_MAY, SIGNALS, nuisance_values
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


def noise_level(y: np.ndarray, floor_fraction: float) -> float:
    """Robust point-to-point noise (MAD of second differences / √6), floored at a fraction
    of the signal's range."""
    y = np.asarray(y, float)
    d2 = np.diff(y, 2)
    hf = 1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0) if len(d2) else 0.0
    span = float(np.ptp(y)) if len(y) else 0.0
    return float(max(hf, floor_fraction * span, 1e-12))


@dataclass
class Scores:
    """RMSE per signal in sensor space (pressure kPa gauge; flow L/min on the true-flow scale
    of the author's comparison, i.e. logged residual ÷ the author's gain for May trials;
    length mm)."""

    pressure_kPa: float
    flow_Lmin: float
    length_mm: float
    speed_mm_s: float = float("nan")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def beats(self, other: Scores) -> bool:
        return (
            self.pressure_kPa < other.pressure_kPa
            and self.flow_Lmin < other.flow_Lmin
            and self.length_mm < other.length_mm
        )


@dataclass
class FitProblem:
    """Data, model and free parameters of one fit."""

    trial: Any  # etid.trials.Trial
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
        )

    def exact_rows_batch(self, P: np.ndarray, t_start: float) -> np.ndarray:
        return exact.run_batch(
            P,
            self.model_options,
            self.options.dt_exact_s,
            self.n_steps(t_start),
            self.sample_steps(t_start),
        )

    def predictions(self, rows: np.ndarray, P_atm: float, nu: Mapping[str, float]) -> dict:
        """Sensor readings predicted from simulator rows and nuisance values."""
        return {
            "pressure": rows[:, exact.C_PSENS] - P_atm + nu["P_offset"],
            "flow": nu["flow_gain"] * rows[:, exact.C_FS],
            "length": rows[:, exact.C_L] + nu["L_offset"],
            "speed": rows[:, exact.C_LDOT],
        }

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
        Pg = rows[:, exact.C_PSENS] - P_atm
        f = rows[:, exact.C_FS]
        L = rows[:, exact.C_L]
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

    def reestimate_sigma(self, values: Mapping[str, float]) -> dict[str, float]:
        """Noise levels from the residuals of a fit (maximum likelihood with one unknown
        variance per signal), floored by the data's own noise estimate; updates the problem."""
        p = self.model_vector(values)
        nu = nuisance_values({k: v for k, v in values.items() if k in NUISANCE_NAMES})
        rows = self.exact_rows(p, nu["t_start"])
        rms = self.residual_rms(self.predictions(rows, p[MODEL_INDEX["Patm"]], nu))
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

    def scores(self, pred: Mapping[str, np.ndarray]) -> Scores:
        flow_scale = 1.0 / self.author_flow_gain / M3_S_PER_LPM
        rm = {s: float(np.sqrt(np.mean((pred[s] - self.y[s]) ** 2))) for s in SIGNALS}
        return Scores(
            rm["pressure"] / 1e3, rm["flow"] * flow_scale, rm["length"] * 1e3, rm["speed"] * 1e3
        )

    def evaluate(self, values: Mapping[str, float], profile: bool = True) -> tuple[float, dict]:
        """(cost, nuisance) of free values with the exact simulator."""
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
        cost = self.weighted_cost(self.predictions(rows, P_atm, nu))
        return (cost if np.isfinite(cost) else 1e30), nu

    def exact_scores(self, values: Mapping[str, float]) -> Scores:
        p = self.model_vector(values)
        nu = nuisance_values({k: v for k, v in values.items() if k in NUISANCE_NAMES})
        rows = self.exact_rows(p, nu["t_start"])
        return self.scores(self.predictions(rows, p[MODEL_INDEX["Patm"]], nu))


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
