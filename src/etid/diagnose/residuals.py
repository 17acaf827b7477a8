"""Where the gap lies: the exact simulator's residuals decomposed by signal, mode, phase,
length and pressure, separated into structure and noise, and its largest structured part named
in words.

Phases, from the data's bursts (:func:`etid.data.find_bursts`, reel speed above 20 mm/s):
``pressurisation`` before the first motion, ``burst onset`` (±0.1 s around each onset),
``burst``, ``steady growth`` (a burst's part after its first 0.5 s when it lasts > 1 s),
``stop`` (between bursts), ``end stop`` (after the last burst, at ≥ 95 % of the final
length). Modes are the fitted model's (GROWING/STUCK × TAUT/SLACK) at each sample.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from etid.constants import M3_S_PER_LPM, Mode
from etid.data import find_bursts
from etid.diagnose.structure import Structure, structure_test

PHASES = ("pressurisation", "burst onset", "burst", "steady growth", "stop", "end stop")
ONSET_HALF_WIDTH_S = 0.1
STEADY_AFTER_S = 0.5
STEADY_MIN_S = 1.0
END_STOP_FRACTION = 0.95
MODE_NAMES = {int(m): m.name.lower().replace("_", " + ") for m in Mode}
UNITS = {"pressure": ("kPa", 1e-3), "flow": ("L/min", 1.0 / M3_S_PER_LPM), "length": ("mm", 1e3)}
PROPORTIONAL_SHARE = 0.7
OFFSET_SHARE = 0.7
N_LENGTH_BINS = 5
N_PRESSURE_BINS = 5


def phases(data: pd.DataFrame, t: np.ndarray, length: np.ndarray) -> np.ndarray:
    """The phase of each sample (names of :data:`PHASES`)."""
    b = find_bursts(data)
    out = np.full(len(t), "stop", dtype=object)
    if len(b.onsets) == 0:
        out[:] = "pressurisation"
        return out
    out[t < b.onsets[0]] = "pressurisation"
    ends = list(b.ends) + [np.inf] * (len(b.onsets) - len(b.ends))
    for on, end in zip(b.onsets, ends, strict=True):
        inside = (t >= on) & (t < end)
        out[inside] = "burst"
        if min(end, t[-1]) - on > STEADY_MIN_S:
            out[inside & (t >= on + STEADY_AFTER_S)] = "steady growth"
    last_end = b.ends[-1] if len(b.ends) == len(b.onsets) else np.inf
    out[(t >= last_end) & (length >= END_STOP_FRACTION * np.max(length))] = "end stop"
    for on in b.onsets:
        out[np.abs(t - on) <= ONSET_HALF_WIDTH_S] = "burst onset"
    return out


@dataclass
class Located:
    """The largest structured part of a residual."""

    signal: str
    t_s: tuple[float, float]
    L_m: tuple[float, float]
    mode: str
    phase: str
    share: float
    """Its share of the signal's squared residual."""
    words: str

    def to_dict(self) -> dict:
        return {
            "signal": self.signal,
            "t_s": [float(self.t_s[0]), float(self.t_s[1])],
            "L_m": [float(self.L_m[0]), float(self.L_m[1])],
            "mode": self.mode,
            "phase": self.phase,
        }


@dataclass
class Decomposition:
    """Residuals of one fit: per-sample ``frame`` (t, L, phase, mode, each signal's data,
    model and residual), per-signal ``structure`` tests, a ``table`` of RMSE and bias by
    group, and ``located`` (None when every signal is at the noise)."""

    frame: pd.DataFrame
    structure: dict[str, Structure]
    table: pd.DataFrame
    located: Located | None
    words: dict[str, str] = field(default_factory=dict)

    @property
    def structured(self) -> bool:
        return any(s.structured for s in self.structure.values())


def decompose(
    data: pd.DataFrame,
    t: np.ndarray,
    y: Mapping[str, np.ndarray],
    yhat: Mapping[str, np.ndarray],
    modes: np.ndarray,
    mask: np.ndarray,
    noise: Mapping[str, float] | None = None,
) -> Decomposition:
    """Decompose the residuals model − data on the samples of ``mask`` (see the module);
    ``noise``: each signal's point-to-point noise in the data."""
    frame = pd.DataFrame({"t": t, "L": y["length"], "fitted": mask})
    frame["phase"] = phases(data, t, y["length"])
    frame["mode"] = [MODE_NAMES.get(int(m), str(m)) for m in modes]
    for s in y:
        frame[f"{s}_data"] = y[s]
        frame[f"{s}_model"] = yhat[s]
        frame[f"{s}_resid"] = yhat[s] - y[s]
    sub = frame[mask]
    noise = noise or {}
    struct = {
        s: structure_test(sub[f"{s}_resid"].to_numpy(), sub["t"].to_numpy(), noise.get(s))
        for s in y
    }
    table = _table(sub, tuple(y))
    words = {s: describe(sub, s) for s in y}
    located = locate(sub, struct, words)
    return Decomposition(frame, struct, table, located, words)


def _group_rows(sub: pd.DataFrame, signals: tuple[str, ...], kind: str, key: pd.Series) -> list:
    rows = []
    for g, part in sub.groupby(key, sort=False, observed=True):
        for s in signals:
            r = part[f"{s}_resid"].to_numpy()
            unit, k = UNITS[s]
            rows.append(
                {
                    "signal": s,
                    "by": kind,
                    "group": str(g),
                    "n": len(r),
                    "rmse": float(np.sqrt(np.mean(r**2))) * k,
                    "bias": float(np.mean(r)) * k,
                    "share": float(np.sum(r**2) / max(np.sum(sub[f"{s}_resid"] ** 2), 1e-300)),
                    "unit": unit,
                }
            )
    return rows


def _table(sub: pd.DataFrame, signals: tuple[str, ...]) -> pd.DataFrame:
    rows = _group_rows(sub, signals, "all", pd.Series("all", index=sub.index))
    rows += _group_rows(sub, signals, "phase", sub["phase"])
    rows += _group_rows(sub, signals, "mode", sub["mode"])
    Lbins = pd.cut(sub["L"], N_LENGTH_BINS)
    rows += _group_rows(sub, signals, "length", Lbins.astype(str))
    if "pressure_data" in sub:
        Pbins = pd.qcut(sub["pressure_data"], N_PRESSURE_BINS, duplicates="drop")
        rows += _group_rows(sub, signals, "pressure", Pbins.astype(str))
    return pd.DataFrame(rows)


def _fmt(s: str, v: float) -> str:
    unit, k = UNITS[s]
    x = abs(v) * k
    return f"{x:.3g} {unit}"


def describe(sub: pd.DataFrame, s: str) -> str:
    """The residual of one signal in words: a gain, an offset, or where it is largest."""
    r = sub[f"{s}_resid"].to_numpy()
    yhat = sub[f"{s}_model"].to_numpy()
    ss = float(np.dot(r, r))
    if ss <= 0:
        return f"{s} fits exactly"
    hh = float(np.dot(yhat, yhat))
    a = float(np.dot(r, yhat) / hh) if hh > 0 else 0.0
    share_gain = (a * a * hh) / ss if hh > 0 else 0.0
    mean = float(np.mean(r))
    share_offset = mean * mean * len(r) / ss
    if share_offset >= OFFSET_SHARE and share_offset >= share_gain - 0.05:
        how = "low" if mean > 0 else "high"
        return f"{s} reads {_fmt(s, mean)} {how} throughout"
    if share_gain > PROPORTIONAL_SHARE and a < 1.0:
        ratio = 1.0 - a  # data ≈ (1 − a) · model
        how = f"{1 / ratio:.3g}× low" if ratio < 1 else f"{ratio:.3g}× high"
        return f"{s} reads {how} throughout (data ≈ {ratio:.3g} × model)"
    best, share, part = _largest_phase(sub, s)
    bias = float(np.mean(part[f"{s}_resid"]))
    where = "below" if bias > 0 else "above"
    t0, t1 = float(part["t"].min()), float(part["t"].max())
    return (
        f"{s} lies {_fmt(s, bias)} {where} the model on average during {best} "
        f"(t = {t0:.2f}–{t1:.2f} s, {100 * share:.0f} % of its squared error, "
        f"RMS {_fmt(s, float(np.sqrt(np.mean(part[f'{s}_resid'] ** 2))))})"
    )


def _largest_phase(sub: pd.DataFrame, s: str) -> tuple[str, float, pd.DataFrame]:
    """The phase carrying the largest excess of squared residual over its sample share."""
    total = float(np.sum(sub[f"{s}_resid"] ** 2))
    best, best_score, best_share = "all", -np.inf, 1.0
    for g, part in sub.groupby("phase", sort=False):
        e = float(np.sum(part[f"{s}_resid"] ** 2)) / max(total, 1e-300)
        score = e - len(part) / len(sub)
        if score > best_score:
            best, best_score, best_share = str(g), score, e
    part = sub[sub["phase"] == best] if best != "all" else sub
    return best, best_share, part


def most_structured(struct: Mapping[str, Any]) -> str | None:
    """The structured signal furthest from noise (largest :attr:`Structure.excess`); None when
    every signal is at the noise. Where the gap lies, and what an effect must explain."""
    flagged = {s: st for s, st in struct.items() if st.structured}
    return max(flagged, key=lambda k: flagged[k].excess) if flagged else None


def locate(
    sub: pd.DataFrame, struct: Mapping[str, Structure], words: Mapping[str, str]
) -> Located | None:
    """The largest structured part: the most structured signal (block test), then its phase
    with the largest excess share of squared residual; None when no signal is structured."""
    s = most_structured(struct)
    if s is None:
        return None
    phase, share, part = _largest_phase(sub, s)
    w = words[s]
    if " throughout" in w:
        phase, part, share = "all", sub, 1.0
    mode = str(part["mode"].mode().iloc[0]) if len(part) else ""
    return Located(
        s,
        (float(part["t"].min()), float(part["t"].max())),
        (float(part["L"].min()), float(part["L"].max())),
        mode,
        phase,
        share,
        w,
    )
