"""``length_drag``: viscous drag growing with the everted length, K₂D·L (eq. 16)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="length_drag",
    title="length-proportional drag",
    signature="growth slows as the tube gets longer: length falls behind at large L, "
    "later bursts shorter, pressure higher while growing late",
    signals=("length", "pressure"),
    frees=(Free("K2drag", (0.0, 50.0), (1.0, 4.0), (3.0, 10.0)),),
    source="seed eq. 16 (K2drag; off = 0)",
)
