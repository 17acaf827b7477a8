"""``polytropic_gas``: the gas is compressed polytropically (heats as it fills), P·Vⁿ."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="polytropic_gas",
    title="polytropic (non-isothermal) gas",
    signature="pressure responds n× faster to inflow and to tube growth: steeper rise, "
    "deeper and faster pressure drops during bursts",
    signals=("pressure",),
    frees=(Free("polytropic_n", (1.0, 1.67), (1.15, 1.35), (1.2, 1.4)),),
    source="physics.polytropic_rate (off n = 1); docs/notes/fills.md (compression heat)",
)
