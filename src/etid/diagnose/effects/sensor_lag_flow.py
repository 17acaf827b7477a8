"""``sensor_lag_flow``: a first-order lag of the flow sensor (measured in the fills)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="sensor_lag_flow",
    title="flow-sensor lag",
    signature="the measured flow trails the model's: residual ≈ −τ·df/dt, largest where the "
    "flow changes fast (valve opening, burst onsets)",
    signals=("flow",),
    frees=(Free("flow_lag_s", (0.0, 0.5), (0.05, 0.15), (0.06, 0.25)),),
    source="etid.model.sensors (flow_lag_s; off = 0); docs/notes/fills.md",
)
