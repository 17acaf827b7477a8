"""``static_friction``: a break-away torque above the Coulomb torque (Stribeck)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="static_friction",
    title="static (break-away) friction",
    signature="each burst starts late and then runs away: sharper, higher burst onsets, "
    "pressure overshoots before motion",
    signals=("length", "pressure"),
    frees=(Free("Tau_static_excess", (0.0, 0.08), (0.005, 0.02), (0.01, 0.03)),),
    source="physics.friction_torque (off Δτ_s = 0)",
)
