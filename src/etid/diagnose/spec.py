"""The model a diagnosis fits: options, free parameters, fixed values, bounds, applied effects.

The baseline (:func:`baseline_spec`) is the plainest model: the ``evtmod`` preset's
conventions, one compartment, starting at atmospheric pressure, every candidate effect off
(flow gain 1, pressure offset 0, K2drag 0, taper 0, constant radius, no lag, ramp, static
friction or leak). Only the start time and the length encoder's zero are free nuisances.
Bounds are the registry's wide ones: a Table 1 bound is not a model gap. A candidate effect
(:class:`~etid.diagnose.effects.Effect`) is applied with :meth:`ModelSpec.with_effect`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from etid.constants import PRESET_EVTMOD
from etid.diagnose.effects import Effect, effect
from etid.errors import EtidError
from etid.model.options import ModelOptions, preset
from etid.model.registry import BOUNDS_WIDE, NUISANCE_NAMES, REGISTRY, check_value

BASELINE_FREE = ("Psource", "Rsource", "Kdrag", "PBA_static", "PHalt_dyn", "Tau_coulomb", "Lmax")
"""Physical parameters the baseline fits."""
BASELINE_NUISANCE = ("t_start", "L_offset")
"""The only nuisance parameters the baseline fits."""
BASELINE_FIXED = {
    "K2drag": 0.0,
    "threshold_taper": 0.0,
    "flow_gain": 1.0,
    "P_offset": 0.0,
}
"""Candidate effects the baseline holds off (the rest are off at their registry defaults)."""
PROFILED = ("L_offset", "P_offset", "flow_gain")
"""Nuisance parameters that enter the readings linearly: profiled out in closed form."""


def baseline_options() -> ModelOptions:
    """evtmod conventions, one compartment, initial moles at atmospheric pressure."""
    return preset(PRESET_EVTMOD, compartments=1, initial_moles_exclude_supply_line=False)


@dataclass(frozen=True)
class ModelSpec:
    """What is fitted: ``options``; ``free`` parameters (model and nuisance) with ``bounds``;
    ``fixed`` values over the rig's and the registry's; ``effects`` applied (ids, in order);
    ``starts``: extra start values of the parameters an effect brought (physical)."""

    options: ModelOptions
    free: tuple[str, ...]
    fixed: dict[str, float] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    effects: tuple[str, ...] = ()
    starts: dict[str, tuple[float, ...]] = field(default_factory=dict)

    def bound(self, name: str) -> tuple[float, float]:
        if name in self.bounds:
            return self.bounds[name]
        return REGISTRY[name].bounds_for(BOUNDS_WIDE)

    @property
    def profiled(self) -> tuple[str, ...]:
        """Free nuisance parameters profiled out in closed form."""
        return tuple(n for n in self.free if n in PROFILED)

    @property
    def decision(self) -> tuple[str, ...]:
        """Free parameters the optimiser sees (all but the profiled ones)."""
        return tuple(n for n in self.free if n not in PROFILED)

    @property
    def n_free(self) -> int:
        return len(self.free)

    def with_effect(self, eff: Effect | str, relative_to: Mapping[str, float]) -> ModelSpec:
        """The spec with one more effect: its options on, its parameters free (bounds and
        starts relative to ``relative_to`` for relative ones), replaced parameters fixed."""
        e = effect(eff) if isinstance(eff, str) else eff
        if e.id in self.effects:
            return self
        over = dict(e.options)
        options = self.options.replace(**over) if over else self.options
        free = [n for n in self.free if n not in e.replaces]
        fixed = {k: v for k, v in self.fixed.items() if k not in e.parameter_names}
        fixed.update(dict(e.fixed))
        bounds = dict(self.bounds)
        starts = dict(self.starts)
        for f in e.frees:
            ref = float(relative_to[f.name]) if f.relative else 1.0
            bounds[f.name] = (f.bounds[0] * ref, f.bounds[1] * ref)
            starts[f.name] = tuple(s * ref for s in f.starts if s is not None)
            if f.name not in free:
                free.append(f.name)
        return replace(
            self,
            options=options,
            free=tuple(free),
            fixed=fixed,
            bounds=bounds,
            effects=(*self.effects, e.id),
            starts=starts,
        )

    def fixing(self, values: Mapping[str, float]) -> ModelSpec:
        """The spec with ``values`` held (no longer free): a slice of it at fixed values."""
        free = tuple(n for n in self.free if n not in values)
        return replace(self, free=free, fixed={**self.fixed, **dict(values)})

    def describe(self) -> str:
        eff = ", ".join(self.effects) if self.effects else "no effect"
        return f"baseline + {eff}" if self.effects else "baseline"

    def to_dict(self) -> dict[str, Any]:
        return {
            "options": self.options.to_dict(),
            "free": list(self.free),
            "fixed": dict(self.fixed),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "effects": list(self.effects),
        }


def parse_known(items: Sequence[str]) -> dict[str, float]:
    """``--known name=value`` pairs (registry names, SI units)."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise EtidError(f"--known {item!r}: expected name=value, e.g. flow_gain=0.097")
        if name not in REGISTRY:
            raise EtidError(
                f"--known {item!r}: unknown parameter {name!r} (expected a registry name, "
                "etid params)"
            )
        out[name] = check_value(name, value, where="--known: ")
    return out


def baseline_spec(
    known: Mapping[str, float] | None = None,
    baseline_effects: Sequence[str] = (),
    relative_to: Mapping[str, float] | None = None,
) -> ModelSpec:
    """The diagnosis's baseline (module docstring), with effects declared known
    (``--known name=value``: held at that value) and effects it starts from
    (``--baseline two_compartment``: included and fitted)."""
    known = dict(known or {})
    fixed = {**BASELINE_FIXED, **known}
    free = tuple(n for n in (*BASELINE_FREE, *BASELINE_NUISANCE) if n not in known)
    spec = ModelSpec(baseline_options(), free, fixed)
    for eid in baseline_effects:
        spec = spec.with_effect(eid, relative_to or {})
    for n in spec.free:
        if n not in NUISANCE_NAMES and not REGISTRY[n].in_model:
            raise EtidError(f"free parameter {n!r}: expected a model or sensor parameter")
    return spec
