"""Fit results on disk (``fits/<trial>.json``).

On-disk format of a fit (JSON, ``schema = "etid.fit"``): the attributes of :class:`FitResult`,
SI units for every parameter (``units`` names them), NaN written as null, written atomically.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from etid._io import atomic_write_text, jsonable
from etid.errors import EtidError

SCHEMA = "etid.fit"
SCHEMA_VERSION = 1


@dataclass
class FitResult:
    """One fitted trial (pyPESTO-style result: values, status, provenance).

    Attributes: ``trial_id``; ``data_sha256`` and ``data_file`` of the recording;
    ``window_s`` the fitted time window; ``preset`` and ``model_options`` of the model;
    ``fit_options`` (see :class:`etid.problem.FitOptions`); ``parameters`` every model
    parameter used, SI units; ``free`` the fitted ones; ``nuisance`` the sensor parameters;
    ``bounds`` and ``at_bounds`` ("lower"/"upper" for a free parameter that ended on a bound);
    ``rmse`` per-signal RMSE (pressure kPa, flow L/min on the author's true-flow scale,
    length mm) of the smooth model, of the exact simulator before and after the polish, and of
    the author's hand-tuned set where one exists; ``cost``; ``sigma`` the noise levels;
    ``solver`` (status, iterations, stages, starts, screen, polish); ``wall_time_s``;
    ``version`` (etid version, git commit); ``created``; ``covariance`` (None until the
    identifiability analysis fills it).
    """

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
    rmse: dict[str, dict[str, float]]
    cost: dict[str, float]
    sigma: dict[str, float]
    solver: dict[str, Any]
    wall_time_s: float
    version: dict[str, Any]
    created: str
    covariance: list[list[float]] | None = None
    weights: dict[str, float] = field(default_factory=dict)
    schema: str = SCHEMA
    schema_version: int = SCHEMA_VERSION
    units: dict[str, str] = field(default_factory=dict)

    def parameter_set(self):
        from etid.model.options import ModelOptions
        from etid.parameter_sets import ParameterSet

        opts = ModelOptions.from_dict(self.model_options)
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

    def options(self):
        from etid.model.options import ModelOptions

        return ModelOptions.from_dict(self.model_options)

    def summary(self) -> str:
        """A text report in the spirit of lmfit's fit report."""
        from etid.model.registry import REGISTRY

        lines = [
            f"[[etid fit: {self.trial_id}]]",
            f"  data      {self.data_file or '(synthetic)'}  sha256 {self.data_sha256[:12]}…",
            f"  window    {self.window_s[0]:.3f} – {self.window_s[1]:.3f} s",
            f"  model     {self.model_options.get('compartments')}-compartment, split "
            f"{self.model_options.get('split')}, preset {self.preset}",
            f"  solver    {self.solver.get('summary', '')}",
            f"  wall time {self.wall_time_s:.1f} s",
            "[[free parameters]]",
        ]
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
            lines.append(
                f"  {k:16s} {r['pressure_kPa']:7.3f} {r['flow_Lmin']:7.3f} {r['length_mm']:8.2f}"
            )
        lines.append(
            f"[[version]] etid {self.version.get('etid_version')} commit "
            f"{(self.version.get('git_commit') or 'unknown')[:12]}"
        )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["window_s"] = list(self.window_s)
        return jsonable(d)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FitResult:
        if d.get("schema") != SCHEMA:
            raise EtidError(f"not an etid fit (schema {d.get('schema')!r}, expected {SCHEMA!r})")
        if int(d.get("schema_version", 0)) > SCHEMA_VERSION:
            raise EtidError(
                f"fit schema version {d.get('schema_version')} is newer than this "
                f"etid understands ({SCHEMA_VERSION})"
            )
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw["window_s"] = tuple(kw["window_s"])
        return cls(**kw)

    def save(self, path: str | Path) -> Path:
        """Write as JSON, atomically."""
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> FitResult:
        path = Path(path)
        if not path.is_file():
            raise EtidError(f"{path}: fit file not found")
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise EtidError(f"{path}: not valid JSON ({exc})") from None
        try:
            return cls.from_dict(d)
        except (KeyError, TypeError) as exc:
            raise EtidError(f"{path}: incomplete etid fit ({exc})") from None
