"""``effective_mass``: the tip's effective mass differs from the reference's 2(M_T + J/r²);
the seed's eq. 10 has M_T/2 + J/r², about half (J free, the rest of eq. 10 as it is)."""

from etid.diagnose.effects.base import Effect, Free

EFFECT = Effect(
    id="effective_mass",
    title="effective mass of tip and reel",
    signature="bursts accelerate and stop faster (lighter) or slower (heavier): burst "
    "shape and width change, pressure dips follow",
    signals=("length", "pressure"),
    frees=(
        Free("J", (0.05, 8.0), (0.5, 2.0), (0.3, 0.55), relative=True, plausible_alt=(2.0, 3.5)),
    ),
    source="seed eq. 10 (M_T/2 + J/r²) vs the reference (2(M_T + J/r²)); off = the rig's J",
)
