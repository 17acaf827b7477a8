"""``stop_decay``: the STUCK tip's deceleration rate α (eq. 12) is not 20 s⁻¹."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="stop_decay",
    title="stop decay rate α",
    signature="the tip coasts longer (α small) or stops more abruptly (α large) after each "
    "burst: length overshoots or undershoots at every stop",
    signals=("length",),
    frees=(
        Free(
            "alpha_stop",
            (1.0, 500.0),
            (8.0, 60.0),
            (4.0, 9.0),
            log=True,
            plausible_alt=(60.0, 150.0),
        ),
    ),
    source="seed eq. 12 (α = 20 s⁻¹ in the reference)",
)
