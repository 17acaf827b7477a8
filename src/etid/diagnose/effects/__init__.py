"""The library of candidate effects: one module per effect, each defining ``EFFECT``.

>>> from etid.diagnose.effects import LIBRARY
>>> LIBRARY["leak"].parameter_names
('G_leak',)
"""

from __future__ import annotations

from etid.diagnose.effects import (
    effective_mass,
    flow_gain,
    force_switching,
    leak,
    length_drag,
    polytropic_gas,
    pressure_offset,
    radius_profile,
    reel_dynamics,
    sensor_delay_flow,
    sensor_lag_flow,
    sensor_lag_pressure,
    static_friction,
    stop_decay,
    supply_ramp,
    threshold_taper,
    two_compartment,
    two_compartment_housing,
)
from etid.diagnose.effects.base import Effect, Free
from etid.errors import EtidError

_MODULES = (
    flow_gain,
    pressure_offset,
    sensor_lag_pressure,
    sensor_lag_flow,
    sensor_delay_flow,
    two_compartment,
    two_compartment_housing,
    supply_ramp,
    length_drag,
    threshold_taper,
    force_switching,
    radius_profile,
    static_friction,
    leak,
    polytropic_gas,
    effective_mass,
    reel_dynamics,
    stop_decay,
)
LIBRARY: dict[str, Effect] = {m.EFFECT.id: m.EFFECT for m in _MODULES}
"""Every candidate effect by its stable id."""


def effect(effect_id: str) -> Effect:
    """The effect of an id (a one-line error naming the choices otherwise)."""
    try:
        return LIBRARY[effect_id]
    except KeyError:
        raise EtidError(
            f"unknown effect {effect_id!r}: expected one of {', '.join(LIBRARY)}"
        ) from None


__all__ = ["LIBRARY", "Effect", "Free", "effect"]
