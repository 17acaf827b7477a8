"""``pressure_offset``: the pressure sensor reads ΔP above the model's gauge pressure.

The plainest model absorbs an offset almost entirely: the source pressure and both
thresholds move with it (the flow (P_s − P)/R and the switching are unchanged), the brake
torque takes up the extra eversion force ½ΔP·A, and the start time shifts the pressure rise.
What it cannot absorb is small — the gas law's −P·V̇/V with the absolute pressure, the first
samples' rise — so the refit grows the offset *along* that direction (``comoving``).
"""

from collections.abc import Mapping
from math import pi

from etid.diagnose.effects.base import Effect, Free

PRESSURES = ("Psource", "PBA_static", "PHalt_dyn")


def _comoving(values: Mapping[str, float], d: float, ctx: Mapping[str, float]) -> dict:
    """The model's pressures measured from the sensor's zero: Psource and the thresholds
    fall by the offset's change d; the brake torque by the eversion force's ½·d·πR² (eq. 6)
    times the reel radius (eq. 7)."""
    out = dict(values)
    for k in PRESSURES:
        if k in out:
            out[k] = out[k] - d
    if "Tau_coulomb" in out:
        force = 0.5 * d * pi * ctx["ET_radius"] ** 2
        out["Tau_coulomb"] = out["Tau_coulomb"] - force * ctx["rReel"]
    return out


EFFECT = Effect(
    id="pressure_offset",
    title="pressure-sensor offset",
    signature="a constant pressure residual, also before the valve opens; absorbed by the "
    "source pressure, the thresholds and the brake torque but for a flow excess in "
    "proportion to the tube's growth (the gas law's absolute pressure)",
    signals=("pressure",),
    frees=(
        Free(
            "P_offset", (-5000.0, 5000.0), (None,), (600.0, 2500.0), plausible_alt=(-2500.0, -600.0)
        ),
    ),
    comoving=_comoving,
    source="etid.model.sensors (nuisance P_offset; off = 0)",
)
