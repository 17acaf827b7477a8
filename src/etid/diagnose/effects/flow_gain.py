"""``flow_gain``: the flow sensor reads g × the source flow (the May 2024 "10x flow rate hack")."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="flow_gain",
    title="flow-sensor gain",
    signature="the flow residual is proportional to the model's flow throughout (reads g× "
    "low or high), pressure and length unaffected",
    signals=("flow",),
    frees=(
        Free("flow_gain", (0.03, 3.0), (None,), (0.08, 0.6), log=True, plausible_alt=(1.4, 2.5)),
    ),
    source="etid.model.sensors (nuisance flow_gain; off = 1)",
)
