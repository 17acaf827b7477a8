"""``force_switching``: GROWING/STUCK switch on the eversion force (eq. 20), not the pressure."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="force_switching",
    title="switching on force (eq. 20)",
    signature="with a constant radius the same as a threshold taper dF/dL/(πR²); differs "
    "only where the radius changes",
    signals=("pressure", "length"),
    frees=(
        Free("F_break0", (0.5, 60.0), (None,), (5.0, 30.0)),
        Free("F_halt0", (0.5, 60.0), (None,), (5.0, 30.0)),
        Free("dF1dL", (0.0, 30.0), (0.0, 3.0), (1.0, 5.0)),
    ),
    options=(("switching", "force"),),
    replaces=("PBA_static", "PHalt_dyn"),
    aliases=("threshold_taper",),
    benchmark=False,
    source="seed eq. 20",
)
