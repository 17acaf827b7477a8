"""``sensor_lag_pressure``: a first-order lag of the pressure sensor (or its tubing)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="sensor_lag_pressure",
    title="pressure-sensor lag",
    signature="the measured pressure trails the model's: residual ≈ −τ·dP/dt, largest at "
    "burst onsets and stops, alternating in sign",
    signals=("pressure",),
    frees=(Free("pressure_lag_s", (0.0, 0.5), (0.03, 0.1), (0.04, 0.15)),),
    source="etid.model.sensors (pressure_lag_s; off = 0)",
)
