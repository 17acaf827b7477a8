"""The lab's recordings: the trial manifest, reading the lab's CSV format, and validation.

A *trial* is one recorded run of the rig. :func:`load_trial` finds a trial of the manifest
(``experiments/trials.toml``) by id, alias or hash and reads its file from the data folder;
:func:`read_recording` reads any CSV in the lab's format. Both return a :class:`Trial` whose
``data`` is a tidy, SI-unit table with the columns :data:`etid.constants.TRIAL_COLUMNS`:

==================  ======================  ==============================================
column              from the lab's column   conversion
==================  ======================  ==============================================
``t_s``             ``time_sec``            s
``P_gauge_Pa``      ``press_psi_1``         psi gauge × ``PA_PER_PSI`` → Pa gauge
``flow_m3_s``       ``flow_lpm_1``          L/min × ``M3_S_PER_LPM`` → m³/s, *as logged*
``L_reel_m``        ``reel_lin_mm_1``       mm / 1000 → m
``L_dot_reel_m_s``  ``reel_lin_mm_2``       mm/s / 1000 → m/s (NaN if the column is absent)
``tip_m``           ``tof_pos_mm_1``        mm / 1000 → m (NaN if the column is absent)
``theta_reel_rad``  ``reel_radians_1``      rad (NaN if the column is absent)
==================  ======================  ==============================================

The flow is never rescaled on loading (the May 2024 files read about ten times low; the fit
estimates the sensor gain within ``TrialInfo.flow_gain_prior``). Every problem with a file
is raised as a one-line :class:`~etid.errors.EtidError`
``<file name>: <where> <what> (expected <what>)``.
"""

from __future__ import annotations

import csv
import difflib
import functools
import hashlib
import io
import json
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from etid import paths
from etid.constants import (
    DEMO_TRIAL,
    FLOW,
    KIND_EVERSION,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    PA_PER_PSI,
    RAW_NUMERIC_COLUMNS,
    RAW_TEXT_COLUMNS,
    THETA_REEL,
    TIP,
    TRIAL_COLUMNS,
    T,
)
from etid.errors import EtidError

__all__ = [
    "Trial",
    "TrialInfo",
    "check_recording",
    "data_sha256",
    "load_manifest",
    "load_rig",
    "load_trial",
    "read_recording",
    "resolve_trial_id",
    "trials_table",
]

# ---- local constants -------------------------------------------------------------------------
REQUIRED_COLUMNS = ("time_sec", "press_psi_1", "flow_lpm_1", "reel_lin_mm_1")
"""Columns a recording must have."""

OPTIONAL_COLUMNS = ("reel_lin_mm_2", "tof_pos_mm_1", "reel_radians_1", "supply_psi")
"""Columns that are used when present (and then must hold finite numbers)."""

MIN_SAMPLES = 10
"""Fewest samples a recording may have."""

MAX_ABS_PSI = 60.0
"""Largest plausible |gauge pressure| of the rig, psi; larger values are taken as Pa or kPa."""

MIN_GAUGE_PSI = -3.0
"""Lowest plausible gauge pressure, psi (the housing never runs at a vacuum)."""

MIN_ABSOLUTE_PSI = 13.0
"""A pressure column that never drops below this (psi) looks like absolute, not gauge."""

MAX_ABS_LPM = 500.0
"""Largest plausible |flow|, L/min (the sensors read 0-20 L/min)."""

MAX_SECONDS = 600.0
"""A recording longer than this, with a mean interval above 1, is taken as milliseconds."""

MAX_METRES_MM = 3.0
"""A moving reel length whose |values| and range stay below this looks like metres, not mm."""

USER_FLOW_GAIN_PRIOR = (0.03, 3.0)
"""Prior range of the flow-sensor gain for a recording that is not in the manifest."""

USER_FLOW_LOGGING = "unknown (user file): gain fitted"
USER_CAMPAIGN = "user"

_EXPECTED_HEADER = "the lab's CSV header: " + ", ".join(REQUIRED_COLUMNS) + ", ..."
_KNOWN_COLUMNS = frozenset(RAW_NUMERIC_COLUMNS) | frozenset(RAW_TEXT_COLUMNS)
_NA_WORDS = frozenset({"nan", "-nan", "+nan", "na", "n/a", "null", "none", "#n/a"})


# ---- the manifest ------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrialInfo:
    """What is known about a trial besides its samples (one entry of ``trials.toml``).

    Attributes:
        id: stable trial id (``tube1_t4``), or the file stem for a user file.
        file: path of the recording relative to the data folder; None for user and
            synthetic trials.
        hash: the 8-character trial id of the file name (always a string: ``15g42423``).
        kind: ``eversion``, ``fixed-volume`` or ``synthetic``.
        campaign: recording campaign (``2024-05``, ``2024-07-23``; ``user`` for user files).
        tube, trial: tube and trial number as in today's file names (None if unknown).
        inertia, friction: reel inertia and brake setting (``lo``/``med``/``hi``; None if
            unknown).
        supply_psi: regulator supply pressure, psi gauge (None if unknown).
        flow_logging: how the flow column was logged (a note; flow is never rescaled).
        flow_gain_prior: [low, high] prior range of the flow-sensor gain
            (logged flow / true source flow), dimensionless.
        reference_set: the author's hand-tuned parameter set for this trial, if any.
        reference_set_jul23: the author's July 2023 refit set, if any.
        meta: path of the rig's ``*_meta.json`` relative to the data folder, if any.
        aliases: other names the trial goes by (figure captions, the hash).
    """

    id: str
    file: str | None
    hash: str
    kind: str
    campaign: str
    tube: int | None
    trial: int | None
    inertia: str | None
    friction: str | None
    supply_psi: float | None
    flow_logging: str
    flow_gain_prior: tuple[float, float]
    reference_set: int | None = None
    reference_set_jul23: int | None = None
    meta: str | None = None
    aliases: tuple[str, ...] = ()


def _manifest_path() -> Path:
    return paths.experiments_dir() / "trials.toml"


def _rig_path() -> Path:
    return paths.experiments_dir() / "rig.toml"


def _field(
    entry: Mapping[str, Any],
    key: str,
    types: type | tuple[type, ...],
    where: str,
    *,
    required: bool = True,
) -> Any:
    """One field of a manifest entry, type-checked (bool never passes as a number)."""
    if key not in entry:
        if required:
            raise EtidError(f"trials.toml: {where}.{key} missing (expected a value)")
        return None
    value = entry[key]
    names = types if isinstance(types, tuple) else (types,)
    if isinstance(value, bool) and bool not in names:
        value_ok = False
    else:
        value_ok = isinstance(value, types)
    if not value_ok:
        expected = " or ".join(t.__name__ for t in names)
        raise EtidError(f"trials.toml: {where}.{key} = {value!r} (expected {expected})")
    return value


def _parse_entry(tid: str, entry: Any) -> TrialInfo:
    where = f"trials.{tid}"
    if not isinstance(entry, dict):
        raise EtidError(f"trials.toml: {where} is not a table (expected [trials.{tid}])")
    prior = _field(entry, "flow_gain_prior", list, where)
    if (
        len(prior) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in prior)
        or not 0 < prior[0] < prior[1]
    ):
        raise EtidError(
            f"trials.toml: {where}.flow_gain_prior = {prior!r} (expected [low, high] with "
            "0 < low < high)"
        )
    aliases = _field(entry, "aliases", list, where, required=False) or []
    if not all(isinstance(a, str) for a in aliases):
        raise EtidError(f"trials.toml: {where}.aliases = {aliases!r} (expected strings)")
    supply = _field(entry, "supply_psi", (int, float), where, required=False)
    return TrialInfo(
        id=tid,
        file=_field(entry, "file", str, where),
        hash=_field(entry, "hash", str, where),
        kind=_field(entry, "kind", str, where),
        campaign=_field(entry, "campaign", str, where),
        tube=_field(entry, "tube", int, where, required=False),
        trial=_field(entry, "trial", int, where, required=False),
        inertia=_field(entry, "inertia", str, where, required=False),
        friction=_field(entry, "friction", str, where, required=False),
        supply_psi=None if supply is None else float(supply),
        flow_logging=_field(entry, "flow_logging", str, where),
        flow_gain_prior=(float(prior[0]), float(prior[1])),
        reference_set=_field(entry, "reference_set", int, where, required=False),
        reference_set_jul23=_field(entry, "reference_set_jul23", int, where, required=False),
        meta=_field(entry, "meta", str, where, required=False),
        aliases=tuple(aliases),
    )


@functools.cache
def _read_manifest(path: Path) -> dict[str, TrialInfo]:
    try:
        with path.open("rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise EtidError(
            f"trials.toml: not found at {path} (expected the trial manifest in experiments/)"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise EtidError(f"trials.toml: not valid TOML: {exc} (expected the manifest)") from None
    table = doc.get("trials")
    if not isinstance(table, dict) or not table:
        raise EtidError("trials.toml: no [trials.<id>] tables (expected at least one trial)")
    if DEMO_TRIAL in table:
        raise EtidError(f"trials.toml: trial id '{DEMO_TRIAL}' is reserved (expected another)")
    return {tid: _parse_entry(tid, entry) for tid, entry in table.items()}


def load_manifest() -> dict[str, TrialInfo]:
    """The lab's recorded runs from ``experiments/trials.toml``, by trial id (cached).

    Returns a new dict each call; the :class:`TrialInfo` values are immutable.
    """
    return dict(_read_manifest(_manifest_path()))


def trials_table() -> pd.DataFrame:
    """One row per manifest trial, for display (``etid trials``).

    Columns: id, hash, kind, tube, trial, inertia, friction, supply_psi (psi gauge),
    flow_gain_prior (low, high), reference_set, aliases (``; ``-joined), file.
    """
    rows = [
        {
            "id": info.id,
            "hash": info.hash,
            "kind": info.kind,
            "tube": info.tube,
            "trial": info.trial,
            "inertia": info.inertia,
            "friction": info.friction,
            "supply_psi": info.supply_psi,
            "flow_gain_prior": info.flow_gain_prior,
            "reference_set": info.reference_set,
            "aliases": "; ".join(a for a in info.aliases if a != info.hash),
            "file": info.file,
        }
        for info in load_manifest().values()
    ]
    table = pd.DataFrame(rows)
    for col in ("tube", "trial", "reference_set"):
        table[col] = table[col].astype("Int64")
    table["supply_psi"] = table["supply_psi"].astype("float64")
    return table


def _norm(name: str) -> str:
    """Case-folded name with runs of whitespace collapsed to one space."""
    return " ".join(str(name).split()).casefold()


def _squash(name: str) -> str:
    """Case-folded name without any whitespace."""
    return "".join(str(name).split()).casefold()


@functools.cache
def _lookup_tables(path: Path) -> tuple[dict[str, str], dict[str, str]]:
    """Name → id, for whitespace-normalised and for whitespace-free names."""
    normal: dict[str, str] = {}
    squashed: dict[str, str] = {}
    ambiguous: set[str] = set()
    for tid, info in _read_manifest(path).items():
        names = {tid, info.hash, *info.aliases}
        if info.file:
            names |= {Path(info.file).name, Path(info.file).stem}
        for name in names:
            key = _norm(name)
            if normal.get(key, tid) != tid:
                raise EtidError(
                    f"trials.toml: name '{name}' of trial {tid} also names trial "
                    f"{normal[key]} (expected unique ids, hashes and aliases)"
                )
            normal[key] = tid
            sq = _squash(name)
            if squashed.get(sq, tid) != tid:
                ambiguous.add(sq)
            squashed[sq] = tid
    for sq in ambiguous:
        del squashed[sq]
    normal[_norm(DEMO_TRIAL)] = DEMO_TRIAL
    return normal, squashed


def _find_trial_id(name: str) -> str | None:
    manifest = _read_manifest(_manifest_path())
    if name in manifest or name == DEMO_TRIAL:
        return name
    normal, squashed = _lookup_tables(_manifest_path())
    return normal.get(_norm(name)) or squashed.get(_squash(name))


def resolve_trial_id(name: str) -> str:
    """The manifest id (or ``demo``) for an id, hash, alias or file name of a trial.

    Matching is exact for ids, and case-insensitive with whitespace normalised for
    everything else: ``"Tube 1, Trial 2 (hi inertia, hi friction)"`` and ``"15g42423"``
    both give ``"tube1_t4"``.

    Raises:
        EtidError: the name matches no trial (the message lists the ids).
    """
    tid = _find_trial_id(name)
    if tid is None:
        ids = ", ".join([*_read_manifest(_manifest_path()), DEMO_TRIAL])
        raise EtidError(
            f"unknown trial {name!r}: expected one of {ids} (or a hash or alias listed by "
            "`etid trials`)"
        )
    return tid


# ---- rig descriptions ----------------------------------------------------------------------
def load_rig(path: str | Path) -> dict[str, float]:
    """Known rig parameters from a rig description file, {name: value in SI units}.

    ``.toml``: the ``[known]`` table (like ``experiments/rig.toml``; other tables are
    ignored). ``.json``: an object with a ``"known"`` object, or a flat object of
    ``name: number`` (string ``name``/``description`` entries are skipped). Values must be
    finite numbers; the parameter names are checked later by the parameter registry.

    Raises:
        EtidError: file missing or unreadable, unsupported type, or a bad value (the
            message names the file and the key).
    """
    path = Path(path)
    fname = path.name
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise EtidError(
            f"{fname}: unsupported rig file type '{path.suffix}' (expected .toml or .json)"
        )
    if not path.is_file():
        raise EtidError(f"{fname}: not found at {path} (expected a rig description file)")
    prefix = ""
    try:
        if suffix == ".toml":
            with path.open("rb") as fh:
                doc: Any = tomllib.load(fh)
            if not isinstance(doc.get("known"), dict):
                raise EtidError(
                    f"{fname}: no [known] table (expected [known] with name = value, SI units)"
                )
            known, prefix = doc["known"], "known."
        else:
            doc = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(doc, dict):
                raise EtidError(f"{fname}: top level is not an object (expected {{name: value}})")
            if "known" in doc:
                if not isinstance(doc["known"], dict):
                    raise EtidError(f"{fname}: 'known' is not an object (expected {{name: value}})")
                known, prefix = doc["known"], "known."
            else:
                known = {
                    k: v
                    for k, v in doc.items()
                    if not (k in ("name", "description") and isinstance(v, str))
                }
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        kind = "TOML" if suffix == ".toml" else "JSON"
        raise EtidError(f"{fname}: not valid {kind}: {exc} (expected a rig description)") from None
    out: dict[str, float] = {}
    for key, value in known.items():
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not math.isfinite(value):
            raise EtidError(f"{fname}: {prefix}{key} = {value!r} (expected a finite number)")
        out[str(key)] = float(value)
    return out


@functools.cache
def _default_rig(path: Path) -> tuple[tuple[str, float], ...]:
    return tuple(load_rig(path).items())


def _manifest_rig() -> dict[str, float]:
    return dict(_default_rig(_rig_path()))


# ---- the trial ---------------------------------------------------------------------------------
def data_sha256(data: pd.DataFrame) -> str:
    """Hex SHA-256 of a tidy trial table (column names and float64 values, in order).

    Used as :attr:`Trial.sha256` of synthetic trials, which have no file.
    """
    h = hashlib.sha256()
    for col in TRIAL_COLUMNS:
        h.update(col.encode())
        values = np.ascontiguousarray(data[col].to_numpy(dtype=np.float64))
        h.update(values.tobytes())
    return h.hexdigest()


def _range(values: np.ndarray, scale: float, fmt: str) -> str:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return "not recorded"
    lo, hi = float(finite.min()) * scale, float(finite.max()) * scale
    return f"{lo:{fmt}} to {hi:{fmt}}"


@dataclass(frozen=True, eq=False)
class Trial:
    """One recorded (or synthetic) run: tidy SI samples plus what is known about it.

    Attributes:
        id: the trial id (manifest id, file stem, or ``demo``).
        data: tidy table with exactly the columns ``TRIAL_COLUMNS`` (float64, SI units:
            s, Pa gauge, m³/s as logged, m, m/s, m, rad), one row per sample.
        info: the trial's :class:`TrialInfo`.
        path: the file it was read from (None for synthetic trials).
        sha256: hex SHA-256 of the file's bytes; for synthetic trials (left empty) the
            digest of the data (:func:`data_sha256`).
        rig: known rig parameters that apply, {name: SI value}.

    Comparison is by identity (the table is not hashable).
    """

    id: str
    data: pd.DataFrame
    info: TrialInfo
    path: Path | None = None
    sha256: str = ""
    rig: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [c for c in TRIAL_COLUMNS if c not in self.data.columns]
        if missing:
            raise ValueError(f"Trial {self.id!r}: data lacks columns {missing}")
        if not self.sha256:
            object.__setattr__(self, "sha256", data_sha256(self.data))

    @property
    def t_end_s(self) -> float:
        """Time of the last sample, s."""
        return float(self.data[T].iloc[-1])

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return len(self.data)

    def window(self, t_end_s: float | None) -> Trial:
        """A new trial restricted to the samples with ``t <= t_end_s`` (s); None: all.

        Raises:
            EtidError: ``t_end_s`` is not finite or keeps fewer than 2 samples.
        """
        if t_end_s is None:
            return self
        t_end = float(t_end_s)
        t = self.data[T].to_numpy()
        keep = t <= t_end
        if not math.isfinite(t_end) or int(keep.sum()) < 2:
            raise EtidError(
                f"trial {self.id}: window t <= {t_end_s} s keeps {int(keep.sum())} samples "
                f"(expected a finite end time after t = {t[min(1, len(t) - 1)]:.3g} s)"
            )
        data = self.data.loc[keep].reset_index(drop=True)
        return Trial(
            id=self.id,
            data=data,
            info=self.info,
            path=self.path,
            sha256=self.sha256,
            rig=dict(self.rig),
        )

    def summary(self) -> str:
        """Multi-line human-readable summary (what ``etid check`` prints)."""
        info, d = self.info, self.data
        t = d[T].to_numpy()
        dt = np.diff(t)
        aliases = [a for a in info.aliases if a != info.hash]
        if self.path is not None:
            file = str(self.path)
        else:
            file = info.file or "(none: synthetic)"
        parts = [
            f"campaign {info.campaign}",
            f"tube {info.tube}" if info.tube is not None else None,
            f"trial {info.trial}" if info.trial is not None else None,
            f"inertia {info.inertia}" if info.inertia else None,
            f"friction {info.friction}" if info.friction else None,
        ]
        kind = f"{info.kind} ({', '.join(p for p in parts if p)})"
        if dt.size:
            interval = (
                f"mean sample interval {dt.mean() * 1e3:.1f} ms "
                f"(min {dt.min() * 1e3:.1f}, max {dt.max() * 1e3:.1f} ms)"
            )
        else:
            interval = "mean sample interval n/a"
        if info.supply_psi is not None:
            kpa = info.supply_psi * PA_PER_PSI / 1e3
            supply = f"{info.supply_psi:.3f} psi gauge ({kpa:.2f} kPa)"
        else:
            supply = "not recorded"
        rig = (
            f"{len(self.rig)} known parameters ({', '.join(sorted(self.rig))})"
            if self.rig
            else "none given (parameter registry defaults)"
        )
        lines = [
            f"trial:        {self.id}" + (f"  (aliases: {'; '.join(aliases)})" if aliases else ""),
            f"file:         {file}",
            f"sha256:       {self.sha256}",
            f"hash:         {info.hash}",
            f"kind:         {kind}",
            f"samples:      {len(d)} over {t[-1] - t[0]:.3f} s (t = {t[0]:.3f} to {t[-1]:.3f} s)",
            f"interval:     {interval}",
            f"pressure:     {_range(d[P_GAUGE].to_numpy(), 1e-3, '.2f')} kPa gauge",
            f"flow:         {_range(d[FLOW].to_numpy(), 1 / M3_S_PER_LPM, '.3f')} L/min as logged",
            f"reel length:  {_range(d[L_REEL].to_numpy(), 1e3, '.1f')} mm",
            f"tip (ToF):    {_range(d[TIP].to_numpy(), 1e3, '.1f')} mm",
            f"supply:       {supply}",
            f"flow logging: {info.flow_logging}",
            f"flow gain:    prior {info.flow_gain_prior[0]:g} to {info.flow_gain_prior[1]:g} "
            "(logged / true flow, fitted)",
            f"rig:          {rig}",
        ]
        return "\n".join(lines)


# ---- reading and validating the lab's CSV format ---------------------------------------------
def _fail(fname: str, message: str) -> EtidError:
    return EtidError(f"{fname}: {message}")


def _big(x: float) -> str:
    """A magnitude to two significant figures with thousands separators (8,300)."""
    r = float(f"{x:.2g}")
    return f"{r:,.0f}" if abs(r) >= 100 else f"{r:g}"


def _decode(fname: str, raw: bytes) -> str:
    if not raw.strip():
        raise _fail(
            fname, "file is empty: no samples (expected the lab's CSV header and data rows)"
        )
    if b"\x00" in raw:
        raise _fail(fname, "binary file, not a CSV (expected a comma-separated text file)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")  # old exports; any non-numeric cell is reported later


def _header(fname: str, text: str) -> list[str]:
    first = text.lstrip("\r\n").splitlines()[0]
    if "," not in first:
        raise _fail(
            fname,
            f"line 1 has no commas: {first[:40]!r} (expected a comma-separated CSV with "
            f"{_EXPECTED_HEADER})",
        )
    cols = next(csv.reader([first]))
    seen: set[str] = set()
    for col in cols:
        if col in seen and col in _KNOWN_COLUMNS:
            raise _fail(fname, f"column '{col}' appears twice in the header (expected once)")
        seen.add(col)
    return cols


def _suggest(missing: str, header: Sequence[str]) -> str | None:
    """A header column that looks like a renamed ``missing`` column, if any."""
    candidates = [c for c in header if c not in _KNOWN_COLUMNS]

    def canon(s: str) -> str:
        return re.sub(r"[\s\-.]+", "_", s.strip()).casefold()

    for c in candidates:
        if canon(c) == canon(missing):
            return c
    close = difflib.get_close_matches(missing, candidates, n=1, cutoff=0.75)
    if close:
        return close[0]
    lowered = {c.casefold(): c for c in candidates}
    close = difflib.get_close_matches(missing.casefold(), list(lowered), n=1, cutoff=0.75)
    return lowered[close[0]] if close else None


def _parse(fname: str, text: str) -> tuple[pd.DataFrame, np.ndarray]:
    """The table as strings, without blank lines, and each row's 1-based line number."""
    body = text.lstrip("\r\n")
    lead_lines = text[: len(text) - len(body)].count("\n")
    try:
        df = pd.read_csv(
            io.StringIO(body),
            dtype=str,
            na_filter=False,
            skip_blank_lines=False,
            engine="c",
        )
    except pd.errors.EmptyDataError:
        raise _fail(fname, "file is empty: no samples (expected the lab's CSV header)") from None
    except (pd.errors.ParserError, ValueError) as exc:
        msg = " ".join(str(exc).split()).replace("Error tokenizing data. C error: ", "")
        raise _fail(fname, f"not a readable CSV: {msg} (expected {_EXPECTED_HEADER})") from None
    lines = np.arange(len(df)) + 2 + lead_lines
    if len(df):
        blank = df.apply(lambda c: c.str.strip() == "").all(axis=1).to_numpy()
        df = df.loc[~blank].reset_index(drop=True)
        lines = lines[~blank]
    return df, lines


def _numbers(fname: str, strings: pd.Series, col: str, lines: np.ndarray) -> np.ndarray:
    """A column of strings as finite float64, or an error naming the first bad row."""
    raw = strings.to_numpy(dtype=object)
    try:
        values = np.array(raw, dtype=np.float64)
    except ValueError:
        for i, s in enumerate(raw):
            try:
                float(s)
            except ValueError:
                what = "empty" if not str(s).strip() else f"text {str(s)[:30]!r}"
                if str(s).strip().casefold() in _NA_WORDS:
                    what = f"missing value {str(s).strip()!r}"
                raise _fail(
                    fname, f"row {lines[i]}, column '{col}': {what} (expected a finite number)"
                ) from None
        raise  # pragma: no cover - some cell must have failed
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        v = values[i]
        what = "NaN" if np.isnan(v) else ("inf" if v > 0 else "-inf")
        raise _fail(fname, f"row {lines[i]}, column '{col}': {what} (expected a finite number)")
    return values


def _check_units(fname: str, cols: dict[str, np.ndarray], lines: np.ndarray) -> None:
    t = cols["time_sec"]
    steps = np.diff(t)
    if steps.size and (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise _fail(
            fname,
            f"row {lines[i]}, column 'time_sec': {float(t[i])!r} s is not after the previous "
            f"sample's {float(t[i - 1])!r} s (expected strictly increasing time)",
        )
    duration = float(t[-1] - t[0])
    mean_dt = duration / (len(t) - 1)
    if duration > MAX_SECONDS and mean_dt > 1.0:
        raise _fail(
            fname,
            f"column 'time_sec' spans {_big(duration)} with a mean interval of {_big(mean_dt)}: "
            "looks like milliseconds (expected seconds)",
        )

    p = cols["press_psi_1"]
    p_max = float(np.abs(p).max())
    if p_max > MAX_ABS_PSI:
        unit = "kPa" if p_max < 2000.0 else "Pa"
        raise _fail(
            fname,
            f"column 'press_psi_1' values up to {_big(p_max)} look like {unit} "
            f"(expected psi gauge, |p| below about {MAX_ABS_PSI:g})",
        )
    if float(p.min()) >= MIN_ABSOLUTE_PSI:
        raise _fail(
            fname,
            f"column 'press_psi_1' never drops below {float(p.min()):.3g} psi: looks like "
            "absolute pressure (expected psi gauge, about 0 at rest)",
        )
    if float(p.min()) < MIN_GAUGE_PSI:
        i = int(np.argmax(p < MIN_GAUGE_PSI))
        raise _fail(
            fname,
            f"row {lines[i]}, column 'press_psi_1': {p[i]:.3g} psi (expected gauge psi "
            f">= about 0, not below {MIN_GAUGE_PSI:g})",
        )

    q_max = float(np.abs(cols["flow_lpm_1"]).max())
    if q_max > MAX_ABS_LPM:
        raise _fail(
            fname,
            f"column 'flow_lpm_1' values up to {_big(q_max)} look like mL/min or another "
            f"unit (expected L/min, below about {MAX_ABS_LPM:g})",
        )

    length = cols["reel_lin_mm_1"]
    span = float(np.ptp(length))
    if 0 < span < MAX_METRES_MM and float(np.abs(length).max()) < MAX_METRES_MM:
        raise _fail(
            fname,
            f"column 'reel_lin_mm_1' values between {float(length.min()):.3g} and "
            f"{float(length.max()):.3g} look like metres (expected mm)",
        )


def _first_text(df: pd.DataFrame, col: str) -> str | None:
    if col not in df.columns:
        return None
    values = [s.strip() for s in df[col] if s.strip()]
    return values[0] if values else None


def _user_info(
    trial_id: str, path: Path, df: pd.DataFrame, supply: np.ndarray | None, sha256: str
) -> TrialInfo:
    stem = path.stem
    tube = re.search(r"tube-?(\d+)", stem, re.IGNORECASE)
    trial = re.search(r"trial-?(\d+)", stem, re.IGNORECASE)
    return TrialInfo(
        id=trial_id,
        file=None,
        hash=_first_text(df, "hash") or sha256[:8],
        kind=KIND_EVERSION,
        campaign=USER_CAMPAIGN,
        tube=int(tube.group(1)) if tube else None,
        trial=int(trial.group(1)) if trial else None,
        inertia=_first_text(df, "inertia_level"),
        friction=_first_text(df, "fric_level"),
        supply_psi=float(supply[0]) if supply is not None else None,
        flow_logging=USER_FLOW_LOGGING,
        flow_gain_prior=USER_FLOW_GAIN_PRIOR,
        aliases=(),
    )


def _manifest_info_for(path: Path, trial_id: str | None) -> TrialInfo | None:
    manifest = _read_manifest(_manifest_path())
    if trial_id is not None:
        tid = _find_trial_id(trial_id)
        return manifest.get(tid) if tid else None
    for info in manifest.values():
        if info.file and Path(info.file).name == path.name:
            return info
    return None


def read_recording(
    path: str | Path,
    *,
    rig: str | Path | None = None,
    trial_id: str | None = None,
) -> Trial:
    """Read and validate a CSV in the lab's format.

    Args:
        path: the CSV file (``time_sec, press_psi_1, flow_lpm_1, reel_lin_mm_1, ...``).
        rig: a rig description (``.toml``/``.json``, see :func:`load_rig`); by default the
            known parameters of ``experiments/rig.toml`` for manifest trials, none for
            other files.
        trial_id: id to give the trial; a manifest id/alias/hash takes that trial's
            :class:`TrialInfo`. By default a file named like a manifest file is that
            trial, any other file is a user trial named after the file stem.

    Returns:
        The trial, with tidy SI data (see the module docstring) and the file's SHA-256.

    Raises:
        EtidError: the file is missing, empty, not a CSV, lacks a required column, has a
            non-numeric/NaN/inf value in a used column, non-increasing time, fewer than
            ``MIN_SAMPLES`` samples or values in the wrong units. The one-line message
            names the file, the row (1-based line of the file, header = 1) and column.
    """
    path = Path(path)
    fname = path.name or str(path)
    if not path.exists():
        raise _fail(fname, f"not found at {path} (expected a CSV file in the lab's format)")
    if not path.is_file():
        raise _fail(fname, f"{path} is not a file (expected a CSV file in the lab's format)")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _fail(fname, f"cannot be read: {exc.strerror} (expected a readable file)") from None
    sha256 = hashlib.sha256(raw).hexdigest()
    text = _decode(fname, raw)
    header = _header(fname, text)
    df, lines = _parse(fname, text)

    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        hints = [(m, _suggest(m, header)) for m in missing]
        names = ", ".join(f"'{m}'" for m in missing)
        noun = "column" if len(missing) == 1 else "columns"
        did_you_mean = "; ".join(f"did you mean {h!r} for '{m}'?" for m, h in hints if h)
        if len(missing) == 1 and hints[0][1]:
            did_you_mean = f"did you mean {hints[0][1]!r}?"
        raise _fail(
            fname,
            f"{noun} {names} missing"
            + (f", {did_you_mean}" if did_you_mean else "")
            + f" (expected {_EXPECTED_HEADER})",
        )
    if len(df) == 0:
        raise _fail(fname, "header only: no samples (expected data rows below the header)")
    if len(df) < MIN_SAMPLES:
        raise _fail(fname, f"only {len(df)} samples (expected at least {MIN_SAMPLES} data rows)")

    used = [*REQUIRED_COLUMNS, *(c for c in OPTIONAL_COLUMNS if c in df.columns)]
    cols = {c: _numbers(fname, df[c], c, lines) for c in used}
    _check_units(fname, cols, lines)

    nan = np.full(len(df), np.nan)
    data = pd.DataFrame(
        {
            T: cols["time_sec"],
            P_GAUGE: cols["press_psi_1"] * PA_PER_PSI,
            FLOW: cols["flow_lpm_1"] * M3_S_PER_LPM,
            L_REEL: cols["reel_lin_mm_1"] / 1000.0,
            L_DOT_REEL: cols["reel_lin_mm_2"] / 1000.0 if "reel_lin_mm_2" in cols else nan,
            TIP: cols["tof_pos_mm_1"] / 1000.0 if "tof_pos_mm_1" in cols else nan.copy(),
            THETA_REEL: cols["reel_radians_1"] if "reel_radians_1" in cols else nan.copy(),
        },
        columns=list(TRIAL_COLUMNS),
        dtype=np.float64,
    )

    info = _manifest_info_for(path, trial_id)
    if info is None:
        info = _user_info(trial_id or path.stem, path, df, cols.get("supply_psi"), sha256)
        known = load_rig(rig) if rig is not None else {}
    else:
        known = load_rig(rig) if rig is not None else _manifest_rig()
    return Trial(id=info.id, data=data, info=info, path=path, sha256=sha256, rig=known)


def check_recording(path: str | Path, rig: str | Path | None = None) -> str:
    """Validate a recording and return its :meth:`Trial.summary` (``etid check FILE.csv``).

    Raises:
        EtidError: as :func:`read_recording`.
    """
    return read_recording(path, rig=rig).summary()


def load_trial(name: str, data_dir: str | Path | None = None) -> Trial:
    """A trial of the manifest (by id, alias or hash) read from the data folder, or ``demo``.

    Args:
        name: trial id, hash or alias (see :func:`resolve_trial_id`), or ``demo`` for the
            built-in synthetic trial.
        data_dir: the data folder (``--data-dir``); default ``$ETID_DATA_DIR`` or
            ``../shared/data/evtmod`` (see :func:`etid.paths.data_dir`).

    Raises:
        EtidError: unknown name, data folder or file missing, or an invalid file.
    """
    tid = resolve_trial_id(name)
    if tid == DEMO_TRIAL:
        from etid.demo import demo_trial

        return demo_trial()
    info = _read_manifest(_manifest_path())[tid]
    assert info.file is not None  # every manifest entry has a file
    base = paths.data_dir(data_dir)
    path = base / info.file
    if not path.is_file():
        raise EtidError(
            f"{Path(info.file).name}: not found in {path.parent} (expected the recording of "
            f"trial {tid}, {info.file} under the data folder; get it from {paths.DATA_SOURCE}, "
            f"or use --trial {DEMO_TRIAL} for the built-in synthetic trial)"
        )
    return read_recording(path, trial_id=tid)
