"""Results of fits, typed, and their files (``fits/<trial>.json``).

Every record of a fit is a dataclass — the screen, each start, each continuation stage, the
polish, the solver summary, the RMSE per signal — and becomes a dict only when saved. Saved
results share one file format (:class:`SavedResult`): JSON with a ``schema`` name and
``schema_version``, SI units, NaN written as null, a sha256 of the content (a file edited by
hand is refused), written atomically.

>>> from etid.fitting.result import Scores
>>> Scores(0.5, 0.8, 12.0).beats(Scores(0.6, 0.9, 13.0))
True
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
import typing
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import pandas as pd

from etid._io import atomic_write_text, jsonable, read_json
from etid.errors import EtidError

R = TypeVar("R", bound="SavedResult")


# ---- dataclass records <-> JSON ----------------------------------------------------------------
def _convert(tp: Any, value: Any, where: str) -> Any:
    """``value`` (from JSON) as type ``tp``: nested records, lists and dicts of them, arrays."""
    if value is None:
        return math.nan if tp is float else None  # NaN is written as null
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, where) if len(inner) == 1 else value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise EtidError(f"{where}: {value!r} (expected an object)")
        return record_from_dict(tp, value, where)
    if origin is list and args:
        if not isinstance(value, list):
            raise EtidError(f"{where}: {value!r} (expected a list)")
        return [_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise EtidError(f"{where}: {value!r} (expected a list)")
        if len(args) == 2 and args[1] is not Ellipsis:
            if len(value) != 2:
                raise EtidError(f"{where}: {value!r} (expected 2 values)")
            return tuple(
                _convert(a, v, f"{where}[{i}]")
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            )
        return tuple(value)
    if origin is dict and len(args) == 2:
        if not isinstance(value, dict):
            raise EtidError(f"{where}: {value!r} (expected an object)")
        return {k: _convert(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise EtidError(f"{where}: {value!r} (expected a number)")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise EtidError(f"{where}: {value!r} (expected an integer)")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise EtidError(f"{where}: {value!r} (expected text)")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise EtidError(f"{where}: {value!r} (expected true or false)")
        return value
    if tp is np.ndarray:
        return np.asarray([np.nan if v is None else v for v in value])
    if tp is pd.DataFrame:
        return pd.DataFrame(value["data"], index=value["index"], columns=value["columns"])
    return value


def record_from_dict(cls: type, d: dict[str, Any], where: str = "") -> Any:
    """A dataclass ``cls`` from its dict: nested records rebuilt, unknown keys ignored, a
    missing field or a value of the wrong kind an :class:`EtidError` naming the field."""
    hints = typing.get_type_hints(cls)
    kw = {}
    for f in fields(cls):
        if not f.init:
            continue
        name = f"{where}.{f.name}" if where else f.name
        if f.name not in d:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise EtidError(f"{name} missing (expected a value: incomplete file)")
            continue
        kw[f.name] = _convert(hints[f.name], d[f.name], name)
    return cls(**kw)


def record_to_dict(record: Any) -> dict[str, Any]:
    """A record as JSON-ready values (arrays as lists, DataFrames split, NaN as None)."""

    def conv(x: Any) -> Any:
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            return {f.name: conv(getattr(x, f.name)) for f in fields(x)}
        if isinstance(x, pd.DataFrame):
            return {
                "index": [str(i) for i in x.index],
                "columns": [str(c) for c in x.columns],
                "data": x.to_numpy().tolist(),
            }
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [conv(v) for v in x]
        return x

    return jsonable(conv(record))


def _content_sha256(d: dict[str, Any]) -> str:
    body = {k: v for k, v in d.items() if k != "content_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


class SavedResult:
    """What every saved result shares: ``schema``, ``schema_version``, a content checksum,
    ``to_dict``/``from_dict``, atomic ``save`` and a ``load`` that refuses foreign, newer or
    hand-edited files in one line."""

    SCHEMA: ClassVar[str]
    SCHEMA_VERSION: ClassVar[int]
    WHAT: ClassVar[str] = "etid result"

    def to_dict(self) -> dict[str, Any]:
        d = {"schema": self.SCHEMA, "schema_version": self.SCHEMA_VERSION}
        d.update(record_to_dict(self))
        d["content_sha256"] = _content_sha256(d)
        return d

    @classmethod
    def from_dict(cls: type[R], d: dict[str, Any], where: str = "") -> R:
        where = where or cls.WHAT
        if not isinstance(d, dict) or d.get("schema") != cls.SCHEMA:
            got = d.get("schema") if isinstance(d, dict) else type(d).__name__
            raise EtidError(f"{where}: not an {cls.WHAT} (schema {got!r}, expected {cls.SCHEMA!r})")
        version = d.get("schema_version")
        if not isinstance(version, int) or version > cls.SCHEMA_VERSION:
            raise EtidError(
                f"{where}: schema version {version!r} (expected at most {cls.SCHEMA_VERSION}, "
                "what this etid understands)"
            )
        if "content_sha256" in d and d["content_sha256"] != _content_sha256(d):
            raise EtidError(
                f"{where}: content does not match its checksum (edited after it was written; "
                "expected the file as etid saved it: refit to regenerate it)"
            )
        try:
            result = record_from_dict(cls, cls._upgrade(d, version))
            result._validate()
        except EtidError as exc:
            raise EtidError(f"{where}: {exc}") from None
        return result

    @classmethod
    def _upgrade(cls, d: dict[str, Any], version: int) -> dict[str, Any]:
        """A document of an older schema version in the current shape."""
        return d

    def _validate(self) -> None:
        """What the record's types cannot say (a subclass raises an EtidError naming the
        field): every consumer of a loaded result may then rely on it."""
        return None

    def save(self, path: str | Path) -> Path:
        """Write as JSON, atomically."""
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls: type[R], path: str | Path) -> R:
        return cls.from_dict(read_json(path, cls.WHAT), str(path))


# ---- records of a fit --------------------------------------------------------------------------
@dataclass
class Scores:
    """RMSE per signal in sensor space (pressure kPa gauge; flow L/min on the true-flow scale
    of the author's comparison, i.e. logged residual ÷ the author's gain for May trials;
    length mm; speed mm/s)."""

    pressure_kPa: float
    flow_Lmin: float
    length_mm: float
    speed_mm_s: float = float("nan")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def beats(self, other: Scores) -> bool:
        """Lower error on pressure, flow and length."""
        return (
            self.pressure_kPa < other.pressure_kPa
            and self.flow_Lmin < other.flow_Lmin
            and self.length_mm < other.length_mm
        )

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.pressure_kPa, self.flow_Lmin, self.length_mm))


@dataclass
class ScreenRecord:
    """The Latin-hypercube screen on the exact simulator."""

    n: int
    best_cost: float
    wall_time_s: float


@dataclass
class StartRecord:
    """One multiple-shooting start at the coarsest smoothing."""

    start: int
    nodes_from: str
    status: str
    iterations: int
    smooth_cost: float
    exact_cost: float
    wall_time_s: float


@dataclass
class StageRecord:
    """One continuation stage (IPOPT at one smoothing), scored on the exact simulator."""

    smoothing: float
    mode_time_constant_s: float
    status: str
    success: bool
    iterations: int
    smooth_cost: float
    exact_cost: float
    build_time_s: float
    wall_time_s: float


@dataclass
class PolishRecord:
    """The best of the Nelder–Mead polishes on the exact simulator."""

    cost: float
    nfev: int
    message: str
    wall_time_s: float
    n_starts: int = 1


@dataclass
class RunRecord:
    """One independent run of the global search (:func:`etid.fitting.optimum.one_run`):
    ``J`` where it ended, ``start_J`` at its start on the exact simulator at the fit's step,
    ``stages`` J after each of its stages (screen, forced, thresholds or coarse, local; own
    where it was refined by its own switching)."""

    J: float
    start_J: float
    nfev: int
    wall_time_s: float
    stages: dict[str, float] = field(default_factory=dict)


@dataclass
class OptimumRecord:
    """The global search on the exact simulator (:mod:`etid.fitting.optimum`) and its verdict.

    ``J`` the best profiled negative log-likelihood (½ Σ_s w_s log mean r_s²), ``J_shooting``
    that of the multiple-shooting result; ``runs``; ``n_agree`` runs ended within the
    agreement tolerance of the best; ``reached`` whether the optimum is taken as reached (at
    least two independent runs agree); ``events`` the switching events read off the reel;
    ``noise_ratio`` each fitted signal's residual RMS over the data's own point-to-point noise
    (:mod:`etid.fitting.noise`) at the result; ``verdict`` in words."""

    J: float
    J_shooting: float
    runs: list[RunRecord]
    n_runs: int
    n_agree: int
    reached: bool
    nfev: int
    wall_time_s: float
    verdict: str
    events: int = 0
    noise_ratio: dict[str, float] = field(default_factory=dict)


@dataclass
class SolverRecord:
    """How the optimum was reached: the screen, the starts, the stages and the polish."""

    summary: str
    status: str
    iterations: int
    screen: ScreenRecord
    starts: list[StartRecord] = field(default_factory=list)
    stages: list[StageRecord] = field(default_factory=list)
    polish: PolishRecord | None = None
    optimum: OptimumRecord | None = None


@dataclass
class Costs:
    """Weighted least-squares cost of the result: smooth model and exact simulator."""

    smooth: float
    exact: float


SCHEMA = "etid.fit"
SCHEMA_VERSION = 2


@dataclass
class FitResult(SavedResult):
    """One fitted trial (pyPESTO-style result: values, status, statistics, provenance).

    Attributes: ``trial_id``; ``data_sha256`` and ``data_file`` of the recording;
    ``window_s`` the fitted time window; ``preset`` and ``model_options`` of the model;
    ``fit_options`` (see :class:`etid.fitting.options.FitOptions`); ``parameters`` every model
    parameter used, SI units; ``free`` the fitted ones; ``nuisance`` the sensor parameters;
    ``bounds`` and ``at_bounds`` ("lower"/"upper" for a parameter that ended on a bound);
    ``rmse`` per-signal :class:`Scores` of the smooth model, of the exact simulator before and
    after the polish, and of the author's hand-tuned set where one exists; ``cost``;
    ``sigma`` the noise levels [SI]; ``weights``; ``solver`` (:class:`SolverRecord`);
    ``wall_time_s``; ``version`` (etid version, git commit); ``created``.

    Statistics, lmfit-style, of the exact simulator at the result: ``n_data`` samples in
    the fitted signals, ``n_free`` decision variables (free + fitted nuisance), ``chi2`` =
    Σ((y − ŷ)/σ)² over those samples with the noise levels ``sigma``, ``aic`` and ``bic``
    from the Gaussian log-likelihood at those σ (−2 ln L = χ² + Σ N_s ln 2πσ_s²; + 2k,
    + k ln n). They treat samples as independent: the residuals of real trials are
    correlated in time, so these statistics overstate the information (the identification
    corrects for it). ``covariance`` (None until computed) with ``covariance_names``.
    """

    SCHEMA: ClassVar[str] = SCHEMA
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    WHAT: ClassVar[str] = "etid fit"

    trial_id: str
    data_sha256: str
    data_file: str | None
    window_s: tuple[float, float]
    preset: str
    model_options: dict[str, Any]
    fit_options: dict[str, Any]
    parameters: dict[str, float]
    free: list[str]
    nuisance: dict[str, float]
    bounds: dict[str, list[float]]
    at_bounds: dict[str, str]
    rmse: dict[str, Scores]
    cost: Costs
    sigma: dict[str, float]
    solver: SolverRecord
    wall_time_s: float
    version: dict[str, Any]
    created: str
    n_data: int | None = None
    n_free: int | None = None
    chi2: float | None = None
    aic: float | None = None
    bic: float | None = None
    covariance: list[list[float]] | None = None
    covariance_names: list[str] | None = None
    weights: dict[str, float] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)

    def parameter_set(self):  # -> ParameterSet (imported lazily: parameter sets sit above)
        """The fitted parameters as a :class:`~etid.parameter_sets.ParameterSet`."""
        from etid.parameter_sets import ParameterSet

        opts = self.options()
        structure = {
            "compartments": opts.compartments,
            "split": opts.split,
            "radius_profile": opts.radius_profile,
        }
        return ParameterSet(
            dict(self.parameters),
            name=f"etid fit {self.trial_id}",
            source=f"etid fit of {self.trial_id} ({self.created})",
            structure=structure,
        )

    def options(self):  # -> ModelOptions
        """The model options the fit ran with."""
        from etid.model.options import ModelOptions

        return ModelOptions.from_dict(self.model_options)

    @property
    def values(self) -> dict[str, float]:
        """The decision values: free parameters and nuisance values."""
        return {**{n: self.parameters[n] for n in self.free}, **self.nuisance}

    def summary(self) -> str:
        """A text report in the spirit of lmfit's fit report."""
        from etid.model.registry import REGISTRY

        lines = [
            f"[[etid fit: {self.trial_id}]]",
            f"  data      {self.data_file or self._unnamed_data()}  sha256 "
            f"{self.data_sha256[:12]}…",
            f"  window    {self.window_s[0]:.3f} – {self.window_s[1]:.3f} s",
            f"  model     {self.model_options.get('compartments')}-compartment, split "
            f"{self.model_options.get('split')}, preset {self.preset}",
            f"  solver    {self.solver.summary}",
            f"  wall time {self.wall_time_s:.1f} s",
        ]
        if self.solver.optimum is not None:
            lines.append(f"  optimum   {self.solver.optimum.verdict}")
        if self.n_data is not None and self.chi2 is not None:
            lines.append(
                f"  data      {self.n_data} samples, {self.n_free} variables, χ² {self.chi2:.4g}, "
                f"AIC {self.aic:.4g}, BIC {self.bic:.4g}"
            )
        lines.append("[[free parameters]]")
        for n in self.free:
            p = REGISTRY[n]
            flag = f"  AT {self.at_bounds[n].upper()} BOUND" if n in self.at_bounds else ""
            lo, hi = self.bounds.get(n, [np.nan, np.nan])
            lines.append(
                f"  {n:16s} = {self.parameters[n]:<12.6g} {p.unit:8s} [{lo:.4g}, {hi:.4g}]{flag}"
            )
        lines.append("[[nuisance]]")
        for n, v in self.nuisance.items():
            flag = f"  AT {self.at_bounds[n].upper()} BOUND" if n in self.at_bounds else ""
            lines.append(f"  {n:16s} = {v:<12.6g} {REGISTRY[n].unit}{flag}")
        lines.append("[[RMSE: pressure kPa, flow L/min, length mm]]")
        for k, r in self.rmse.items():
            lines.append(f"  {k:16s} {r.pressure_kPa:7.3f} {r.flow_Lmin:7.3f} {r.length_mm:8.2f}")
        lines.append(
            f"[[version]] etid {self.version.get('etid_version')} commit "
            f"{(self.version.get('git_commit') or 'unknown')[:12]}"
        )
        return "\n".join(lines)

    def _unnamed_data(self) -> str:
        """What the data were when no lab file is named: a user's file or a synthetic trial."""
        from etid.data.manifest import USER_ID_PREFIX

        return "(a user's file)" if self.trial_id.startswith(USER_ID_PREFIX) else "(synthetic)"

    @classmethod
    def _upgrade(cls, d: dict[str, Any], version: int) -> dict[str, Any]:
        # version 1 had the same records as plain dicts; nothing to rename
        return d

    def _validate(self) -> None:
        """The exact simulator's scores are present, every value is a parameter of the
        registry inside its physical domain, the free ones are among them, the window is
        ordered."""
        from etid.model.registry import REGISTRY, check_value

        if not self.trial_id:
            raise EtidError("trial_id: empty (expected the trial's id)")
        if "exact" not in self.rmse:
            raise EtidError(
                f"rmse: {sorted(self.rmse)!r} has no 'exact' scores (expected the exact "
                "simulator's RMSE per signal)"
            )
        for group in ("parameters", "nuisance"):
            for name, value in getattr(self, group).items():
                if name not in REGISTRY:
                    raise EtidError(f"{group}.{name}: not a parameter of the registry")
                check_value(name, value, where=f"{group}: ")
        missing = [n for n in self.free if n not in self.parameters]
        if missing:
            raise EtidError(f"free: {missing[0]!r} has no value in parameters")
        t0, t1 = self.window_s
        if not (math.isfinite(t0) and math.isfinite(t1) and t0 < t1):
            raise EtidError(f"window_s: {list(self.window_s)!r} (expected [start, end] in s)")
