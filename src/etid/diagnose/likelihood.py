"""The likelihood of a fit with one unknown noise variance per signal, and its effective
sample size.

−2 ln L = Σ_s N_s ln σ̂_s² + const, with σ̂_s² = max(mean square residual, floor²) (maximum
likelihood per signal; the floor is the data's own point-to-point noise, so that no signal can
claim to fit below it). The lab's residuals are correlated in time, so N samples carry less
information than N independent ones: the effective size N_eff = N(1 − ρ)/(1 + ρ) of an AR(1)
process with the residual's lag-1 autocorrelation ρ (the same correction as
:mod:`etid.fitting.covariance`) scales every likelihood difference.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from etid.fitting.covariance import lag1_autocorrelation

MIN_EFFECTIVE = 2.0
"""Smallest effective sample size of a signal."""


def mean_squares(resid: Mapping[str, np.ndarray], mask: np.ndarray) -> dict[str, float]:
    """Each signal's mean squared residual on ``mask`` (inf for a run that blew up)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return {s: float(np.mean(r[mask] ** 2)) for s, r in resid.items()}


def minus_two_log_l(
    ms: Mapping[str, float], n: Mapping[str, float], floor: Mapping[str, float]
) -> float:
    """Σ_s n_s · ln max(ms_s, floor_s²) (the constant dropped); n may be effective sizes."""
    return float(sum(n[s] * np.log(max(ms[s], floor[s] ** 2)) for s in ms))


def effective_sizes(resid: Mapping[str, np.ndarray], mask: np.ndarray) -> dict[str, float]:
    """N_eff per signal of the fitted samples (AR(1) with the residual's lag-1 ρ ≥ 0)."""
    out = {}
    for s, r in resid.items():
        rho = max(lag1_autocorrelation(r[mask]), 0.0)
        n = int(mask.sum())
        out[s] = max(n * (1.0 - rho) / (1.0 + rho), MIN_EFFECTIVE)
    return out


def rmse(resid: Mapping[str, np.ndarray], mask: np.ndarray) -> dict[str, float]:
    return {
        s: float(np.sqrt(np.mean(r[mask] ** 2))) if mask.any() else np.nan for s, r in resid.items()
    }
