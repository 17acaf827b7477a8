"""What a candidate effect is: a nested extension of the baseline model, as data.

An :class:`Effect` names the registry parameters it frees (each with its diagnosis bounds, the
starts of a refit and the range of a plausible true magnitude), the model options it switches
(:class:`~etid.model.options.ModelOptions` fields, which reach both simulators), the baseline
parameters it takes over, and the signature it predicts in words. Its "off" values are the
registry's defaults (or the rig's known value), which give back the baseline exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

Comoving = Callable[[Mapping[str, float], float, Mapping[str, float]], dict[str, float]]
"""(values, change of an effect's magnitude, context) → values moved with it."""


@dataclass(frozen=True)
class BurstReadings:
    """What the data's bursts say about the switching (the seed's manual procedure, §5):
    per burst, the measured length [m] and the pressure peak before its onset [Pa gauge]; per
    ended burst, the length and the pressure valley during it [Pa gauge]; the model's
    atmospheric pressure [Pa]."""

    L_onset_m: np.ndarray
    P_peak_gauge_Pa: np.ndarray
    L_end_m: np.ndarray
    P_valley_gauge_Pa: np.ndarray
    P_atm_Pa: float


@dataclass(frozen=True)
class Free:
    """A parameter an effect frees.

    ``bounds`` of the refit (wide: a Table 1 bound is not a model gap); ``starts`` of the
    refit (physical values; None: the off value); ``plausible`` the range a true magnitude is
    drawn from in the benchmark (log-uniform with ``log``); ``relative``: bounds, starts and
    plausible range are multiples of the off value (for a known rig value such as J)."""

    name: str
    bounds: tuple[float, float]
    starts: tuple[float, ...]
    plausible: tuple[float, float]
    log: bool = False
    relative: bool = False
    plausible_alt: tuple[float, float] | None = None
    """A second plausible range (e.g. gains below and above 1); the benchmark picks either."""
    off: float | None = None
    """The value that gives the baseline back (None: the value the current model holds, i.e.
    the baseline's fixed value, the rig's or the registry default; relative: multiple of it)."""
    limit: bool = False
    """The off value lies outside ``bounds`` and is reached only in the limit (the
    compartments merge as the link resistance → 0): a refit can get arbitrarily close to the
    current model, so its likelihood is never below it."""


@dataclass(frozen=True)
class Effect:
    """One candidate effect (a stable ``id``; see the module docstring)."""

    id: str
    title: str
    signature: str
    """What it predicts the residual looks like, in words."""
    signals: tuple[str, ...]
    """The signals it acts on first (pressure, flow, length)."""
    frees: tuple[Free, ...] = ()
    options: tuple[tuple[str, Any], ...] = ()
    """Model options switched on with the effect."""
    replaces: tuple[str, ...] = ()
    """Baseline free parameters the effect makes irrelevant (no longer fitted)."""
    fixed: tuple[tuple[str, float], ...] = ()
    """Values set with the effect (held, not fitted)."""
    aliases: tuple[str, ...] = ()
    """Effects with the same signature at the baseline (not told apart by the data)."""
    benchmark: bool = True
    """Drawn as a withheld effect in ``etid diagnose --benchmark``."""
    source: str = ""
    """Where the effect comes from (seed equation, the reference code, the fills)."""
    start: Callable[[Mapping[str, float], Mapping[str, float]], dict[str, float]] | None = None
    """Start values of its parameters from the current values and the rig's (for parameters
    that take over from baseline ones, e.g. force thresholds from pressure thresholds)."""
    comoving: Comoving | None = None
    """How the other parameters move with the magnitude so that the readings stay the same
    to first order — (values, change of the magnitude, context: the rig's values and
    ``L_mid_m``, the data's middle length) → the moved values. The direction the current
    model absorbs the effect along (a pressure offset moves Psource and the thresholds with
    it); the refit grows the effect along it (:mod:`etid.diagnose.nested`)."""
    search_from_data: bool = False
    """Refit also by a multi-start search from the baseline's data starts with the effect on
    (and ``data_start``'s values): for effects that change when and how often the tip
    switches, whose basin the continuation from the current optimum does not reach (e.g.
    thresholds that converge with length when the baseline's have merged)."""
    data_start: Callable[[BurstReadings], dict[str, float] | None] | None = None
    """Values of its parameters (and of those it moves) read off the data's bursts for that
    search; None when the data do not show them (then no search)."""
    magnitude: str | None = None
    """The parameter that grows the effect from off (scanned and continued; default the
    first freed parameter; None with no parameter: an option switch)."""

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.frees)

    @property
    def magnitude_name(self) -> str | None:
        """The effect's magnitude parameter (see ``magnitude``)."""
        if self.magnitude is not None:
            return self.magnitude
        return self.frees[0].name if self.frees else None

    def free(self, name: str) -> Free:
        """The freed parameter ``name``."""
        return next(f for f in self.frees if f.name == name)

    @property
    def n_extra(self) -> int:
        """Extra parameters against the baseline (those freed less those replaced)."""
        return len(self.frees) - len(self.replaces)
