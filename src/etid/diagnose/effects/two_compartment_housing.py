"""``two_compartment_housing``: housing and everted tube as two compartments (seed §6.2)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="two_compartment_housing",
    title="two compartments, housing | tube",
    signature="the tip pressure lags the sensed housing pressure: the sensed pressure drops "
    "less during bursts, growth responds later",
    signals=("pressure", "length"),
    frees=(Free("ET_Res_ratio", (0.02, 0.98), (0.3, 0.7), (0.3, 0.7), off=1.0, limit=True),),
    options=(("compartments", 2), ("split", "housing")),
    source="seed §6.2 (housing | tube split)",
)
