"""Model options: structure (compartments, split, switching rule, radius profile) and the
choices where the seed document and the author's final reference code differ.

Two presets:

``seed``
    The equations as printed in the seed ("Simulation of Everting Tube Experiments",
    Hannaford 2024): crumple ``Lc = rθ − L`` (eq. 18), inner mass ``M_T = L·m`` and effective
    masses ``M_T/2 + J/r²`` (eq. 10) and ``M_T/2`` (eq. 8, with the brake force), absolute drive
    pressure ``F = P·A/2`` (eq. 6), end stop ``(L/Lmax)^7 · Psource·πR²`` (eq. 17), switching on
    the current pressure (eq. 19), both state variables updated independently (eqs. 19, 21),
    ``L(0) = 0`` (section 2.1), the reel running down under its brake when stuck or slack
    (eqs. 9, 13), resistance ``R_T(L)`` between housing and tube (section 6.2).
``evtmod``
    The author's final reference simulator (August 2024) that produced the golden trajectories:
    crumple ``rθ − 2L``, inner mass ``(L + 0.4 m)·m``, accelerations
    ``(F_ever − F_drag − F_brake)/(2(M_T + J/r²))`` (taut) and ``(F_ever − F_drag)/(2 M_T)``
    (slack), gauge drive pressure, end stop ``(L/Lmax)^17 · ½(Psource − Patm)·πR²``, switching
    on the previous step's drive pressure with the reference code's four-state table, L(0) =
    2.5 mm, the reel frozen while stuck, threshold crossover lock, supply-line split with
    ``ET_Res_ratio·Rsource`` before compartment 1 and the rest between the compartments, and the
    one-compartment initial-moles quirk (P(0) ≈ 92 kPa).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from etid.constants import (
    PRESET_EVTMOD,
    PRESET_SEED,
    PRESETS,
    RADIUS_PROFILES,
    SPLIT_HOUSING,
    SPLIT_SUPPLY_LINE,
    SPLITS,
    SWITCH_FORCE,
    SWITCH_PRESSURE,
    SWITCHINGS,
    TABLE_INDEPENDENT,
    TABLE_REFERENCE,
    TRANSITION_TABLES,
)
from etid.errors import EtidError


def _choice(default: str, choices: tuple[str, ...]) -> Any:
    """A string option; the simulators see its index in ``choices``."""
    return field(default=default, metadata={"choices": choices})


@dataclass(frozen=True)
class ModelOptions:
    """Structure of the model and the seed-vs-reference choices (see the module docstring)."""

    compartments: int = 2
    """1: housing and tube at one pressure (seed eqs. 1–5); 2: two compartments (section 6.2)."""
    split: str = _choice(SPLIT_SUPPLY_LINE, SPLITS)
    """``housing``: C1 = housing, C2 = everted tube (seed §6.2); ``supply_line``: C1 = supply line
    (``Vsupply_fraction × Vhousing``), C2 = housing + tube (reference ``COMP1=supply_tubing``)."""
    switching: str = _choice(SWITCH_PRESSURE, SWITCHINGS)
    """``pressure``: thresholds on the drive pressure (eq. 19); ``force``: on F_ever (eq. 20)."""
    radius_profile: str = _choice("constant", RADIUS_PROFILES)
    """R(L): constant, box, constrict, gap, ramp or table (``radius_table``)."""
    radius_table: tuple[tuple[float, float], ...] | None = field(
        default=None, metadata={"encoded": False}
    )
    """(L [m], R [m]) breakpoints of a user radius profile, linearly interpolated."""

    payout_ratio: float = 2.0
    """Crumple length ``Lc = r·θ − payout_ratio·L`` (seed eq. 18: 1; reference: 2)."""
    inner_mass_extra_m: float = 0.4
    """Inner tubing mass ``M_T = (L + extra)·et_MPM`` (seed: 0; reference: 0.4 m)."""
    inner_mass_min_kg: float = 0.0
    """Floor on M_T so that the slack equation stays finite at L = 0 (seed preset only)."""
    taut_mass_coeffs: tuple[float, float] = field(
        default=(2.0, 2.0), metadata={"encoded_as": ("taut_mass_coeff", "taut_inertia_coeff")}
    )
    """Growing and taut: ``L̈ = F/(a·M_T + b·J/r²)`` with (a, b) (seed eq. 10: ½, 1; ref.: 2, 2)."""
    slack_mass_coeff: float = 2.0
    """Growing and slack: ``L̈ = F/(c·M_T)`` (seed eq. 8: ½; reference: 2)."""
    brake_when_slack: bool = False
    """Seed eq. 8 keeps the brake force F_C on the tip when slack; the reference drops it."""
    gauge_drive: bool = True
    """Eversion force from gauge ``½(P − Patm)·πR²`` (reference) or absolute ``½P·πR²`` (eq. 6)."""
    end_stop_exponent: float = 17.0
    """End-stop force ``(L/Lmax)^n × scale`` (seed eq. 17: n = 7; reference: 17)."""
    end_stop_half_gauge: bool = True
    """End-stop scale ``½(Psource − Patm)·πR²`` (reference) or ``Psource·πR²`` (seed eq. 17)."""
    switch_on_previous_pressure: bool = True
    """Decide GROWING/STUCK on the previous step's drive pressure (reference) or the current one."""
    transition_table: str = _choice(TABLE_REFERENCE, TRANSITION_TABLES)
    """``reference``: the reference code's four-state table; ``independent``: eqs. 19 and 21."""
    slack_threshold_m: float = 0.001
    """Crumple length above which the reel is SLACK (reference: 1 mm; seed eq. 21: 0, taken as
    1 µm so that round-off in rθ − L cannot chatter the mode)."""
    L0_m: float = 0.0025
    """Initial everted length (seed §2.1: 0; reference: 2.5 mm)."""
    reel_frozen_when_stuck: bool = True
    """Reference: θ and θ̇ hold while STUCK and θ is locked to payout·L/r while growing taut;
    seed: the brake runs the reel down (eqs. 9, 13) and θ is integrated whenever not taut."""
    threshold_lock_fraction: float = 0.0075
    """Crossover lock: thresholds closer than this fraction of their mean freeze at mean ∓ half of
    it (reference); 0 disables the lock."""
    resistance_split: bool = True
    """Reference: ``ET_Res_ratio·Rsource`` source→C1 and ``(1 − ratio)·Rsource`` C1→C2 (one
    compartment: Rsource). Seed: Rsource source→C1 and ``R_T(L) = ratio·Rsource +
    ET_Res_per_m·L`` C1→C2."""
    initial_moles_exclude_supply_line: bool = True
    """Reference quirk: one-compartment initial moles for Vhousing + tube only (P(0) ≈ 92 kPa)."""
    supply_dynamics: bool = False
    """The supply pressure varies in time: it rises from Patm with time constant
    ``supply_ramp_s`` (and a disturbance ``supply_sine_Pa`` at ``supply_sine_hz``); off: the
    constant Thevenin source of eq. 14. The smooth model then carries time as a state."""

    def __post_init__(self) -> None:
        self._check_kinds()
        if self.compartments not in (1, 2):
            raise EtidError(f"model option compartments={self.compartments!r}: expected 1 or 2")
        if self.split not in (SPLIT_HOUSING, SPLIT_SUPPLY_LINE):
            raise EtidError(
                f"model option split={self.split!r}: expected {SPLIT_HOUSING} or "
                f"{SPLIT_SUPPLY_LINE}"
            )
        if self.switching not in (SWITCH_PRESSURE, SWITCH_FORCE):
            raise EtidError(
                f"model option switching={self.switching!r}: expected pressure or force"
            )
        if self.radius_profile not in RADIUS_PROFILES:
            raise EtidError(
                f"model option radius_profile={self.radius_profile!r}: expected one of "
                + ", ".join(RADIUS_PROFILES)
            )
        if self.radius_profile == "table":
            tab = self.radius_table
            if not tab or len(tab) < 2:
                raise EtidError("radius_profile 'table' needs radius_table with ≥ 2 (L, R) rows")
            L = np.array([r[0] for r in tab], float)
            R = np.array([r[1] for r in tab], float)
            if not (np.all(np.isfinite(L)) and np.all(np.diff(L) > 0)):
                raise EtidError("radius_table: L must be finite and strictly increasing")
            if not (np.all(np.isfinite(R)) and np.all(R > 0)):
                raise EtidError("radius_table: R must be finite and > 0 m")
        if self.compartments == 2 and self.split == SPLIT_HOUSING and self.L0_m <= 0:
            raise EtidError(
                "two compartments with the housing split need an initial tube length L0_m > 0 "
                "(the tube compartment has no volume at L = 0); e.g. L0_m=0.0025 as in evtmod"
            )
        if self.transition_table not in (TABLE_REFERENCE, TABLE_INDEPENDENT):
            raise EtidError(
                f"model option transition_table={self.transition_table!r}: expected "
                f"{TABLE_REFERENCE} or {TABLE_INDEPENDENT}"
            )

    def _check_kinds(self) -> None:
        """Each option of the kind its default has: a flag is ``true``/``false``, a count an
        integer, a number finite (never a flag), a choice text. ``compartments = true`` or
        ``payout_ratio = "2"`` is an error, not 1 or 2."""
        for f in fields(self):
            v = getattr(self, f.name)
            d = f.default
            if isinstance(d, bool):
                ok, want = isinstance(v, bool | np.bool_), "true or false"
            elif isinstance(d, int):
                ok, want = isinstance(v, int | np.integer) and not isinstance(v, bool), "an integer"
            elif isinstance(d, float):
                ok = isinstance(v, int | float | np.number) and not isinstance(v, bool | np.bool_)
                ok, want = ok and bool(np.isfinite(v)), "a finite number"
            elif isinstance(d, str):
                ok, want = isinstance(v, str), "text"
            elif isinstance(d, tuple):
                ok = isinstance(v, tuple | list) and all(
                    isinstance(x, int | float | np.number) and not isinstance(x, bool) for x in v
                )
                ok, want = ok and len(v) == len(d), f"{len(d)} numbers"
            else:
                continue
            if not ok:
                raise EtidError(f"model option {f.name}={v!r}: expected {want}")
        for name in ("L0_m", "slack_threshold_m", "inner_mass_extra_m", "inner_mass_min_kg"):
            if getattr(self, name) < 0:
                raise EtidError(f"model option {name}={getattr(self, name)!r}: expected ≥ 0")
        for name in ("payout_ratio", "slack_mass_coeff", "end_stop_exponent"):
            if getattr(self, name) <= 0:
                raise EtidError(f"model option {name}={getattr(self, name)!r}: expected > 0")
        if min(self.taut_mass_coeffs) <= 0:
            raise EtidError(
                f"model option taut_mass_coeffs={self.taut_mass_coeffs!r}: expected both > 0"
            )
        if not 0 <= self.threshold_lock_fraction < 1:
            raise EtidError(
                f"model option threshold_lock_fraction={self.threshold_lock_fraction!r}: "
                "expected 0 ≤ fraction < 1"
            )

    def replace(self, **changes: Any) -> ModelOptions:
        """A copy with some options changed (unknown names are an error)."""
        names = {f.name for f in fields(self)}
        bad = sorted(set(changes) - names)
        if bad:
            raise EtidError(f"unknown model option {bad[0]!r}: expected one of {sorted(names)}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["taut_mass_coeffs"] = list(self.taut_mass_coeffs)
        if self.radius_table is not None:
            d["radius_table"] = [list(r) for r in self.radius_table]
        else:
            d.pop("radius_table")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelOptions:
        d = dict(d)
        if "taut_mass_coeffs" in d:
            d["taut_mass_coeffs"] = tuple(float(x) for x in d["taut_mass_coeffs"])
        if d.get("radius_table") is not None:
            d["radius_table"] = tuple(tuple(float(x) for x in r) for r in d["radius_table"])
        return cls().replace(**d)

    def radius_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Breakpoints of the table profile (two zeros when not used)."""
        if self.radius_table is None:
            return np.zeros(2), np.ones(2)
        tab = np.asarray(self.radius_table, float)
        return tab[:, 0].copy(), tab[:, 1].copy()

    def encoded(self) -> OptionVector:
        """The options as the simulators see them (:data:`OptionVector`): numbers and flags as
        they are, a choice as its index in its choices, a pair as two named numbers."""
        values: list[Any] = []
        for f in fields(self):
            v = getattr(self, f.name)
            if not f.metadata.get("encoded", True):
                continue
            if "choices" in f.metadata:
                values.append(f.metadata["choices"].index(v))
            elif "encoded_as" in f.metadata:
                values.extend(float(x) for x in v)
            elif isinstance(v, bool):
                values.append(v)
            elif isinstance(v, int):
                values.append(v)
            else:
                values.append(float(v))
        return OptionVector(*values)


def _encoded_names() -> list[str]:
    names: list[str] = []
    for f in fields(ModelOptions):
        if not f.metadata.get("encoded", True):
            continue
        names.extend(f.metadata.get("encoded_as", (f.name,)))
    return names


OptionVector = namedtuple("OptionVector", _encoded_names(), module=__name__)
"""The model options as the compiled kernel and the smooth model read them (``o.split``,
``o.taut_mass_coeff``, ...), generated from :class:`ModelOptions`' fields: a new option is one
field there and nothing else."""


EVTMOD = ModelOptions()

SEED = ModelOptions(
    compartments=1,
    split=SPLIT_HOUSING,
    payout_ratio=1.0,
    inner_mass_extra_m=0.0,
    inner_mass_min_kg=1.0e-5,
    taut_mass_coeffs=(0.5, 1.0),
    slack_mass_coeff=0.5,
    brake_when_slack=True,
    gauge_drive=False,
    end_stop_exponent=7.0,
    end_stop_half_gauge=False,
    switch_on_previous_pressure=False,
    transition_table=TABLE_INDEPENDENT,
    slack_threshold_m=1.0e-6,
    L0_m=0.0,
    reel_frozen_when_stuck=False,
    threshold_lock_fraction=0.0,
    resistance_split=False,
    initial_moles_exclude_supply_line=False,
)


def preset(name: str, **overrides: Any) -> ModelOptions:
    """Options of a named preset (``seed`` or ``evtmod``) with optional overrides."""
    if name == PRESET_EVTMOD:
        base = EVTMOD
    elif name == PRESET_SEED:
        base = SEED
    else:
        raise EtidError(f"unknown preset {name!r}: expected one of {', '.join(PRESETS)}")
    return base.replace(**overrides) if overrides else base
