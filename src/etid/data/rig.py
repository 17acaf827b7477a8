"""Rig descriptions: the known parameters of a rig (``experiments/rig.toml`` or a user's file)."""

from __future__ import annotations

import functools
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from etid import paths
from etid._io import read_text
from etid.errors import EtidError
from etid.model.registry import REGISTRY, suggest


def rig_path() -> Path:
    """``experiments/rig.toml``: the lab rig's known values."""
    return paths.experiments_dir() / "rig.toml"


def load_rig(path: str | Path) -> dict[str, float]:
    """Known rig parameters from a rig description file, {name: value in SI units}.

    ``.toml``: the ``[known]`` table (like ``experiments/rig.toml``; other tables are
    ignored). ``.json``: an object with a ``"known"`` object, or a flat object of
    ``name: number`` (string ``name``/``description`` entries are skipped). Each name must be
    a model parameter of the registry (a misspelt one is refused with a suggestion: a typo
    must not leave the default in force) and each value a number inside its physical domain
    (booleans are not numbers).

    Raises:
        EtidError: file missing or unreadable, unsupported type, an unknown name or a bad
            value (the message names the file and the key).
    """
    path = Path(path)
    fname = path.name
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise EtidError(
            f"{fname}: unsupported rig file type '{path.suffix}' (expected .toml or .json)"
        )
    if not path.exists():
        raise EtidError(f"{fname}: not found at {path} (expected a rig description file)")
    text = read_text(path, "a rig description (.toml or .json)")
    prefix = ""
    try:
        if suffix == ".toml":
            doc: Any = tomllib.loads(text)
            if not isinstance(doc.get("known"), dict):
                raise EtidError(
                    f"{fname}: no [known] table (expected [known] with name = value, SI units)"
                )
            known, prefix = doc["known"], "known."
        else:
            doc = json.loads(text)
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
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        kind = "TOML" if suffix == ".toml" else "JSON"
        raise EtidError(f"{fname}: not valid {kind}: {exc} (expected a rig description)") from None
    model_names = [n for n, p in REGISTRY.items() if p.in_model]
    out: dict[str, float] = {}
    for key, value in known.items():
        name = str(key)
        where = f"{fname}: {prefix}{name}"
        if name not in REGISTRY:
            raise EtidError(
                f"{where}: unknown parameter{suggest(name, model_names)} (expected a model "
                "parameter of the registry, see `etid params`)"
            )
        p = REGISTRY[name]
        if not p.in_model:
            raise EtidError(
                f"{where}: a sensor parameter, fitted per trial (expected a model parameter)"
            )
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not math.isfinite(value):
            raise EtidError(f"{where} = {value!r} (expected a finite number in {p.unit})")
        if value not in p.domain:
            raise EtidError(
                f"{where} = {value!r}: outside its domain {p.domain.describe(name, p.unit)}"
            )
        out[name] = float(value)
    return out


@functools.cache
def _default_rig(path: Path) -> tuple[tuple[str, float], ...]:
    return tuple(load_rig(path).items())


def manifest_rig() -> dict[str, float]:
    return dict(_default_rig(rig_path()))


@functools.lru_cache(maxsize=8)
def brake_torque_prior(friction: str | None) -> tuple[float, float] | None:
    """The prior range of the brake torque [N·m] for a friction setting
    (``experiments/rig.toml``, ``[brake_torque_prior]``), or None."""
    path = rig_path()
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8")).get("brake_torque_prior", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    value = table.get(friction) if friction else None
    if value is None:
        return None
    lo, hi = (float(v) for v in value)
    if not (0 <= lo < hi):
        raise EtidError(f"{path}: brake_torque_prior.{friction} = {value!r}: expected [lo, hi]")
    return lo, hi
