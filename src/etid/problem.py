"""A fit problem: one trial, model options, which parameters are free, bounds, weights.

Like pyPESTO's ``Problem``: everything needed to evaluate a cost, but no optimiser. The same
problem is scored by the exact simulator (:meth:`FitProblem.exact_cost`, nuisance offsets and
gain profiled out in closed form) and fitted by multiple shooting (:mod:`etid.shooting`).

Decision variables are O(1): ``z = (value − offset)/typical`` (``log(value/typical)`` for
log-scaled parameters); reports are in physical units.
"""

from __future__ import annotations

import functools
import hashlib
import json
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
    PRESET_EVTMOD,
    ROLE_KNOWN,
    T,
)
from etid.errors import EtidError
from etid.model import exact
from etid.model.options import ModelOptions
from etid.parameter_sets import ParameterSet
from etid.params import BOUNDS_TABLE, BOUNDS_WIDE, MODEL_INDEX, NUISANCE_NAMES, REGISTRY
from etid.sensors import AUTHOR_FLOW_GAIN_MAY, nuisance_values
from etid.simulate import n_steps_for

DEFAULT_FREE = (
    "Psource",
    "Rsource",
    "ET_Res_ratio",
    "Kdrag",
    "K2drag",
    "PBA_static",
    "PHalt_dyn",
    "threshold_taper",
    "Tau_coulomb",
    "Lmax",
)
DEFAULT_NUISANCE = ("flow_gain", "P_offset", "L_offset", "t_start")
SIGNALS = ("pressure", "flow", "length", "speed")
"""Fitted signals: housing pressure, source flow, reel length and the reel's speed (the
lab's processed derivative of the reel length; weight 0 by default, see DEFAULT_WEIGHTS)."""
DEFAULT_WEIGHTS = {"pressure": 1.8, "flow": 1.0, "length": 2.0, "speed": 0.5}
"""Relative weights of the signals after their noise levels are re-estimated from the
residuals (each signal then counts ~1). Pressure ×1.8: plain least squares trades pressure
for length (the first probe on tube1_t2); length ×2: the flow carries the sensor's lag, which
the model lacks, and would otherwise pull the growth curve off. A deliberate choice."""
NOISE_FLOOR_FRACTION = 0.02
"""Noise level per signal = max(point-to-point noise, 2 % of the signal's range): the lab's
files are processed (smoothed), so their point-to-point noise is far below what any model
reaches, and would let one signal dominate."""


@dataclass(frozen=True)
class FitOptions:
    """Options of a fit (saved with every result; their hash decides when a refit is due)."""

    preset: str = PRESET_EVTMOD
    compartments: int = 2
    split: str | None = None
    bounds: str = BOUNDS_TABLE
    free: tuple[str, ...] = DEFAULT_FREE
    nuisance: tuple[str, ...] = DEFAULT_NUISANCE
    fixed: tuple[tuple[str, float], ...] = ()
    """Model parameters held at given values (over the rig's and the registry's), e.g. a
    source identified from the fixed-volume fills."""
    t_end_s: float = 8.0
    weights: tuple[tuple[str, float], ...] = tuple(DEFAULT_WEIGHTS.items())
    noise_floor_fraction: float = NOISE_FLOOR_FRACTION
    reweight: bool = True
    """After the first stage, set each signal's noise level to its residual RMS (maximum
    likelihood with unknown per-signal variances), so that no signal is traded away."""
    dt_exact_s: float = 2.5e-4
    seed: int = 0
    n_screen: int = 512
    n_starts: int = 4
    n_polish: int = 2
    """Nelder–Mead polishes from the best distinct candidates."""
    n_burst_starts: int = 6
    """Polishes started from the thresholds the data's bursts show (trials with ≥ 2 bursts)."""
    stages: tuple[tuple[float, float, float, int], ...] = (
        (3.0, 5e-3, 1e-2, 60),
        (1.0, 3e-3, 6e-3, 40),
        (0.3, 1.5e-3, 3.5e-3, 25),
    )
    """Continuation: (smoothing, mode time constant [s], max RK4 step [s], IPOPT iterations)
    per stage; RK4 steps resolve the mode time constant (step ≲ 2.5 τ_g)."""
    min_threshold_gap_Pa: float = 300.0
    prior_weight: float = 1e-2
    polish: bool = True
    polish_maxfev: int = 1000
    reference_start: bool = False
    """Also start from the author's hand-tuned set for the trial (off: fits use no hand tuning)."""

    def __post_init__(self) -> None:
        if self.compartments == 1 and "ET_Res_ratio" in self.free and self.preset == PRESET_EVTMOD:
            # one compartment in the reference's split: Rsource alone feeds it, the ratio has
            # no effect on the model and is not fitted (it would only echo its start value)
            object.__setattr__(self, "free", tuple(n for n in self.free if n != "ET_Res_ratio"))
        for n in self.free:
            if REGISTRY[n].role == "nuisance" or not REGISTRY[n].in_model:
                raise EtidError(f"free parameter {n!r}: expected a model parameter")
        for n, _ in self.fixed:
            if n in self.free or not REGISTRY[n].in_model:
                raise EtidError(f"fixed parameter {n!r}: expected a model parameter not free")
        for n in self.nuisance:
            if n not in NUISANCE_NAMES:
                raise EtidError(f"nuisance parameter {n!r}: expected one of {NUISANCE_NAMES}")
        if self.bounds not in (BOUNDS_TABLE, BOUNDS_WIDE):
            raise EtidError(f"bounds {self.bounds!r}: expected table or wide")
        if self.compartments not in (1, 2):
            raise EtidError(f"model {self.compartments!r}: expected one or two compartments")

    @classmethod
    def quick(cls, **overrides: Any) -> FitOptions:
        """A quick look (``--fast``, ``$ETID_FAST``): fewer screened points, starts, stages
        and polish evaluations."""
        kw: dict[str, Any] = dict(
            n_screen=128,
            n_starts=2,
            n_polish=1,
            polish_maxfev=300,
            stages=((3.0, 5e-3, 1e-2, 40), (1.0, 3e-3, 6e-3, 20)),
        )
        kw.update(overrides)
        return cls(**kw)

    @property
    def weight(self) -> dict[str, float]:
        return dict(self.weights)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["free"] = list(self.free)
        d["nuisance"] = list(self.nuisance)
        d["weights"] = dict(self.weights)
        d["fixed"] = dict(self.fixed)
        d["stages"] = [list(s) for s in self.stages]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FitOptions:
        d = dict(d)
        d["free"] = tuple(d.get("free", DEFAULT_FREE))
        d["nuisance"] = tuple(d.get("nuisance", DEFAULT_NUISANCE))
        d["weights"] = tuple(dict(d.get("weights", DEFAULT_WEIGHTS)).items())
        d["fixed"] = tuple((k, float(v)) for k, v in dict(d.get("fixed", {})).items())
        d["stages"] = tuple(tuple(s) for s in d.get("stages", cls().stages))
        return cls(**d)

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


@functools.lru_cache(maxsize=8)
def brake_torque_prior(friction: str | None) -> tuple[float, float] | None:
    """The prior range of the brake torque [N·m] for a friction setting
    (``experiments/rig.toml``, ``[brake_torque_prior]``), or None."""
    import tomllib

    from etid.paths import experiments_dir

    path = experiments_dir() / "rig.toml"
    try:
        table = tomllib.loads(path.read_text()).get("brake_torque_prior", {})
    except (OSError, tomllib.TOMLDecodeError):
        return None
    value = table.get(friction) if friction else None
    if value is None:
        return None
    lo, hi = (float(v) for v in value)
    if not (0 <= lo < hi):
        raise EtidError(f"{path}: brake_torque_prior.{friction} = {value!r}: expected [lo, hi]")
    return lo, hi


def is_start_stop(data: Any) -> bool:
    """At least two complete growth bursts in the reel speed (:func:`etid.initial.find_bursts`)."""
    from etid.initial import find_bursts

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
