"""What every etid figure shares: colours, number formatting, robust limits, legends, saving.

Conventions (each figure module follows them):

* time axes are the data's time, labelled ``t [s]``;
* every number on a figure carries its unit, large and small ones in engineering notation
  (:func:`eng`: ``8.73×10⁶ Pa·s/m³``);
* legends sit outside the data (:func:`legend_above`, or one figure legend);
* a series whose whole range is below the physical resolution of its quantity is not drawn
  on its own axis (:func:`resolved`): rounding noise is not a signal;
* limits ignore what would squash the data (:func:`robust_range`), and say what they cut.

The figures use matplotlib's object-oriented API only (:class:`matplotlib.figure.Figure`, no
pyplot state), so they work headless and never change the backend.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from etid._io import atomic_write_bytes

DATA_COLOR = "0.25"
SIM_COLOR = "tab:blue"
EXTRA_COLORS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
MODEL_COLOR = "tab:red"
"""The fitted model in the analysis figures (fills)."""
LEGEND_FONTSIZE = 7.5
TICK_FONTSIZE = 8

LENGTH_RESOLUTION_M = 1.0e-4
"""0.1 mm: below the reel encoder's resolution; a length that varies less is not drawn."""
PRESSURE_RESOLUTION_PA = 10.0
"""10 Pa: a sixth of the pressure sensor's noise; compartments closer than that are one."""

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def eng(value: float, unit: str = "", digits: int = 3) -> str:
    """A number with its unit, in engineering notation outside [0.01, 1000).

    >>> eng(8.73e6, "Pa·s/m³")
    '8.73×10⁶ Pa·s/m³'
    >>> eng(1.32e-9, "m³/(s·Pa)")
    '1.32×10⁻⁹ m³/(s·Pa)'
    >>> eng(5.63, "kPa")
    '5.63 kPa'
    """
    suffix = f" {unit}" if unit else ""
    if value == 0 or not math.isfinite(value) or 0.01 <= abs(value) < 1000:
        return f"{value:.{digits}g}{suffix}"
    exponent = 3 * math.floor(math.log10(abs(value)) / 3)
    text = f"{value / 10.0**exponent:.{digits}g}"
    if abs(float(text)) >= 1000:  # 999.96e3 rounds up to the next thousand
        exponent += 3
        text = f"{value / 10.0**exponent:.{digits}g}"
    text = text.replace("-", "−")
    return f"{text}×10{str(exponent).translate(_SUPERSCRIPT)}{suffix}"


def resolved(values: np.ndarray, resolution: float) -> bool:
    """Whether ``values`` vary by more than ``resolution`` (NaNs ignored)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return bool(v.size) and float(v.max() - v.min()) > resolution


def robust_range(
    arrays: Iterable[np.ndarray], pad: float = 0.06, floor: float | None = None
) -> tuple[float, float] | None:
    """Limits spanning every finite value of ``arrays`` with ``pad`` × the span on each side
    (``floor``: lowest lower limit, e.g. 0 for flows); None when nothing is finite."""
    finite = [np.asarray(a, float)[np.isfinite(a)] for a in arrays]
    finite = [a for a in finite if a.size]
    if not finite:
        return None
    lo = min(float(a.min()) for a in finite)
    hi = max(float(a.max()) for a in finite)
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    lo, hi = lo - pad * span, hi + pad * span
    if floor is not None:
        lo = max(lo, floor)
    return lo, hi


def legend_above(ax: Axes, handles: Sequence[Any] | None = None, ncols: int = 3) -> None:
    """The axes' legend in a row above it (off the data); nothing when there are no entries."""
    if handles is None:
        handles, _ = ax.get_legend_handles_labels()
    if not handles:
        return
    ax.legend(
        handles=list(handles),
        loc="lower left",
        bbox_to_anchor=(0.0, 1.0),
        ncols=min(ncols, len(handles)),
        fontsize=LEGEND_FONTSIZE,
        frameon=False,
        borderaxespad=0.2,
        handlelength=2.2,
        columnspacing=1.2,
    )


def finish_axes(ax: Axes) -> Axes:
    """Grid and tick size of every etid panel."""
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.tick_params(labelsize=TICK_FONTSIZE)
    return ax


def save_figure(
    fig: Figure,
    path_stem: str | Path,
    formats: Sequence[str] = ("png", "svg"),
    dpi: int = 120,
    *,
    close: bool = False,
) -> list[Path]:
    """Write ``fig`` as ``<path_stem>.<format>`` for each format, each file atomically
    (rendered into memory, then :func:`etid._io.atomic_write_bytes`).

    ``close=True`` releases the figure's artists afterwards (``fig.clear()``); otherwise the
    figure is left as it was. Returns the paths written, in the order of ``formats``.
    """
    stem = Path(path_stem)
    written = []
    for fmt in formats:
        fmt = fmt.lower().lstrip(".")
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=dpi)
        path = stem.with_name(f"{stem.name}.{fmt}")
        atomic_write_bytes(path, buf.getvalue())
        written.append(path)
    if close:
        fig.clear()
    return written
