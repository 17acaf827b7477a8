"""``force_switching``: GROWING/STUCK switch on the eversion force (eq. 20), not the pressure."""

from collections.abc import Mapping
from math import pi

from etid.diagnose.effects.base import Effect, Free


def _start(values: Mapping[str, float], rig: Mapping[str, float]) -> dict[str, float]:
    """F = ½(P − Patm)·πR² at the current pressure thresholds (eq. 6)."""
    A = pi * rig["ET_radius"] ** 2
    P_atm = rig["Patm"]
    return {
        "F_break0": 0.5 * (values.get("PBA_static", rig["PBA_static"]) - P_atm) * A,
        "F_halt0": 0.5 * (values.get("PHalt_dyn", rig["PHalt_dyn"]) - P_atm) * A,
        "dF1dL": 0.0,
    }


def _comoving(values: Mapping[str, float], d: float, ctx: Mapping[str, float]) -> dict:
    """The force thresholds F_break0 − ½·dF1dL·L and F_halt0 + ½·dF1dL·L (eq. 20) tilt
    about the data's middle length."""
    out = dict(values)
    if "F_break0" in out:
        out["F_break0"] = out["F_break0"] + 0.5 * d * ctx["L_mid_m"]
    if "F_halt0" in out:
        out["F_halt0"] = out["F_halt0"] - 0.5 * d * ctx["L_mid_m"]
    return out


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
    start=_start,
    comoving=_comoving,
    magnitude="dF1dL",
)
