"""``pressure_offset``: the pressure sensor reads ΔP above the model's gauge pressure."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="pressure_offset",
    title="pressure-sensor offset",
    signature="a constant pressure residual, also before the valve opens",
    signals=("pressure",),
    frees=(
        Free(
            "P_offset", (-5000.0, 5000.0), (None,), (600.0, 2500.0), plausible_alt=(-2500.0, -600.0)
        ),
    ),
    source="etid.model.sensors (nuisance P_offset; off = 0)",
)
