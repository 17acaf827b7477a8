"""The parameter registry: every parameter of the seed's Table 1 and of the model, once.

Each :class:`Parameter` carries its name, symbol, unit, role (known / free / nuisance), default,
physical domain, bounds (Table 1's ranges for the free ones; ``wide`` bounds motivated by the
physics), scale, description, source and the author's key in his parameter files. The model
declares its parameters here; a fit configuration decides which are free (like lmfit's
``vary``).

The **domain** is what a value can physically be (a radius > 0, a fraction in (0, 1), an
absolute pressure between 0.5 and 10 bar ...), wide enough for every parameter set the author
wrote and narrow enough that the exact simulator stays finite at its default step. Every reader
(parameter files, rig files, saved fits, the command line) refuses a value outside it with
:func:`check_value`; the bounds of a fit lie inside it.

The registry sits below both the data and the model layers: it describes parameters and
imports nothing of etid but the errors and constants.

>>> from etid.model.registry import REGISTRY
>>> REGISTRY["Psource"].unit
'Pa'
>>> REGISTRY["PBA_static"].bounds
(107000.0, 118500.0)
"""

from __future__ import annotations

import difflib
import math
import numbers
import re
from collections import namedtuple
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from etid.constants import ROLE_FREE, ROLE_KNOWN, ROLE_NUISANCE, ROLES
from etid.errors import EtidError

BOUNDS_TABLE = "table"
BOUNDS_WIDE = "wide"


def _num(x: float) -> str:
    """A limit as a short number: 0.01, 1e6, 1.2e5."""
    text = f"{x:.6g}"
    return re.sub(
        r"e([+-])0*(\d)", lambda m: "e" + ("-" if m.group(1) == "-" else "") + m.group(2), text
    )


@dataclass(frozen=True)
class Domain:
    """The values a parameter can physically take: an interval, each end open or closed.

    >>> Domain(0.0, math.inf, lower_open=True).describe("Rsource", "Pa·s/m³")
    'Rsource > 0 Pa·s/m³'
    >>> 0.5 in Domain(0.0, 1.0, True, True)
    True
    """

    lower: float = -math.inf
    upper: float = math.inf
    lower_open: bool = False
    upper_open: bool = False

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        v = float(value)
        if not math.isfinite(v):
            return False
        above = v > self.lower if self.lower_open else v >= self.lower
        below = v < self.upper if self.upper_open else v <= self.upper
        return above and below

    def interval(self) -> str:
        """The domain in interval notation: ``(0, 1000]``, ``[1e6, 1e12]``."""
        lo = "(" if self.lower_open or not math.isfinite(self.lower) else "["
        hi = ")" if self.upper_open or not math.isfinite(self.upper) else "]"
        a = _num(self.lower) if math.isfinite(self.lower) else "-inf"
        b = _num(self.upper) if math.isfinite(self.upper) else "inf"
        return f"{lo}{a}, {b}{hi}"

    def describe(self, name: str = "x", unit: str = "") -> str:
        """The domain as an inequality: ``0 < ET_Res_ratio < 1``, ``Kdrag ≥ 0 N·s/m``."""
        lo = "<" if self.lower_open else "≤"
        hi = "<" if self.upper_open else "≤"
        unit = f" {unit}" if unit and unit != "1" else ""
        if math.isfinite(self.lower) and math.isfinite(self.upper):
            return f"{_num(self.lower)} {lo} {name} {hi} {_num(self.upper)}{unit}"
        if math.isfinite(self.lower):
            return f"{name} {'>' if self.lower_open else '≥'} {_num(self.lower)}{unit}"
        if math.isfinite(self.upper):
            return f"{name} {hi} {_num(self.upper)}{unit}"
        return f"{name} a finite number{unit}"


def positive(upper: float = math.inf) -> Domain:
    """``0 < x ≤ upper``."""
    return Domain(0.0, upper, lower_open=True)


def nonnegative(upper: float = math.inf) -> Domain:
    """``0 ≤ x ≤ upper``."""
    return Domain(0.0, upper)


def between(lower: float, upper: float) -> Domain:
    """``lower ≤ x ≤ upper``."""
    return Domain(lower, upper)


ABS_PRESSURE = between(5.0e4, 1.0e6)
"""An absolute pressure of the rig: 0.5 to 10 bar (a source, a threshold)."""


@dataclass(frozen=True)
class Parameter:
    """One model parameter (SI units)."""

    name: str
    symbol: str
    unit: str
    role: str
    default: float
    description: str
    source: str
    bounds: tuple[float, float] | None = None
    """Table 1's range (free parameters) or a prior range (brake torque, nuisance)."""
    wide_bounds: tuple[float, float] | None = None
    """Physically motivated wider range (``--bounds wide``)."""
    scale: str = "linear"
    """``linear`` or ``log``: how the optimiser sees it."""
    typical: float | None = None
    """Typical magnitude, used to scale decision variables to O(1)."""
    offset: float = 0.0
    """Subtracted before scaling: decision variable = (value − offset)/typical (absolute
    pressures are seen as gauge, in units of 10 kPa)."""
    author_key: str | None = None
    """Key in the author's parameter files, when it differs from ``name``."""
    in_model: bool = True
    """False for sensor (nuisance) parameters that the simulators never see."""
    domain: Domain = Domain()
    """What the value can physically be (every reader refuses values outside it)."""

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"{self.name}: role {self.role!r} not in {ROLES}")

    def bounds_for(self, kind: str = BOUNDS_TABLE) -> tuple[float, float]:
        """Bounds of a kind (``table`` or ``wide``), falling back to the other, else ±inf."""
        if kind == BOUNDS_WIDE and self.wide_bounds is not None:
            return self.wide_bounds
        if self.bounds is not None:
            return self.bounds
        if self.wide_bounds is not None:
            return self.wide_bounds
        return (-np.inf, np.inf)

    @property
    def magnitude(self) -> float:
        if self.typical is not None:
            return self.typical
        return abs(self.default) if self.default != 0 else 1.0


def _p(*args, **kw) -> Parameter:
    return Parameter(*args, **kw)


T1 = "seed Table 1"
_PARAMETERS: tuple[Parameter, ...] = (
    # ---- known: rig and physics -------------------------------------------------------------
    _p(
        "ET_radius",
        "R₀",
        "m",
        ROLE_KNOWN,
        0.0125,
        "everting tube radius (R(L) = R₀ unless a profile is set)",
        "tube design; " + T1,
        domain=between(1e-3, 1.0),
    ),
    _p(
        "rReel", "r", "m", ROLE_KNOWN, 0.0109, "reel radius", "CAD model", domain=between(1e-3, 1.0)
    ),
    _p(
        "J",
        "J",
        "kg·m²",
        ROLE_KNOWN,
        2.62e-4,
        "reel rotational inertia (high-inertia reel as "
        "used in the author's final sets; Table 1: 5.1e-4)",
        "design and testing (Lewis 2024)",
        wide_bounds=(1e-5, 2e-3),
        domain=between(1e-8, 1.0),
    ),
    _p(
        "Vhousing",
        "V_h",
        "m³",
        ROLE_KNOWN,
        1.26e-3,
        "net housing air volume",
        "CAD model; Table 1: 1.256e-3",
        wide_bounds=(2e-4, 5e-3),
        author_key="Vhousing_m3",
        domain=between(1e-5, 1.0),
    ),
    _p(
        "et_MPM",
        "m_T'",
        "kg/m",
        ROLE_KNOWN,
        3.2e-3,
        "tubing mass per metre (Table 1's 0.1 kg "
        "is a typo: 2-mil LDPE of 1.5 in flat width ≈ 3.5 g/m)",
        "measured",
        domain=between(1e-5, 1.0),
    ),
    _p(
        "Patm",
        "P_atm",
        "Pa",
        ROLE_KNOWN,
        101320.0,
        "atmospheric pressure assumed by the model (the lab's was not recorded)",
        T1,
        author_key="Patmosphere",
        domain=between(3.0e4, 1.2e5),
    ),
    _p(
        "RT",
        "RT",
        "J/mol",
        ROLE_KNOWN,
        2456.0,
        "gas constant × temperature (295.4 K)",
        T1,
        domain=between(500.0, 1.0e4),
    ),
    _p(
        "moles_per_m3",
        "ρ_n",
        "mol/m³",
        ROLE_KNOWN,
        1.0 / 0.02241,
        "converts source flow (m³/s) to molar flow (eq. 15); the author's 1/0.02241",
        "unitConv.txt",
        domain=between(1.0, 1000.0),
    ),
    _p(
        "alpha_stop",
        "α",
        "1/s",
        ROLE_KNOWN,
        20.0,
        "stop decay rate of L̇ while STUCK (eq. 12; time constant 0.05 s)",
        "reference code (golden trajectories)",
        wide_bounds=(2.0, 200.0),
        domain=positive(1000.0),
    ),
    _p(
        "Vsupply_fraction",
        "V_s/V_h",
        "1",
        ROLE_KNOWN,
        0.1,
        "supply-line volume as a fraction of Vhousing (split supply_line)",
        "reference code",
        domain=between(0.01, 1.0),
    ),
    _p(
        "ET_Res_per_m",
        "R_T'",
        "Pa·s/m⁴",
        ROLE_KNOWN,
        1.2e-4,
        "tube flow resistance per metre "
        "of everted length in R_T(L) (seed §6.2; no effect in the reference split)",
        "reference-fits",
        domain=nonnegative(1e12),
    ),
    _p(
        "F_halt0",
        "F₁(0)",
        "N",
        ROLE_KNOWN,
        18.0,
        "force-switching stop threshold at L = 0 (eq. 20)",
        "reference code",
        domain=nonnegative(1e4),
    ),
    _p(
        "F_break0",
        "F₂(0)",
        "N",
        ROLE_KNOWN,
        26.0,
        "force-switching break-away threshold at L = 0 (eq. 20)",
        "reference code",
        domain=nonnegative(1e4),
    ),
    _p(
        "dF1dL",
        "dF/dL",
        "N/m",
        ROLE_KNOWN,
        3.6364,
        "force thresholds converge by ½·dF1dL·L each (eq. 20)",
        "reference-fits",
        domain=nonnegative(1e5),
    ),
    _p(
        "G_leak",
        "G",
        "m³/(s·Pa)",
        ROLE_KNOWN,
        0.0,
        "linear leak out of the housing, G·(P − Patm) (0 = off; physical domain G ≥ 0; the "
        "July fills measured ≈ 1.2e-9, docs/notes/fills.md)",
        "candidate effect `leak` (etid.diagnose); fixed-volume fills",
        bounds=(0.0, 5e-9),
        wide_bounds=(0.0, 3e-8),
        typical=1e-9,
        domain=nonnegative(1e-6),
    ),
    _p(
        "Tau_static_excess",
        "Δτ_s",
        "N·m",
        ROLE_KNOWN,
        0.0,
        "static friction: break-away brake torque above the Coulomb torque, falling off with "
        "the speed as 1/(1 + (L̇/v_s)²) (0 = off; physical domain ≥ 0)",
        "candidate effect `static_friction` (etid.diagnose)",
        bounds=(0.0, 0.02),
        wide_bounds=(0.0, 0.08),
        typical=5e-3,
        domain=nonnegative(0.1),
    ),
    _p(
        "stribeck_speed_m_s",
        "v_s",
        "m/s",
        ROLE_KNOWN,
        0.05,
        "speed over which the static friction falls off to the Coulomb torque",
        "candidate effect `static_friction` (etid.diagnose)",
        wide_bounds=(1e-3, 0.2),
        domain=between(1e-4, 3.0),
    ),
    _p(
        "radius_slope_per_m",
        "κ",
        "1/m",
        ROLE_KNOWN,
        0.0,
        "linear taper of the tube radius, R(L)·(1 + κ·L) (0 = off; physical domain 1 + κ·L > 0)",
        "candidate effect `radius_profile` (etid.diagnose)",
        bounds=(-0.6, 1.0),
        wide_bounds=(-0.6, 2.0),
        typical=0.1,
        domain=between(-0.6, 2.0),
    ),
    _p(
        "polytropic_n",
        "n",
        "1",
        ROLE_KNOWN,
        1.0,
        "polytropic index of the gas, P·Vⁿ = const (1 = isothermal, eqs. 5 and 15; 1.4 = "
        "adiabatic air)",
        "candidate effect `polytropic_gas` (etid.diagnose)",
        bounds=(1.0, 1.4),
        wide_bounds=(1.0, 1.67),
        typical=0.1,
        offset=1.0,
        domain=between(1.0, 1.67),
    ),
    _p(
        "supply_ramp_s",
        "τ_s",
        "s",
        ROLE_KNOWN,
        0.0,
        "time constant of the supply pressure's rise from Patm to Psource after the valve "
        "opens (with the model option supply_dynamics; 0 = a step)",
        "candidate effect `supply_ramp` (etid.diagnose)",
        bounds=(1e-3, 1.0),
        wide_bounds=(1e-4, 3.0),
        typical=0.1,
        domain=nonnegative(10.0),
    ),
    _p(
        "Kdrag_v2",
        "K_v2",
        "N·s²/m²",
        ROLE_KNOWN,
        0.0,
        "quadratic (wall) drag K_v2·L̇·|L̇| on the tip, growing with the speed squared (0 = "
        "none; a test effect outside the diagnosis's library)",
        "etid.diagnose benchmark",
        wide_bounds=(0.0, 200.0),
        domain=nonnegative(1.0e4),
    ),
    _p(
        "supply_sine_Pa",
        "A_s",
        "Pa",
        ROLE_KNOWN,
        0.0,
        "amplitude of a sinusoidal supply-pressure disturbance (with supply_dynamics; 0 = "
        "none; a test effect outside the diagnosis's library)",
        "etid.diagnose benchmark",
        wide_bounds=(0.0, 5000.0),
        domain=nonnegative(5.0e4),
    ),
    _p(
        "supply_sine_hz",
        "f_s",
        "Hz",
        ROLE_KNOWN,
        2.0,
        "frequency of the sinusoidal supply-pressure disturbance",
        "etid.diagnose benchmark",
        wide_bounds=(0.1, 20.0),
        domain=nonnegative(100.0),
    ),
    # ---- free: Table 1 ----------------------------------------------------------------------
    _p(
        "Lmax",
        "L_max",
        "m",
        ROLE_FREE,
        0.6,
        "tube length where the end stop engages (Table 1 "
        "lists it Known, 0.5–0.8 m, but the author matched it to the end length)",
        "tube design & fitting; " + T1,
        bounds=(0.5, 0.8),
        wide_bounds=(0.3, 1.6),
        domain=between(1e-3, 100.0),
    ),
    _p(
        "Tau_coulomb",
        "τ_c",
        "N·m",
        ROLE_FREE,
        3.2e-3,
        "Coulomb brake torque on the reel "
        "(never recorded per friction setting: prior range, rig.toml)",
        "design and testing; prior",
        bounds=(0.5e-3, 20e-3),
        wide_bounds=(0.0, 0.08),
        typical=5e-3,
        domain=nonnegative(10.0),
    ),
    _p(
        "ET_Res_ratio",
        "ρ_R",
        "1",
        ROLE_FREE,
        0.3,
        "resistance split ratio (reference: source→C1 share of Rsource; seed: R_T = ratio·Rsource)",
        T1,
        bounds=(0.3, 0.6),
        wide_bounds=(0.02, 0.98),
        domain=between(0.01, 0.99),
    ),
    _p(
        "K2drag",
        "K_2D",
        "N·s/m²",
        ROLE_FREE,
        1.0,
        "length-proportional viscous drag coefficient (eq. 16)",
        T1,
        bounds=(0.16, 4.0),
        wide_bounds=(0.0, 50.0),
        domain=between(-1e4, 1e4),
    ),
    _p(
        "Kdrag",
        "K_D",
        "N·s/m",
        ROLE_FREE,
        2.0,
        "viscous drag coefficient (eq. 16)",
        T1,
        bounds=(0.15, 6.0),
        wide_bounds=(0.0, 100.0),
        domain=nonnegative(1e4),
    ),
    _p(
        "PBA_static",
        "P₂",
        "Pa",
        ROLE_FREE,
        113000.0,
        "break-away pressure threshold at L = 0 (eq. 19)",
        T1,
        bounds=(107000.0, 118500.0),
        wide_bounds=(95000.0, 150000.0),
        typical=1e4,
        offset=101320.0,
        domain=ABS_PRESSURE,
    ),
    _p(
        "PHalt_dyn",
        "P₁",
        "Pa",
        ROLE_FREE,
        108000.0,
        "eversion stopping pressure threshold at L = 0 (eq. 19)",
        T1,
        bounds=(61000.0, 116000.0),
        wide_bounds=(61000.0, 150000.0),
        typical=1e4,
        offset=101320.0,
        domain=ABS_PRESSURE,
    ),
    _p(
        "Psource",
        "P_s",
        "Pa",
        ROLE_FREE,
        122000.0,
        "source pressure (Thevenin, eq. 14)",
        T1,
        bounds=(118000.0, 145000.0),
        wide_bounds=(102000.0, 170000.0),
        typical=1e4,
        offset=101320.0,
        author_key="Psource_SIu",
        domain=ABS_PRESSURE,
    ),
    _p(
        "Rsource",
        "R_s",
        "Pa·s/m³",
        ROLE_FREE,
        1.0e8,
        "source resistance: slope of the P–flow load line (eq. 14)",
        T1,
        bounds=(8.0e7, 1.4e8),
        wide_bounds=(5.0e6, 1.0e9),
        scale="log",
        author_key="Rsource_SIu",
        domain=between(1e6, 1e12),
    ),
    _p(
        "threshold_taper",
        "dP/dL",
        "Pa/m",
        ROLE_FREE,
        1000.0,
        "thresholds converge by this rate with length: P₂ − taper·L, P₁ + taper·L",
        T1,
        bounds=(640.0, 3800.0),
        wide_bounds=(0.0, 20000.0),
        typical=1e3,
        author_key="Threshold Taper",
        domain=nonnegative(1e6),
    ),
    # ---- nuisance: sensors, per trial -------------------------------------------------------
    _p(
        "flow_gain",
        "g_f",
        "1",
        ROLE_NUISANCE,
        1.0,
        "flow-sensor gain: logged flow / source flow (May 2024 ≈ 0.1, the '10x hack')",
        "fitted per trial",
        bounds=(0.03, 3.0),
        scale="log",
        in_model=False,
        domain=positive(1000.0),
    ),
    _p(
        "P_offset",
        "ΔP",
        "Pa",
        ROLE_NUISANCE,
        0.0,
        "pressure-sensor offset: measured gauge = P_sensor − Patm + ΔP",
        "fitted per trial",
        bounds=(-4000.0, 4000.0),
        typical=1e3,
        in_model=False,
        domain=between(-1e5, 1e5),
    ),
    _p(
        "L_offset",
        "ΔL",
        "m",
        ROLE_NUISANCE,
        0.0,
        "reel-length offset: measured = L + ΔL (the tip sits inside the housing at t = 0)",
        "fitted per trial",
        bounds=(-0.12, 0.05),
        typical=0.01,
        in_model=False,
        domain=between(-10.0, 10.0),
    ),
    _p(
        "t_start",
        "t₀",
        "s",
        ROLE_NUISANCE,
        0.0,
        "data time at which the model starts from rest (valve opening)",
        "fitted per trial",
        bounds=(-0.5, 0.0),
        typical=0.1,
        in_model=False,
        domain=between(-600.0, 600.0),
    ),
    *(
        _p(
            f"{signal}_{kind}_s",
            f"{sym}_{signal[0]}",
            "s",
            ROLE_NUISANCE,
            0.0,
            f"{signal} sensor: {what} (0 = none; etid.model.sensors)",
            "sensor model; measured in the fixed-volume fills for the flow",
            bounds=(0.0, 0.3),
            typical=0.05,
            in_model=False,
            domain=nonnegative(10.0),
        )
        for signal in ("pressure", "flow")
        for kind, sym, what in (
            ("delay", "τ_d", "pure delay"),
            ("lag", "τ", "first-order lag time constant"),
        )
    ),
)


class Registry(Mapping[str, Parameter]):
    """Ordered, read-only mapping name → :class:`Parameter`, with author-key lookup."""

    def __init__(self, params: tuple[Parameter, ...]) -> None:
        self._by_name = {p.name: p for p in params}
        self._by_author = {p.author_key: p.name for p in params if p.author_key}

    def __getitem__(self, name: str) -> Parameter:
        try:
            return self._by_name[name]
        except KeyError:
            raise EtidError(
                f"unknown parameter {name!r}: expected one of {', '.join(self._by_name)}"
            ) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_name)

    def __len__(self) -> int:
        return len(self._by_name)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    @property
    def author_keys(self) -> list[str]:
        """The author's names of parameters that he spells differently (``Psource_SIu``)."""
        return list(self._by_author)

    def canonical(self, key: str) -> str | None:
        """etid name for an etid or author key (``Psource_SIu`` → ``Psource``), else None."""
        if key in self._by_name:
            return key
        return self._by_author.get(key)

    def names(self, role: str | None = None) -> list[str]:
        return [n for n, p in self._by_name.items() if role is None or p.role == role]

    @property
    def model_names(self) -> list[str]:
        """Parameters the simulators see, in the order of :data:`MODEL_INDEX`."""
        return [n for n, p in self._by_name.items() if p.in_model]

    def table(self):
        import pandas as pd

        rows = []
        for p in self._by_name.values():
            lo, hi = p.bounds if p.bounds else (np.nan, np.nan)
            wlo, whi = p.wide_bounds if p.wide_bounds else (np.nan, np.nan)
            rows.append(
                dict(
                    name=p.name,
                    symbol=p.symbol,
                    unit=p.unit,
                    role=p.role,
                    default=p.default,
                    lower=lo,
                    upper=hi,
                    wide_lower=wlo,
                    wide_upper=whi,
                    domain=p.domain.describe(p.name, p.unit),
                    description=p.description,
                    source=p.source,
                    author_key=p.author_key or p.name,
                )
            )
        return pd.DataFrame(rows)


REGISTRY = Registry(_PARAMETERS)

MODEL_NAMES: tuple[str, ...] = tuple(REGISTRY.model_names)
MODEL_INDEX: dict[str, int] = {n: i for i, n in enumerate(MODEL_NAMES)}
"""Position of each model parameter in the float vector the simulators take."""
ParameterIndex = namedtuple("ParameterIndex", MODEL_NAMES, module=__name__)
PARAM = ParameterIndex(*range(len(MODEL_NAMES)))
"""The same positions by attribute (``p[PARAM.Psource]``), readable by the compiled kernel."""
NUISANCE_NAMES: tuple[str, ...] = tuple(REGISTRY.names(ROLE_NUISANCE))
FREE_NAMES: tuple[str, ...] = tuple(REGISTRY.names(ROLE_FREE))


def _as_number(value: object) -> float | None:
    """A real number (or numeric text) as float; None for booleans, other text and objects."""
    if isinstance(value, bool | np.bool_):
        return None
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return None
    return None


def check_value(name: str, value: object, *, where: str = "") -> float:
    """Validate one value of a registered parameter: a real number or numeric text (a boolean
    is not a number), finite, inside the parameter's physical :class:`Domain`. ``where``
    prefixes the one-line error (``"my.toml: "``).

    >>> check_value("Rsource", 1.0e8)
    100000000.0
    >>> check_value("Kdrag", -1.0)
    Traceback (most recent call last):
    ...
    etid.errors.EtidError: parameter 'Kdrag' = -1.0: outside its domain 0 ≤ Kdrag ≤ 10000 N·s/m
    """
    p = REGISTRY[name]
    v = _as_number(value)
    if v is None:
        raise EtidError(
            f"{where}parameter {name!r} = {value!r}: expected a number in {p.unit} "
            f"({p.domain.describe(name, p.unit)})"
        )
    if not math.isfinite(v):
        raise EtidError(
            f"{where}parameter {name!r} = {value!r}: expected a finite number "
            f"({p.domain.describe(name, p.unit)})"
        )
    if v not in p.domain:
        raise EtidError(
            f"{where}parameter {name!r} = {value!r}: outside its domain "
            f"{p.domain.describe(name, p.unit)}"
        )
    return v


def check_consistent(values: Mapping[str, float], *, where: str = "") -> None:
    """Checks that involve several parameters (``values``: every model parameter).

    The drag coefficient ``Kdrag + K2drag·L`` (eq. 16) must stay ≥ 0 up to the end stop: the
    author's sets use K2drag < 0 (2comp/set7, set8), never a negative drag.
    """
    k1, k2, lmax = values["Kdrag"], values["K2drag"], values["Lmax"]
    if k1 + min(k2, 0.0) * lmax < 0:
        raise EtidError(
            f"{where}Kdrag + K2drag·Lmax = {k1:g} + ({k2:g})·{lmax:g} = {k1 + k2 * lmax:.4g} "
            "N·s/m: expected a drag coefficient ≥ 0 up to the end stop (eq. 16)"
        )


def suggest(key: str, candidates: Iterator[str] | list[str] | None = None) -> str:
    """`` (did you mean 'ET_radius'?)`` for a misspelt parameter name, else ``""``."""
    names = list(candidates) if candidates is not None else [*REGISTRY, *REGISTRY.author_keys]
    close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
    if not close:
        lowered = {n.casefold(): n for n in names}
        hit = difflib.get_close_matches(key.casefold(), list(lowered), n=1, cutoff=0.6)
        close = [lowered[hit[0]]] if hit else []
    return f" (did you mean {close[0]!r}?)" if close else ""
