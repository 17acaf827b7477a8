"""``threshold_taper``: the switching thresholds converge with length (P₂ − taper·L,
P₁ + taper·L)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="threshold_taper",
    title="threshold taper",
    signature="burst onsets come at lower and stops at higher pressure as the tube grows: "
    "pressure peaks fall and valleys rise with length",
    signals=("pressure", "length"),
    frees=(Free("threshold_taper", (0.0, 30000.0), (1000.0, 5000.0), (3000.0, 9000.0)),),
    source="seed eq. 19 with Table 1's taper (off = 0)",
)
