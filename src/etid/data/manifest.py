"""The trial manifest (``experiments/trials.toml``): the lab's recorded runs by stable id.

A :class:`TrialInfo` is what is known about a trial besides its samples; :func:`resolve_trial_id`
finds a trial by id, hash, alias or file name.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from etid import paths
from etid.constants import DEMO_TRIAL
from etid.errors import EtidError

USER_ID_PREFIX = "user-"
"""Ids of users' recordings start with this (``user-<file stem>-<sha256[:8]>``); no manifest
id may, so a user's file never takes a recorded trial's identity."""


# ---- the manifest ------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrialInfo:
    """What is known about a trial besides its samples (one entry of ``trials.toml``).

    Attributes:
        id: stable trial id (``tube1_t4``), or the file stem for a user file.
        file: path of the recording relative to the data folder in etid's layout; None for
            user and synthetic trials.
        upstream: the same file's path in a clone of the evtMod repository (the layout
            ``etid data fetch`` writes, see :mod:`etid.data.layout`); None if it has none.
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
        upstream_meta: the same file in a clone of evtMod, if any.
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
    upstream: str | None = None
    upstream_meta: str | None = None


def manifest_path() -> Path:
    """``experiments/trials.toml``."""
    return paths.experiments_dir() / "trials.toml"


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
        upstream=_field(entry, "upstream", str, where, required=False),
        upstream_meta=_field(entry, "upstream_meta", str, where, required=False),
    )


@functools.cache
def read_manifest(path: Path) -> dict[str, TrialInfo]:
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
    for tid in table:
        if str(tid).startswith(USER_ID_PREFIX):
            raise EtidError(
                f"trials.toml: trial id {tid!r}: the prefix '{USER_ID_PREFIX}' is reserved for "
                "users' files (expected another id)"
            )
    return {tid: _parse_entry(tid, entry) for tid, entry in table.items()}


def load_manifest() -> dict[str, TrialInfo]:
    """The lab's recorded runs from ``experiments/trials.toml``, by trial id (cached).

    Returns a new dict each call; the :class:`TrialInfo` values are immutable.
    """
    return dict(read_manifest(manifest_path()))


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
    for tid, info in read_manifest(path).items():
        names = {tid, info.hash, *info.aliases}
        for f in (info.file, info.upstream):
            if f:
                names |= {Path(f).name, Path(f).stem}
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


def find_trial_id(name: str) -> str | None:
    manifest = read_manifest(manifest_path())
    if name in manifest or name == DEMO_TRIAL:
        return name
    normal, squashed = _lookup_tables(manifest_path())
    return normal.get(_norm(name)) or squashed.get(_squash(name))


def resolve_trial_id(name: str) -> str:
    """The manifest id (or ``demo``) for an id, hash, alias or file name of a trial.

    Matching is exact for ids, and case-insensitive with whitespace normalised for
    everything else: ``"Tube 1, Trial 2 (hi inertia, hi friction)"`` and ``"15g42423"``
    both give ``"tube1_t4"``.

    Raises:
        EtidError: the name matches no trial (the message lists the ids).
    """
    tid = find_trial_id(name)
    if tid is None:
        ids = ", ".join([*read_manifest(manifest_path()), DEMO_TRIAL])
        raise EtidError(
            f"unknown trial {name!r}: expected one of {ids} (or a hash or alias listed by "
            "`etid trials`)"
        )
    return tid
