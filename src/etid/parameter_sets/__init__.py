"""Parameter sets: values with provenance, loaded by name or from a file.

Built in: the seed's ``baseline`` (section 3) and ``modified`` (section 4) sets and the
``demo`` set behind the synthetic trial. From the lab's data folder: the author's hand-tuned
sets, ``2comp/set8``, ``1comp/set3``, ``jul23/set20`` (``reference-fits/``). Files: the author's
text format (``name : value``), his JSON (golden ``*.params.json``) and etid's TOML/JSON.

>>> from etid.parameter_sets import parameter_set
>>> parameter_set("baseline")["Psource"]
120660.0
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from etid._io import read_text
from etid.constants import PRESET_EVTMOD, SPLIT_HOUSING, SPLIT_SUPPLY_LINE
from etid.errors import EtidError
from etid.model.options import ModelOptions, preset
from etid.model.registry import MODEL_NAMES, REGISTRY, check_consistent, check_value, suggest

BUILTIN_DIR = Path(__file__).parent
BUILTIN = ("baseline", "modified", "demo")

# author keys that describe the model's structure rather than a parameter
_STRUCTURE_KEYS = {
    "Compartments": "compartments",
    "COMP1": "split",
    "ET_RofL_mode": "radius_profile",
}
_SPLITS = {
    "supply_tubing": SPLIT_SUPPLY_LINE,
    "housing": SPLIT_HOUSING,
    SPLIT_SUPPLY_LINE: SPLIT_SUPPLY_LINE,
}
# author keys kept for provenance only: they have no effect on any run (data README)
_NO_EFFECT_KEYS = {
    "DataFile",
    "dt",
    "T",
    "LLine_SIu",
    "Pmax",
    "th_dot_minCoulomb",
    "moles_per_m3_listing",
    "area_m2",
    "Pintercept",
    "Fintercept",
    "Vintercept",
}


@dataclass(frozen=True)
class ParameterSet:
    """Parameter values (SI) with provenance.

    ``values`` holds registry names only; anything not given falls back to the registry's
    default (``complete()`` shows the full set). ``structure`` holds the model options the set
    was made for (compartments, split, radius profile); ``extras`` keeps the author's
    no-effect keys (``dt``, ``DataFile``, ...).
    """

    values: Mapping[str, float]
    name: str = "custom"
    source: str = ""
    structure: Mapping[str, Any] = field(default_factory=dict)
    extras: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"parameter set {self.name!r}: "
        if not isinstance(self.values, Mapping):
            raise EtidError(f"{where}values = {self.values!r}: expected name = value pairs")
        clean = {}
        for k, v in self.values.items():
            if k not in REGISTRY:
                raise EtidError(
                    f"{where}unknown parameter {k!r}{suggest(str(k), list(REGISTRY))}: "
                    "expected one of " + ", ".join(REGISTRY)
                )
            clean[k] = check_value(k, v, where=where)
        object.__setattr__(self, "values", dict(clean))
        if not isinstance(self.structure, Mapping):
            raise EtidError(
                f"{where}model = {self.structure!r}: expected a table of model options "
                "(e.g. compartments = 2)"
            )
        if not isinstance(self.extras, Mapping):
            raise EtidError(f"{where}extras = {self.extras!r}: expected a table")
        object.__setattr__(self, "structure", dict(self.structure))
        object.__setattr__(self, "extras", dict(self.extras))
        if self.structure:
            try:
                ModelOptions().replace(**self.structure)  # option names, kinds and values
            except EtidError as exc:
                raise EtidError(f"{where}{exc}") from None
        check_consistent({n: self[n] for n in MODEL_NAMES}, where=where)

    def __getitem__(self, name: str) -> float:
        if name in self.values:
            return self.values[name]
        return REGISTRY[name].default

    def __contains__(self, name: object) -> bool:
        return name in self.values

    def with_values(self, name: str | None = None, **values: float) -> ParameterSet:
        """A new set with some values changed (inputs are never mutated)."""
        return ParameterSet(
            {**self.values, **values}, name or self.name, self.source, self.structure, self.extras
        )

    def complete(self) -> dict[str, float]:
        """Every registry parameter: given values, else registry defaults."""
        return {n: self[n] for n in REGISTRY}

    def model_vector(self) -> np.ndarray:
        """The values in the simulators' order (``etid.params.MODEL_NAMES``)."""
        return np.array([self[n] for n in MODEL_NAMES], dtype=float)

    def options(self, preset_name: str = PRESET_EVTMOD, **overrides: Any) -> ModelOptions:
        """Model options: the preset, then this set's structure, then ``overrides``."""
        return preset(preset_name).replace(**{**self.structure, **overrides})

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name,
            "source": self.source,
            "parameters": dict(self.values),
        }
        if self.structure:
            d["model"] = dict(self.structure)
        if self.extras:
            d["extras"] = {k: v for k, v in self.extras.items() if v is not None}
        return d

    def write(self, path: str | Path) -> Path:
        """Write as TOML (``.toml``) or JSON (``.json``), atomically."""
        from etid._io import atomic_write_text

        path = Path(path)
        if path.suffix == ".toml":
            text = tomli_w.dumps(self.to_dict())
        elif path.suffix == ".json":
            text = json.dumps(self.to_dict(), indent=1)
        else:
            raise EtidError(f"{path}: expected a .toml or .json file name")
        atomic_write_text(path, text)
        return path


# ---- reading -------------------------------------------------------------------------------
_TEXT_KEYS = {"DataFile", "COMP1", "ET_RofL_mode"}
"""Author keys whose values are text (a hash like ``12e45678`` must not become a number)."""


def _number(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def parse_author_text(text: str, origin: str) -> dict[str, Any]:
    """The author's ``name : value  # comment`` format."""
    out: dict[str, Any] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if ":" not in line:
            raise EtidError(f"{origin}: line {lineno}: expected 'name : value', got {raw!r}")
        key, value = (s.strip() for s in line.split(":", 1))
        if not key or not value:
            raise EtidError(f"{origin}: line {lineno}: expected 'name : value', got {raw!r}")
        out[key] = value if key in _TEXT_KEYS else _number(value)
    return out


def from_author_dict(d: Mapping[str, Any], name: str, source: str) -> ParameterSet:
    """A set from the author's keys (``Psource_SIu``, ``Threshold Taper``, ``COMP1`` ...)."""
    values: dict[str, float] = {}
    structure: dict[str, Any] = {}
    extras: dict[str, Any] = {}
    for key, v in d.items():
        if key in _STRUCTURE_KEYS:
            opt = _STRUCTURE_KEYS[key]
            if opt == "compartments":
                try:
                    n = math.nan if isinstance(v, bool) else float(v)
                except (TypeError, ValueError):
                    n = math.nan
                if n not in (1.0, 2.0):
                    raise EtidError(f"{source}: Compartments = {v!r}: expected 1 or 2")
                structure[opt] = int(n)
            elif opt == "split":
                if str(v) not in _SPLITS:
                    raise EtidError(f"{source}: COMP1 = {v!r}: expected supply_tubing or housing")
                structure[opt] = _SPLITS[str(v)]
            else:
                structure[opt] = str(v)
            continue
        if key in _NO_EFFECT_KEYS:
            extras[key] = v
            continue
        canon = REGISTRY.canonical(key)
        if canon is None:
            raise EtidError(
                f"{source}: unknown parameter {key!r}{suggest(str(key))}: expected an etid or "
                "author parameter name (see `etid params`)"
            )
        values[canon] = check_value(canon, v, where=f"{source}: ")
    if "radius_profile" in structure:
        ModelOptions(radius_profile=structure["radius_profile"])  # validates the name
    return ParameterSet(values, name=name, source=source, structure=structure, extras=extras)


_ETID_KEYS = ("name", "source", "parameters", "model", "extras")
"""The keys of etid's parameter files (TOML tables or JSON objects)."""


def _from_etid_dict(d: Mapping[str, Any], name: str, source: str) -> ParameterSet:
    where = f"{source}: "
    for key in d:
        if key not in _ETID_KEYS:
            raise EtidError(
                f"{where}unknown key {key!r}{suggest(str(key), list(_ETID_KEYS))}: expected "
                "name, source, [parameters] (name = value, SI units), [model], [extras]"
            )
    params = d.get("parameters")
    if not isinstance(params, Mapping):
        raise EtidError(f"{where}expected a [parameters] table of name = value")
    values = {}
    for key, v in params.items():
        if key not in REGISTRY:
            raise EtidError(
                f"{where}unknown parameter {key!r}{suggest(str(key), list(REGISTRY))}: expected "
                "an etid parameter name (see `etid params`)"
            )
        values[key] = check_value(key, v, where=where)
    structure = d.get("model", {})
    if not isinstance(structure, Mapping):
        raise EtidError(
            f"{where}model = {structure!r}: expected a [model] table of options "
            '(e.g. compartments = 2, split = "supply_line")'
        )
    try:
        ModelOptions().replace(**structure)  # option names, kinds and values
    except EtidError as exc:
        raise EtidError(f"{where}[model] {exc}") from None
    extras = d.get("extras", {})
    if not isinstance(extras, Mapping):
        raise EtidError(f"{where}extras = {extras!r}: expected an [extras] table")
    for key in ("name", "source"):
        if key in d and not isinstance(d[key], str):
            raise EtidError(f"{where}{key} = {d[key]!r}: expected text")
    return ParameterSet(
        values,
        name=str(d.get("name", name)),
        source=str(d.get("source", source)),
        structure=dict(structure),
        extras=dict(extras),
    )


def read_parameter_file(path: str | Path) -> ParameterSet:
    """Read a set from etid TOML/JSON, the author's JSON or his text format."""
    path = Path(path)
    text = read_text(path, "a parameter file (.toml, .json or the author's .txt)")
    name = path.stem
    if path.suffix == ".toml":
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise EtidError(f"{path}: not valid TOML ({exc})") from None
        return _from_etid_dict(d, name, str(path))
    if path.suffix == ".json":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise EtidError(f"{path}: not valid JSON ({exc})") from None
        if not isinstance(d, dict):
            raise EtidError(f"{path}: expected a JSON object of parameters")
        if isinstance(d.get("schema"), str):
            raise EtidError(
                f"{path}: a saved etid result (schema {d['schema']!r}), not a parameter set "
                "(for a saved fit use --fit FILE)"
            )
        if "parameters" in d:
            return _from_etid_dict(d, name, str(path))
        return from_author_dict(d, name, str(path))
    return from_author_dict(parse_author_text(text, str(path)), name, str(path))


_REF_NAME = re.compile(r"^(?:evtmod[:/])?(1comp|2comp|jul23)/set(\d+)$", re.IGNORECASE)


def reference_set_path(group: str, number: int, data_dir: str | Path | None = None) -> Path:
    """Path of the author's hand-tuned ``<group>/Set<N>Params.txt`` in the data folder: etid's
    ``reference-fits/{2comp,1comp,jul23}/`` or evtParams' ``{2Comp,1Comp,23-Jul-FlowData}/``
    (:mod:`etid.data.layout`). The file may not exist."""
    from etid.data.layout import REFERENCE_DIR, data_layout

    return data_layout(data_dir).path(f"{REFERENCE_DIR}/{group}/Set{number}Params.txt")


def parameter_set(name: str, data_dir: str | Path | None = None) -> ParameterSet:
    """A set by name (``baseline``, ``modified``, ``demo``, ``2comp/set8`` ...) or file path."""
    key = name.strip()
    if key.lower() in BUILTIN:
        return read_parameter_file(BUILTIN_DIR / f"{key.lower()}.toml")
    m = _REF_NAME.match(key)
    if m:
        group, num = m.group(1).lower(), int(m.group(2))
        from etid.data.layout import REFERENCE_DIR, data_layout

        rel = f"{REFERENCE_DIR}/{group}/Set{num}Params.txt"
        path = data_layout(data_dir).find(rel, f"the hand-tuned set {name!r}")
        ps = read_parameter_file(path)
        return ParameterSet(
            ps.values,
            name=f"{group}/set{num}",
            source=f"hand-tuned by B. Hannaford ({path.name}, {group})",
            structure=ps.structure,
            extras=ps.extras,
        )
    p = Path(key)
    if p.suffix in (".toml", ".json", ".txt") or p.exists():
        return read_parameter_file(p)
    raise EtidError(
        f"unknown parameter set {name!r}: expected baseline, modified, demo, "
        "2comp/setN, 1comp/setN, jul23/setN or a .toml/.json/.txt file"
    )
