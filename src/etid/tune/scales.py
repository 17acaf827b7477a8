"""How a parameter sits on its slider: linear or log10 position, display units, labels.

A slider moves a position ``u``: the value itself (linear parameters) or its log10 (the
registry's log-scaled ones, Rsource and the flow gain). Values are shown in the units a
reader of the seed expects: absolute pressures in kPa (Table 1's), the brake torque in
mN·m, the length offset in mm.

>>> from etid.tune._etid import SliderSpec
>>> spec = SliderSpec("Rsource", "R_s", "Pa·s/m³", "free", 8e7, 1.4e8, True, "", 1e8)
>>> round(from_position(spec, to_position(spec, 1.2e8)))
120000000
>>> label(spec, 1.2e8)
'1.200e+08 Pa·s/m³'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from etid.tune._etid import SliderSpec

STEPS_PER_SLIDER = 500
"""A slider's range in this many steps (0.2 % of its range per step)."""


@dataclass(frozen=True)
class Display:
    """Shown value = SI value × ``factor``, in ``unit``; ``decimals`` fixed digits, or
    ``precision`` significant digits (``exponent``: scientific notation)."""

    factor: float
    unit: str
    decimals: int | None = None
    precision: int = 4
    exponent: bool = False


_BY_NAME = {
    "P_offset": Display(1.0, "Pa", decimals=0),
    "Tau_coulomb": Display(1e3, "mN·m", decimals=2),
    "L_offset": Display(1e3, "mm", decimals=1),
    "Lmax": Display(1.0, "m", decimals=3),
    "t_start": Display(1.0, "s", decimals=3),
    "Rsource": Display(1.0, "Pa·s/m³", precision=4, exponent=True),
    "flow_gain": Display(1.0, "", precision=4),
    "ET_Res_ratio": Display(1.0, "", decimals=3),
}


def display(spec: SliderSpec) -> Display:
    if spec.name in _BY_NAME:
        return _BY_NAME[spec.name]
    if spec.absolute_pressure:
        return Display(1e-3, "kPa", decimals=2)
    return Display(1.0, "" if spec.unit == "1" else spec.unit, precision=4)


def to_position(spec: SliderSpec, value: float) -> float:
    """Slider position of a value (log10 for log sliders)."""
    return math.log10(value) if spec.log else float(value)


def from_position(spec: SliderSpec, u: float) -> float:
    """The value at a slider position."""
    return 10.0**u if spec.log else float(u)


def position_range(spec: SliderSpec) -> tuple[float, float]:
    return to_position(spec, spec.lo), to_position(spec, spec.hi)


def position_step(spec: SliderSpec) -> float:
    a, b = position_range(spec)
    return (b - a) / STEPS_PER_SLIDER


def fraction(spec: SliderSpec, value: float) -> float:
    """Where a value sits along the slider, 0 (left end) to 1 (right end), clipped."""
    if math.isinf(value):
        return 0.0 if value < 0 else 1.0
    a, b = position_range(spec)
    if spec.log and value <= 0:
        return 0.0
    return min(1.0, max(0.0, (to_position(spec, value) - a) / (b - a)))


def label(spec: SliderSpec, value: float) -> str:
    """The value as the slider shows it, with its unit."""
    d = display(spec)
    x = value * d.factor
    if d.exponent:
        text = f"{x:.{d.precision - 1}e}"
    elif d.decimals is not None:
        text = f"{x:.{d.decimals}f}"
    else:
        text = _precision(x, d.precision)
    return f"{text} {d.unit}".rstrip()


def js_formatter(spec: SliderSpec) -> str:
    """The body of a BokehJS tick formatter that shows the slider position ``tick`` as
    :func:`label` does."""
    d = display(spec)
    value = "Math.pow(10, tick)" if spec.log else "tick"
    if d.exponent:
        body = f"x.toExponential({d.precision - 1}).replace(/e([+-])(\\d)$/, 'e$10$2')"
    elif d.decimals is not None:
        body = f"x.toFixed({d.decimals})"
    else:
        body = f"x.toPrecision({d.precision})"
    unit = f" {d.unit}" if d.unit else ""
    return f"const x = {value} * {d.factor!r}; return {body} + {unit!r};"


def title(spec: SliderSpec) -> str:
    """The slider's label: name and symbol, scale, and a note when its range was widened (the
    value after it carries the unit)."""
    notes = [spec.symbol]
    if spec.absolute_pressure:
        notes.append("absolute")
    if spec.log:
        notes.append("log scale")
    if spec.widened:
        notes.append("range widened to the start")
    return f"{spec.name} ({', '.join(notes)})"


def _precision(x: float, digits: int) -> str:
    """``x`` to ``digits`` significant digits, trailing zeros kept (JavaScript's
    ``toPrecision``)."""
    if x == 0 or not math.isfinite(x):
        return f"{x:.{digits - 1}f}" if x == 0 else str(x)
    exponent = math.floor(math.log10(abs(x)))
    if exponent < -6 or exponent >= digits:
        return f"{x:.{digits - 1}e}".replace("e+0", "e+").replace("e-0", "e-")
    return f"{x:.{max(0, digits - 1 - exponent)}f}"
