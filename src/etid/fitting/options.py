"""Options of a fit: model, free and nuisance parameters, bounds, weights, budget and solver.

Saved with every result; their digest decides when a refit is due. :meth:`FitOptions.quick` is
the one definition of a quick look (``--fast``, ``$ETID_FAST``).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

from etid.constants import PRESET_EVTMOD
from etid.errors import EtidError
from etid.model.options import preset
from etid.model.registry import BOUNDS_TABLE, BOUNDS_WIDE, NUISANCE_NAMES, REGISTRY, check_value

DEFAULT_FREE = (
    "Psource",
    "Rsource",
    "ET_Res_ratio",
    "Kdrag",
    "K2drag",
    "PBA_static",
    "PHalt_dyn",
    "threshold_taper",
    "Tau_coulomb",
    "Lmax",
)
DEFAULT_NUISANCE = ("flow_gain", "P_offset", "L_offset", "t_start")
DEFAULT_WEIGHTS = {"pressure": 1.8, "flow": 1.0, "length": 2.0, "speed": 0.5}
"""Relative weights of the signals after their noise levels are re-estimated from the
residuals (each signal then counts ~1). Pressure ×1.8: plain least squares trades pressure
for length (the first probe on tube1_t2); length ×2: the flow carries the sensor's lag, which
the model lacks, and would otherwise pull the growth curve off. A deliberate choice."""
IPOPT_OPTIONS: tuple[tuple[str, float | int | str], ...] = (
    ("tol", 1e-7),
    ("acceptable_tol", 1e-2),
    ("acceptable_constr_viol_tol", 1e-3),
    ("acceptable_obj_change_tol", 1e-4),
    ("acceptable_iter", 6),
    ("mu_strategy", "adaptive"),
)
"""IPOPT's options for every multiple-shooting stage (the iteration cap is per stage)."""
NOISE_FLOOR_FRACTION = 0.02
"""Noise level per signal = max(point-to-point noise, 2 % of the signal's range): the lab's
files are processed (smoothed), so their point-to-point noise is far below what any model
reaches, and would let one signal dominate."""


SEARCHES = ("global", "shooting")
"""How a fit searches (:attr:`FitOptions.search`)."""
QUICK_BUDGET: dict[str, Any] = {
    "search": "shooting",
    "n_screen": 128,
    "n_polish": 1,
    "polish_maxfev": 300,
    "stages": ((3.0, 5e-3, 1e-2, 40), (1.0, 3e-3, 6e-3, 20)),
}
"""The budget of a quick look (:meth:`FitOptions.quick`), besides its two starts."""


@dataclass(frozen=True)
class FitOptions:
    """Options of a fit (saved with every result; their hash decides when a refit is due)."""

    preset: str = PRESET_EVTMOD
    compartments: int = 2
    split: str | None = None
    bounds: str = BOUNDS_TABLE
    free: tuple[str, ...] = DEFAULT_FREE
    nuisance: tuple[str, ...] = DEFAULT_NUISANCE
    fixed: tuple[tuple[str, float], ...] = ()
    """Model parameters held at given values (over the rig's and the registry's), e.g. a
    source identified from the fixed-volume fills."""
    t_end_s: float = 8.0
    weights: tuple[tuple[str, float], ...] = tuple(DEFAULT_WEIGHTS.items())
    noise_floor_fraction: float = NOISE_FLOOR_FRACTION
    reweight: bool = True
    """After the first stage, set each signal's noise level to its residual RMS (maximum
    likelihood with unknown per-signal variances), so that no signal is traded away."""
    dt_exact_s: float = 2.5e-4
    seed: int = 0
    n_screen: int = 512
    n_starts: int = 4
    n_polish: int = 2
    """Nelder–Mead polishes from the best distinct candidates."""
    n_burst_starts: int = 6
    """Polishes started from the thresholds the data's bursts show (trials with ≥ 2 bursts)."""
    stages: tuple[tuple[float, float, float, int], ...] = (
        (3.0, 5e-3, 1e-2, 60),
        (1.0, 3e-3, 6e-3, 40),
        (0.3, 1.5e-3, 3.5e-3, 25),
    )
    """Continuation: (smoothing, mode time constant [s], max RK4 step [s], IPOPT iterations)
    per stage; RK4 steps resolve the mode time constant (step ≲ 2.5 τ_g)."""
    ipopt: tuple[tuple[str, float | int | str], ...] = IPOPT_OPTIONS
    """IPOPT options (name, value); ``max_iter`` comes from ``stages``."""
    ipopt_print_level: int = 0
    """IPOPT's print level (0–12), to debug a stage (``--verbose`` twice: 5)."""
    min_threshold_gap_Pa: float = 300.0
    prior_weight: float = 1e-2
    polish: bool = True
    polish_maxfev: int = 1000
    reference_start: bool = False
    """Also start from the author's hand-tuned set for the trial (off: fits use no hand tuning)."""
    physical_start: bool = True
    """Start the model at atmospheric pressure in every compartment model (a rig starts at
    rest, open to the atmosphere). False keeps the reference code's one-compartment start at
    P(0) ≈ 92 kPa (model option ``initial_moles_exclude_supply_line``), for its golden runs."""
    search: str = "global"
    """``global``: after the multiple-shooting stages (proposals), the staged identification
    of the seed's §5 and independent CMA-ES runs with a Nelder–Mead finish on the exact
    simulator's profiled likelihood (:mod:`etid.fitting.optimum`); ``shooting``: the stages
    and the Nelder–Mead polish alone."""
    n_runs: int = 3
    """Independent CMA-ES runs of the global search (more are added, up to twice as many,
    until two agree)."""
    cma_maxfevals: int = 3000
    """Exact-simulator runs per CMA-ES run."""

    def __post_init__(self) -> None:
        if self.compartments == 1 and "ET_Res_ratio" in self.free and self.preset == PRESET_EVTMOD:
            # one compartment in the reference's split: Rsource alone feeds it, the ratio has
            # no effect on the model and is not fitted (it would only echo its start value)
            object.__setattr__(self, "free", tuple(n for n in self.free if n != "ET_Res_ratio"))
        for n in self.free:
            if REGISTRY[n].role == "nuisance" or not REGISTRY[n].in_model:
                raise EtidError(f"free parameter {n!r}: expected a model parameter")
        for n, _ in self.fixed:
            if n in self.free or not REGISTRY[n].in_model:
                raise EtidError(f"fixed parameter {n!r}: expected a model parameter not free")
        for n in self.nuisance:
            if n not in NUISANCE_NAMES:
                raise EtidError(f"nuisance parameter {n!r}: expected one of {NUISANCE_NAMES}")
        if self.bounds not in (BOUNDS_TABLE, BOUNDS_WIDE):
            raise EtidError(f"bounds {self.bounds!r}: expected table or wide")
        if self.compartments not in (1, 2) or isinstance(self.compartments, bool):
            raise EtidError(f"model {self.compartments!r}: expected one or two compartments")
        self._check_budget()

    def _check_budget(self) -> None:
        """Counts, window, step and seed as a fit can use them: refused in one line, never
        replaced by a default (``--starts 0``, ``--seed -1``, ``--t-end 0``)."""

        def integer(name: str, lowest: int) -> int:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lowest:
                raise EtidError(f"fit option {name} = {v!r}: expected an integer ≥ {lowest}")
            return v

        def number(name: str, ok, expected: str) -> None:
            v = getattr(self, name)
            good = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            if not good or not ok(v):
                raise EtidError(f"fit option {name} = {v!r}: expected {expected}")

        integer("seed", 0)
        n_screen = integer("n_screen", 0)  # 0: only the start is scored
        if integer("n_starts", 1) > n_screen + 1:
            raise EtidError(
                f"fit option n_starts = {self.n_starts}: expected at most n_screen + 1 = "
                f"{n_screen + 1} (the starts are the best screened points and the start)"
            )
        integer("n_polish", 0)
        integer("n_runs", 1)
        integer("cma_maxfevals", 10)
        if self.search not in SEARCHES:
            raise EtidError(f"fit option search = {self.search!r}: expected one of {SEARCHES}")
        integer("n_burst_starts", 0)
        integer("polish_maxfev", 1)
        if integer("ipopt_print_level", 0) > 12:
            raise EtidError(
                f"fit option ipopt_print_level = {self.ipopt_print_level}: expected ≤ 12"
            )
        number("t_end_s", lambda v: v > 0, "a window end > 0 s")
        number("dt_exact_s", lambda v: 0 < v <= 0.05, "a step in (0, 0.05] s")
        number("noise_floor_fraction", lambda v: 0 <= v < 1, "a fraction in [0, 1)")
        number("prior_weight", lambda v: v >= 0, "a weight ≥ 0")
        number("min_threshold_gap_Pa", lambda v: v >= 0, "a pressure gap ≥ 0 Pa")
        if not self.stages:
            raise EtidError("fit option stages = (): expected at least one continuation stage")
        for i, stage in enumerate(self.stages):
            ok = len(stage) == 4 and all(
                isinstance(x, int | float) and not isinstance(x, bool) and x > 0 for x in stage
            )
            if not ok or not isinstance(stage[3], int):
                raise EtidError(
                    f"fit option stages[{i}] = {stage!r}: expected (smoothing, mode time "
                    "constant s, max step s, iterations), all > 0, iterations an integer"
                )
        for signal, w in self.weights:
            if isinstance(w, bool) or not isinstance(w, int | float) or not (w >= 0):
                raise EtidError(f"fit option weights.{signal} = {w!r}: expected a weight ≥ 0")
        for n, v in self.fixed:
            check_value(n, v, where="fit option fixed: ")

    @classmethod
    def quick(cls, **overrides: Any) -> FitOptions:
        """A quick look (``--fast``, ``$ETID_FAST``): fewer screened points, starts, stages
        and polish evaluations, and no global search."""
        kw: dict[str, Any] = {"n_starts": 2, **QUICK_BUDGET}
        kw.update(overrides)
        return cls(**kw)

    @property
    def is_quick(self) -> bool:
        """The quick look's budget (screen, polish and stages of :meth:`quick`; any number
        of starts)."""
        return all(getattr(self, k) == v for k, v in QUICK_BUDGET.items())

    def kind(self) -> dict[str, Any]:
        """What makes fits comparable: the preset, compartments, split, bounds and budget
        (fits of different kinds are kept in different folders and never mixed in a table)."""
        return {
            "preset": self.preset,
            "compartments": self.compartments,
            "split": self.split or preset(self.preset).split,
            "bounds": self.bounds,
            "budget": "fast" if self.is_quick else "full",
            "search": self.search,
            "start": "atmosphere" if self.physical_start else "reference",
        }

    def variant(self) -> str:
        """The folder of fits of this :meth:`kind` under the fits root (``fits/``): ``""`` for
        the default, else its differences joined by ``-``: ``one`` (one compartment), the
        preset (``seed``), the split, ``wide`` (bounds), ``fast`` (the quick budget),
        ``shooting`` (no global search), ``reference-start`` (the reference code's P(0)).

        >>> FitOptions(compartments=1).variant(), FitOptions.quick(bounds="wide").variant()
        ('one', 'wide-fast')
        """
        k, default = self.kind(), FitOptions().kind()
        parts = ["one"] if k["compartments"] == 1 else []
        if k["preset"] != default["preset"]:
            parts.append(k["preset"])
        if k["split"] != preset(self.preset).split:
            parts.append(k["split"].replace("_", "-"))
        if k["bounds"] != default["bounds"]:
            parts.append(k["bounds"])
        if k["budget"] != default["budget"]:
            parts.append(k["budget"])
        elif k["search"] != default["search"]:  # a quick look is a shooting search anyway
            parts.append(k["search"])
        if k["start"] != default["start"]:
            parts.append(f"{k['start']}-start")
        return "-".join(parts)

    @property
    def weight(self) -> dict[str, float]:
        return dict(self.weights)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["free"] = list(self.free)
        d["nuisance"] = list(self.nuisance)
        d["weights"] = dict(self.weights)
        d["fixed"] = dict(self.fixed)
        d["stages"] = [list(s) for s in self.stages]
        d["ipopt"] = dict(self.ipopt)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FitOptions:
        d = dict(d)
        d["free"] = tuple(d.get("free", DEFAULT_FREE))
        d["nuisance"] = tuple(d.get("nuisance", DEFAULT_NUISANCE))
        d["weights"] = tuple(dict(d.get("weights", DEFAULT_WEIGHTS)).items())
        d["fixed"] = tuple((k, float(v)) for k, v in dict(d.get("fixed", {})).items())
        d["stages"] = tuple(tuple(s) for s in d.get("stages", cls().stages))
        d["ipopt"] = tuple(dict(d.get("ipopt", dict(IPOPT_OPTIONS))).items())
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise EtidError(f"fit option {unknown[0]!r}: expected one of {sorted(names)}")
        return cls(**d)

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]
