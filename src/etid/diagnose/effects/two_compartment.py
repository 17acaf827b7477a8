"""``two_compartment``: the supply line as its own compartment (the reference's split)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="two_compartment",
    title="two compartments, supply line | housing + tube",
    signature="the housing pressure responds to the source through a second lag: a slower, "
    "rounded pressure rise and flow that leads the pressure",
    signals=("pressure", "flow"),
    frees=(Free("ET_Res_ratio", (0.02, 0.98), (0.3, 0.7), (0.3, 0.7), off=1.0, limit=True),),
    options=(("compartments", 2), ("split", "supply_line")),
    source="reference code COMP1 = supply_tubing; seed §6.2",
)
