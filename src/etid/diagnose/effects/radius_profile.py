"""``radius_profile``: the tube radius changes linearly along the tube, R₀(1 + κL)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="radius_profile",
    title="radius profile (linear taper)",
    signature="eversion force and tube volume change with length: growth speeds up (κ > 0) "
    "or slows (κ < 0) along the tube, the flow per metre changes",
    signals=("length", "flow"),
    frees=(
        Free(
            "radius_slope_per_m", (-1.0, 2.0), (-0.3, 0.3), (0.4, 0.9), plausible_alt=(-0.6, -0.3)
        ),
    ),
    source="physics.tube_radius (off κ = 0); seed §6.1 profiles",
)
