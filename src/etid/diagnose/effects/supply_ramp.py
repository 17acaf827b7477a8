"""``supply_ramp``: the supply pressure rises from Patm with a time constant (valve,
regulator start) instead of stepping to Psource."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="supply_ramp",
    title="supply ramp at the valve opening",
    signature="flow and pressure rise more slowly right after the valve opens: flow low at "
    "the start, the first break-away later; nothing changes after a few τ",
    signals=("flow", "pressure"),
    frees=(Free("supply_ramp_s", (1e-3, 2.0), (0.05, 0.3), (0.15, 0.5), off=0.0, limit=True),),
    options=(("supply_dynamics", True),),
    source="physics.supply_pressure (option supply_dynamics)",
)
