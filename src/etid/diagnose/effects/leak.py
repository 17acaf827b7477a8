"""``leak``: a linear leak out of the housing, G·(P − Patm) (measured in the fills)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="leak",
    title="leak from the housing",
    signature="the flow exceeds the gas the model stores, in proportion to the gauge "
    "pressure: flow high and pressure low during stops and at the end stop",
    signals=("flow", "pressure"),
    frees=(Free("G_leak", (0.0, 3e-8), (1.2e-9, 4e-9), (1.0e-9, 3.0e-9)),),
    source="physics.leak_flow (off G = 0); docs/notes/fills.md",
)
