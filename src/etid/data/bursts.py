"""Start values and shooting states from the data, as the seed's manual procedure would have
them (section 5: "adjust PBA_static to match the pressure peaks, PHalt_dyn the valleys").

Growth bursts are read off the reel's speed: the tip is GROWING where L̇ exceeds a small
threshold. The sensed pressure at the onset of each burst estimates the break-away threshold,
at its end the stop threshold; with two or more bursts their drift with length estimates the
taper (P₂ = PBA − taper·L, P₁ = PHalt + taper·L).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etid.constants import L_DOT_REEL, L_REEL, P_GAUGE, T

GROWING_SPEED_M_S = 0.02
"""Reel speed above which the tip is taken as growing (20 mm/s)."""


@dataclass(frozen=True)
class Bursts:
    """Growth bursts found in a recording (data time, s; gauge pressure, Pa; length, m)."""

    onsets: np.ndarray
    ends: np.ndarray
    P_onset_gauge: np.ndarray
    P_end_gauge: np.ndarray
    L_onset: np.ndarray
    L_end: np.ndarray


def growing_fraction(data, speed: float = GROWING_SPEED_M_S) -> np.ndarray:
    """Smooth growing indicator g ∈ (0, 1) from the reel speed (0 where it is unknown)."""
    v = data[L_DOT_REEL].to_numpy(float)
    if not np.all(np.isfinite(v)):
        t = data[T].to_numpy(float)
        L = data[L_REEL].to_numpy(float)
        v = np.gradient(L, t)
    return 0.5 * (1.0 + np.tanh((v - speed) / (0.25 * speed)))


def find_bursts(data, speed: float = GROWING_SPEED_M_S, min_duration_s: float = 0.08) -> Bursts:
    """Growth bursts: runs where the reel speed exceeds ``speed`` for at least
    ``min_duration_s``; a burst still running at the end of the record has no end."""
    g = growing_fraction(data, speed) > 0.5
    t = data[T].to_numpy(float)
    P = data[P_GAUGE].to_numpy(float)
    L = data[L_REEL].to_numpy(float)
    edges = np.diff(g.astype(int))
    starts = list(np.flatnonzero(edges == 1) + 1)
    stops = list(np.flatnonzero(edges == -1) + 1)
    if g[0]:
        starts = [0, *starts]
    on, off = [], []
    for s in starts:
        later = [e for e in stops if e > s]
        e = later[0] if later else None
        if (t[e] if e is not None else t[-1]) - t[s] >= min_duration_s:
            on.append(s)
            off.append(e)
    ends = [e for e in off if e is not None]
    return Bursts(
        onsets=t[on],
        ends=t[ends] if ends else np.array([]),
        P_onset_gauge=P[on],
        P_end_gauge=P[ends] if ends else np.array([]),
        L_onset=L[on],
        L_end=L[ends] if ends else np.array([]),
    )


def threshold_lines(
    L_onset: np.ndarray, P_onset: np.ndarray, L_end: np.ndarray, P_end: np.ndarray
) -> tuple[float, float, float]:
    """Eq. 19 through the bursts: the least-squares (P₂, P₁, taper) of P_onset = P₂ − taper·L
    and P_end = P₁ + taper·L (any pressure and length units; needs an onset and an end)."""
    A = [[1.0, 0.0, -L] for L in L_onset] + [[0.0, 1.0, L] for L in L_end]
    y = [*P_onset, *P_end]
    sol, *_ = np.linalg.lstsq(np.array(A), np.array(y, float), rcond=None)
    return float(sol[0]), float(sol[1]), float(sol[2])


def threshold_estimates(data, P_atm: float) -> dict[str, float]:
    """PBA_static, PHalt_dyn and threshold_taper [Pa, Pa, Pa/m] from the bursts (absolute
    pressures with the model's Patm); only what the data show is returned."""
    b = find_bursts(data)
    out: dict[str, float] = {}
    if len(b.onsets) == 0:
        return out
    L0 = b.L_onset[0]
    if len(b.ends) >= 1 and len(b.onsets) >= 2:
        # the first onset starts from rest: static break-away
        pba, phalt, taper = threshold_lines(
            b.L_onset[1:] - L0, b.P_onset_gauge[1:], b.L_end - L0, b.P_end_gauge
        )
        out.update(PBA_static=P_atm + pba, PHalt_dyn=P_atm + phalt, threshold_taper=max(taper, 0))
    elif len(b.ends) >= 1:
        out.update(PBA_static=P_atm + b.P_onset_gauge[0], PHalt_dyn=P_atm + b.P_end_gauge[0])
    else:
        out["PBA_static"] = P_atm + b.P_onset_gauge[0]
    return out
