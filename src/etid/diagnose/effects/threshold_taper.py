"""``threshold_taper``: the switching thresholds converge with length (P₂ − taper·L,
P₁ + taper·L)."""

from collections.abc import Mapping

from etid.data.bursts import threshold_lines
from etid.diagnose.effects.base import BurstReadings, Effect, Free


def _comoving(values: Mapping[str, float], d: float, ctx: Mapping[str, float]) -> dict:
    """The thresholds tilt about the data's middle length: P₂ = PBA − taper·L and
    P₁ = PHalt + taper·L (eq. 19) stay where they were at L_mid."""
    out = dict(values)
    if "PBA_static" in out:
        out["PBA_static"] = out["PBA_static"] + d * ctx["L_mid_m"]
    if "PHalt_dyn" in out:
        out["PHalt_dyn"] = out["PHalt_dyn"] - d * ctx["L_mid_m"]
    return out


def _data_start(b: BurstReadings) -> dict[str, float] | None:
    """Eq. 19 read off the bursts: the lines P₂ − taper·L through the peaks before the onsets
    and P₁ + taper·L through the valleys during the bursts (:func:`threshold_lines`); None
    with fewer than two of either."""
    if len(b.L_onset_m) < 2 or len(b.L_end_m) < 2:
        return None
    P_ba0, P_st0, taper = threshold_lines(
        b.L_onset_m, b.P_peak_gauge_Pa, b.L_end_m, b.P_valley_gauge_Pa
    )
    return {
        "PBA_static": b.P_atm_Pa + P_ba0,
        "PHalt_dyn": b.P_atm_Pa + P_st0,
        "threshold_taper": max(0.0, taper),
    }


EFFECT = Effect(
    id="threshold_taper",
    title="threshold taper",
    signature="burst onsets come at lower and stops at higher pressure as the tube grows: "
    "pressure peaks fall and valleys rise with length",
    signals=("pressure", "length"),
    frees=(Free("threshold_taper", (0.0, 30000.0), (1000.0, 5000.0), (3000.0, 9000.0)),),
    comoving=_comoving,
    search_from_data=True,
    data_start=_data_start,
    source="seed eq. 19 with Table 1's taper (off = 0)",
)
