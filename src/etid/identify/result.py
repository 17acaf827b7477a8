"""The identification of one fit, as saved (``fits/<trial>.identify.json``).

One file format with the fits (:class:`etid.fitting.result.SavedResult`: schema, version,
content checksum, atomic writes). It names the fit it started from by the fit's content
checksum, so a profile computed for the same fit and options is reused (resumable).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from etid.fitting.result import SavedResult
from etid.identify.local import LocalRecord
from etid.identify.profile import ProfileOptions, ProfileRecord
from etid.model.registry import REGISTRY

SCHEMA = "etid.identify"
SCHEMA_VERSION = 1


DT_IDENTIFY_S = 5e-5
"""The identification's exact-simulator step [s] (:attr:`IdentifyOptions.dt_exact_s`)."""


@dataclass(frozen=True)
class IdentifyOptions:
    """What an identification ran with (its digest decides when a profile is reused)."""

    params: tuple[str, ...] = ()
    """Parameters to profile (empty: every free parameter)."""
    nuisance: bool = False
    """Also profile the nuisance parameters."""
    refine_rounds: int = 4
    """Rounds (least squares + Nelder–Mead) refining the fit's optimum on the likelihood."""
    # how each profile is followed: ProfileOptions' defaults (see etid.identify.profile)
    max_points: int = ProfileOptions.max_points
    first_step_se: float = ProfileOptions.first_step_se
    min_step_se: float = ProfileOptions.min_step_se
    rounds: int = ProfileOptions.rounds
    trf_nfev: int = ProfileOptions.trf_nfev
    nm_maxfev: int = ProfileOptions.nm_maxfev
    dt_exact_s: float | None = DT_IDENTIFY_S
    """The exact simulator's step for the identification (None: the fit's). The default,
    finer than the fits' 0.25 ms, makes a threshold's switching grid five times finer: at the
    fits' step a pressure threshold moved by 1 Pa moves a switch by one step, and the χ² jumps
    by about the pointwise threshold, so the profiles of the thresholds are jagged at the scale
    of their own intervals (``benchmarks/results/identify_minstep.txt`` against
    ``identify_minstep_dt5.txt``)."""
    follow_simultaneous: bool = ProfileOptions.follow_simultaneous
    """Follow each side past the simultaneous threshold (else stop past the pointwise one;
    the simultaneous interval's ends are then open where it was not reached)."""
    smooth_check: bool = True
    """Check the exact simulator's sensitivities against the smooth model's derivatives."""
    pair: bool = False
    """Also the two-parameter profile of the most correlated pair of free parameters."""
    pair_points: int = 7

    def profile_options(self) -> ProfileOptions:
        return ProfileOptions(
            max_points=self.max_points,
            first_step_se=self.first_step_se,
            min_step_se=self.min_step_se,
            rounds=self.rounds,
            trf_nfev=self.trf_nfev,
            nm_maxfev=self.nm_maxfev,
            follow_simultaneous=self.follow_simultaneous,
        )

    @classmethod
    def reduced(cls, **kw: Any) -> IdentifyOptions:
        """Fewer, cheaper points, each side stopped past the pointwise threshold
        (``--reduced``: a batch of real trials on a shared machine)."""
        base = dict(
            refine_rounds=2, max_points=7, trf_nfev=6, nm_maxfev=150, follow_simultaneous=False
        )
        base.update(kw)
        return cls(**base)

    @classmethod
    def quick(cls, **kw: Any) -> IdentifyOptions:
        """A quick look (``--fast``, ``$ETID_FAST``): few points, short inner optimisations, at
        the fit's step."""
        base = dict(
            dt_exact_s=None,
            refine_rounds=1,
            max_points=4,
            trf_nfev=8,
            nm_maxfev=150,
            pair_points=3,
            smooth_check=False,
        )
        base.update(kw)
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["params"] = list(self.params)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> IdentifyOptions:
        d = dict(d)
        d["params"] = tuple(d.get("params", ()))
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})

    def profile_digest(self) -> str:
        """Digest of what shapes a profile (not which parameters are asked for)."""
        d = self.to_dict()
        for k in ("params", "nuisance", "pair", "pair_points", "smooth_check"):
            d.pop(k)
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class PairRecord:
    """A two-parameter profile: grid ``x`` × ``y`` of the pair, χ² at each (rows: y)."""

    names: list[str]
    x: list[float]
    y: list[float]
    chi2: list[list[float]]
    correlation: float
    wall_time_s: float


@dataclass
class IdentifyResult(SavedResult):
    """The identification of one fit (see :mod:`etid.identify`).

    ``fit_sha256`` is the fit file's content checksum and ``profile_digest`` that of the
    options shaping the profiles: together the key under which profiles are reused.
    ``chi2_fit`` is the likelihood's χ² at the fit's values, ``chi2_opt`` after the local
    refinement (values ``optimum``), ``chi2_ref`` the lowest χ² seen anywhere (profiles
    included; intervals are relative to it, at ``best``). ``noise``: the correction
    (:class:`etid.identify.noise.NoiseCorrection` as a dict); ``thresholds``; ``local``;
    ``profiles`` by parameter; ``pair`` the two-parameter profile when asked for."""

    SCHEMA: ClassVar[str] = SCHEMA
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    WHAT: ClassVar[str] = "etid identification"

    trial_id: str
    fit_file: str | None
    fit_sha256: str
    data_sha256: str
    options: dict[str, Any]
    profile_digest: str
    likelihood: str
    signals: list[str]
    sigma: dict[str, float]
    n_data: int
    estimated: list[str]
    bounds: dict[str, list[float]]
    fit_values: dict[str, float]
    chi2_fit: float
    optimum: dict[str, float]
    chi2_opt: float
    chi2_ref: float
    best: dict[str, float]
    noise: dict[str, Any]
    thresholds: dict[str, Any]
    local: LocalRecord | None
    profiles: dict[str, ProfileRecord] = field(default_factory=dict)
    pair: PairRecord | None = None
    refine_nfev: int = 0
    chi2_fit_ml: float = float("nan")
    """χ² of the fit's values at the re-estimated noise levels (comparable with ``chi2_ref``:
    the fit's point lies inside the corrected simultaneous region when the difference is below
    that threshold)."""
    restarts: int = 0
    """Times the profiles restarted from a lower point one of them found."""
    wall_time_s: float = 0.0
    cpu_time_s: float = 0.0
    """CPU time: the refinement and local analysis in this process plus every profile's."""
    version: dict[str, Any] = field(default_factory=dict)
    created: str = ""

    # ---- views ---------------------------------------------------------------------------
    def parameters(self) -> list[dict[str, Any]]:
        """The ``--json`` rows: name, value (at the reference minimum), ci95 (corrected
        pointwise; None for an open end), verdict, bounds; plus the naive and simultaneous
        intervals, jaggedness and the words."""
        from etid.identify.profile import plain_words

        out = []
        for n, rec in self.profiles.items():
            out.append(
                {
                    "name": n,
                    "value": float(self.best.get(n, rec.value_opt)),
                    "ci95": _ends(rec.ci.get("pointwise")),
                    "verdict": rec.verdict,
                    "bounds": [float(b) for b in rec.bounds],
                    "ci95_naive": _ends(rec.ci.get("pointwise_naive")),
                    "ci95_simultaneous": _ends(rec.ci.get("simultaneous")),
                    "jagged": bool(rec.jagged),
                    "missed_best": bool(rec.missed_best),
                    "unit": REGISTRY[n].unit,
                    "words": plain_words(rec, REGISTRY[n].unit),
                }
            )
        return out

    def correlation(self, names: list[str] | None = None) -> dict[str, dict[str, float | None]]:
        """The local correlation matrix as {name: {name: r}} (None where undetermined)."""
        if self.local is None:
            return {}
        C = np.asarray(self.local.correlation, float)
        idx = {n: i for i, n in enumerate(self.local.names)}
        keep = [n for n in (names or self.local.names) if n in idx]
        return {a: {b: _num(C[idx[a], idx[b]]) for b in keep} for a in keep}

    def machine_summary(self, wall_s: float | None = None) -> dict[str, Any]:
        """Exactly the issue's ``--json`` schema (extra keys inside parameter rows)."""
        rows = self.parameters()
        return {
            "trial": self.trial_id,
            "parameters": [
                {k: r[k] for k in ("name", "value", "ci95", "verdict", "bounds")} for r in rows
            ],
            "correlation": self.correlation([r["name"] for r in rows]),
            "wall_s": float(self.wall_time_s if wall_s is None else wall_s),
        }


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _ends(ci: list[float | None] | None) -> list[float | None]:
    if not ci:
        return [None, None]
    return [_num(v) if v is not None else None for v in ci]
