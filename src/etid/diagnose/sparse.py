"""Beyond the library: a sparse regression of what is left (SINDy-style), reported as a hint.

The residual of the most structured signal is regressed on a library of functions of the
model's outputs and inputs at the data's samples — gauge pressure, its square, flow, length,
speed, their time derivatives, the GROWING indicator and products with it, time, and sines
and cosines of 0.5–5 Hz — by sequentially thresholded least squares (the STLSQ of SINDy,
Brunton et al. 2016) on standardised columns. The terms that survive, and the share of the
residual they remove, are a *hint* of an effect the library lacks, never a diagnosis.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from etid.diagnose.residuals import UNITS, Decomposition

THRESHOLD = 0.1
"""Coefficients below this fraction of the largest (standardised) are dropped."""
MAX_TERMS = 3
FREQUENCIES_HZ = (0.5, 1.0, 2.0, 3.0, 5.0)


def _library(frame, t: np.ndarray) -> dict[str, np.ndarray]:
    P = frame["pressure_model"].to_numpy()
    f = frame["flow_model"].to_numpy()
    L = frame["length_model"].to_numpy()
    v = np.gradient(L, t)
    grow = np.array([m.startswith("growing") for m in frame["mode"]], float)
    lib = {
        "1": np.ones_like(t),
        "P": P,
        "P²": P * P,
        "f": f,
        "L": L,
        "L̇": v,
        "dP/dt": np.gradient(P, t),
        "df/dt": np.gradient(f, t),
        "growing": grow,
        "growing·P": grow * P,
        "t": t,
    }
    for hz in FREQUENCIES_HZ:
        lib[f"sin {hz:g} Hz"] = np.sin(2 * np.pi * hz * t)
        lib[f"cos {hz:g} Hz"] = np.cos(2 * np.pi * hz * t)
    return lib


def stlsq(X: np.ndarray, y: np.ndarray, threshold: float, iters: int = 10) -> np.ndarray:
    """Sequentially thresholded least squares on standardised columns of X."""
    scale = np.std(X, axis=0)
    scale[scale == 0] = 1.0
    Xs = X / scale
    coef = np.linalg.lstsq(Xs, y, rcond=None)[0]
    for _ in range(iters):
        big = np.abs(coef) >= threshold * np.max(np.abs(coef))
        if big.sum() > MAX_TERMS:
            keep = np.argsort(-np.abs(coef))[:MAX_TERMS]
            big = np.zeros_like(big)
            big[keep] = True
        new = np.zeros_like(coef)
        new[big] = np.linalg.lstsq(Xs[:, big], y, rcond=None)[0]
        if np.array_equal(new != 0, coef != 0):
            coef = new
            break
        coef = new
    return coef / scale


def sparse_hint(dec: Decomposition, fit: Any) -> dict[str, Any] | None:
    """The hint for the most structured signal of a decomposition (None when none is)."""
    flagged = {s: st for s, st in dec.structure.items() if st.structured}
    if not flagged:
        return None
    s = max(flagged, key=lambda k: flagged[k].excess)
    sub = dec.frame[dec.frame["fitted"]]
    t = sub["t"].to_numpy()
    r = sub[f"{s}_resid"].to_numpy()
    lib = _library(sub, t)
    names = list(lib)
    X = np.column_stack([lib[n] for n in names])
    coef = stlsq(X, r, THRESHOLD)
    terms = {names[i]: float(c) for i, c in enumerate(coef) if c != 0.0}
    fitted = X @ coef
    removed = 1.0 - float(np.sum((r - fitted) ** 2) / max(np.sum(r**2), 1e-300))
    unit = UNITS[s][0]
    text = (
        f"{s} residual ≈ "
        + " + ".join(f"{c:.3g}·{n}" for n, c in terms.items())
        + f" (SI units; removes {100 * removed:.0f} % of its squared residual; {unit} shown "
        "elsewhere) — a hint, not a diagnosis"
    )
    return {"signal": s, "terms": terms, "removed_share": removed, "text": text}
