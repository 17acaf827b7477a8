"""``sensor_delay_flow``: a pure delay of the flow reading (0.06–0.08 s in the fills)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="sensor_delay_flow",
    title="flow-sensor delay",
    signature="the measured flow is the model's shifted later in time: residual ≈ −τ_d·df/dt",
    signals=("flow",),
    frees=(Free("flow_delay_s", (0.0, 0.5), (0.03, 0.1), (0.04, 0.15)),),
    aliases=("sensor_lag_flow",),
    benchmark=False,
    source="etid.model.sensors (flow_delay_s; off = 0); docs/notes/fills.md",
)
