"""``threshold_taper``: the switching thresholds converge with length (P₂ − taper·L,
P₁ + taper·L)."""

from collections.abc import Mapping

from etid.diagnose.effects.base import Effect, Free


def _comoving(values: Mapping[str, float], d: float, ctx: Mapping[str, float]) -> dict:
    """The thresholds tilt about the data's middle length: P₂ = PBA − taper·L and
    P₁ = PHalt + taper·L (eq. 19) stay where they were at L_mid."""
    out = dict(values)
    if "PBA_static" in out:
        out["PBA_static"] = out["PBA_static"] + d * ctx["L_mid_m"]
    if "PHalt_dyn" in out:
        out["PHalt_dyn"] = out["PHalt_dyn"] - d * ctx["L_mid_m"]
    return out


EFFECT = Effect(
    id="threshold_taper",
    title="threshold taper",
    signature="burst onsets come at lower and stops at higher pressure as the tube grows: "
    "pressure peaks fall and valleys rise with length",
    signals=("pressure", "length"),
    frees=(Free("threshold_taper", (0.0, 30000.0), (1000.0, 5000.0), (3000.0, 9000.0)),),
    comoving=_comoving,
    source="seed eq. 19 with Table 1's taper (off = 0)",
)
