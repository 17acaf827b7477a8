"""``reel_dynamics``: the seed's reel, which runs down under its brake while the tip is stuck
(eqs. 9, 13) instead of the reference's frozen reel."""

from etid.diagnose.effects.base import Effect

EFFECT = Effect(
    id="reel_dynamics",
    title="reel runs down under its brake (seed eqs. 9, 13)",
    signature="after each stop the reel keeps paying out: slack forms, the next burst starts "
    "through slack (little mass) and jumps",
    signals=("length",),
    options=(("reel_frozen_when_stuck", False),),
    search_from_data=True,
    source="seed eqs. 9, 13 vs the reference code",
)
