"""The parameter registry: every parameter of the seed's Table 1 and of the model, once.

Each :class:`Parameter` carries its name, symbol, unit, role (known / free / nuisance), default,
bounds (Table 1's ranges for the free ones; ``wide`` bounds motivated by the physics), scale,
description, source and the author's key in his parameter files. The model declares its
parameters here; a fit configuration decides which are free (like lmfit's ``vary``).

>>> from etid.model.registry import REGISTRY
>>> REGISTRY["Psource"].unit
'Pa'
>>> REGISTRY["PBA_static"].bounds
(107000.0, 118500.0)
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from etid.constants import ROLE_FREE, ROLE_KNOWN, ROLE_NUISANCE, ROLES
from etid.errors import EtidError

BOUNDS_TABLE = "table"
BOUNDS_WIDE = "wide"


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
    ),
    _p("rReel", "r", "m", ROLE_KNOWN, 0.0109, "reel radius", "CAD model"),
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
    ),
    _p("RT", "RT", "J/mol", ROLE_KNOWN, 2456.0, "gas constant × temperature (295.4 K)", T1),
    _p(
        "moles_per_m3",
        "ρ_n",
        "mol/m³",
        ROLE_KNOWN,
        1.0 / 0.02241,
        "converts source flow (m³/s) to molar flow (eq. 15); the author's 1/0.02241",
        "unitConv.txt",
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
    ),
    _p(
        "Vsupply_fraction",
        "V_s/V_h",
        "1",
        ROLE_KNOWN,
        0.1,
        "supply-line volume as a fraction of Vhousing (split supply_line)",
        "reference code",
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
    ),
    _p(
        "F_halt0",
        "F₁(0)",
        "N",
        ROLE_KNOWN,
        18.0,
        "force-switching stop threshold at L = 0 (eq. 20)",
        "reference code",
    ),
    _p(
        "F_break0",
        "F₂(0)",
        "N",
        ROLE_KNOWN,
        26.0,
        "force-switching break-away threshold at L = 0 (eq. 20)",
        "reference code",
    ),
    _p(
        "dF1dL",
        "dF/dL",
        "N/m",
        ROLE_KNOWN,
        3.6364,
        "force thresholds converge by ½·dF1dL·L each (eq. 20)",
        "reference-fits",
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
        wide_bounds=(-1.0, 2.0),
        typical=0.1,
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


def check_value(name: str, value: float, *, where: str = "") -> float:
    """Validate one value: a finite number for a registered parameter."""
    p = REGISTRY[name]
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise EtidError(
            f"{where}parameter {name!r} = {value!r}: expected a number in {p.unit}"
        ) from None
    if not np.isfinite(v):
        raise EtidError(f"{where}parameter {name!r} = {value!r}: expected a finite number")
    return v
