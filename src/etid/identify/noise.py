"""The noise model of the identification and its correction for residuals correlated in time.

Likelihood: each fitted signal s has Gaussian noise of standard deviation σ_s, estimated by
maximum likelihood (the residual RMS at the optimum, :func:`etid.identify.run.refine`), so that
−2 ln L = χ² + const with χ² = Σ_s Σ_i ((ŷ_si − y_si)/σ_s)², the sum of squares of
:meth:`etid.fitting.problem.FitProblem.residuals` (``weighted=False``).

That χ² treats the N samples of a signal as independent. The lab's residuals are not: the
files are processed, and model mismatch is slow, so neighbouring residuals are nearly equal.
The correction used here is an **effective sample size**: per signal, the integrated
autocorrelation time τ_s = 1 + 2 Σ_k ρ_s(k) of the noise-normalised residuals at the optimum
(Sokal's automatic window, c = 5, as implemented by ``emcee.autocorr.integrated_time``), so
that the signal's N samples carry the information of N/τ_s independent ones. The signals'
times are pooled into one factor τ̄, their mean weighted by each signal's χ² share, and every
χ² threshold is multiplied by τ̄ (equivalently, the likelihood is χ²/τ̄). For a parameter whose
sensitivity varies slowly compared with the residuals' correlation time, this is the exact
variance inflation of least squares under stationary correlated noise; where the residuals
are dominated by model mismatch with correlation times comparable to the record, the window
truncates and τ̄ is a lower bound (intervals are then still optimistic).

Thresholds (Wilks): pointwise 95 % intervals Δχ² ≤ χ²₁(0.95) = 3.84, simultaneous ones
Δχ² ≤ χ²_k(0.95) for the k estimated variables; corrected: both × τ̄.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from emcee.autocorr import integrated_time
from scipy import stats

CONFIDENCE = 0.95
SOKAL_WINDOW_C = 5.0
"""Window constant of the integrated autocorrelation time (emcee's and Sokal's default)."""


def autocorrelation_time(r: np.ndarray) -> float:
    """Integrated autocorrelation time τ = 1 + 2 Σ ρ(k) of a series (Sokal's window, c = 5);
    1 for fewer than 4 samples or a constant series."""
    r = np.asarray(r, float)
    if len(r) < 4 or not np.isfinite(r).all() or np.ptp(r) == 0.0:
        return 1.0
    tau = float(integrated_time(r, c=SOKAL_WINDOW_C, tol=0, quiet=True)[0])
    return max(tau, 1.0) if np.isfinite(tau) else 1.0


def lag1(r: np.ndarray) -> float:
    """Lag-1 autocorrelation of a series (for the report: an AR(1) reading of the same)."""
    r = np.asarray(r, float) - np.mean(r)
    den = float(r @ r)
    return float(r[1:] @ r[:-1] / den) if den > 0 and len(r) > 2 else 0.0


@dataclass(frozen=True)
class NoiseCorrection:
    """Per-signal integrated autocorrelation times ``tau`` and lag-1 correlations ``rho1`` of
    the residuals at the optimum, samples per signal ``n``, each signal's χ² ``chi2``; the
    pooled factor ``tau_pooled`` (χ²-weighted mean of ``tau``, ≥ 1) applied to thresholds."""

    tau: dict[str, float]
    rho1: dict[str, float]
    chi2: dict[str, float]
    n: int
    tau_pooled: float
    method: str = "effective sample size: integrated autocorrelation time (Sokal window, c=5)"

    @property
    def n_effective(self) -> dict[str, float]:
        """Effective number of independent samples per signal, N/τ_s."""
        return {s: self.n / t for s, t in self.tau.items()}

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "tau": dict(self.tau),
            "rho1": dict(self.rho1),
            "chi2": dict(self.chi2),
            "n": self.n,
            "n_effective": self.n_effective,
            "tau_pooled": self.tau_pooled,
        }


def correction(blocks: Mapping[str, np.ndarray]) -> NoiseCorrection:
    """The correction from the noise-normalised residuals of each signal at the optimum."""
    tau = {s: autocorrelation_time(r) for s, r in blocks.items()}
    rho1 = {s: lag1(r) for s, r in blocks.items()}
    chi2 = {s: float(np.dot(r, r)) for s, r in blocks.items()}
    total = sum(chi2.values())
    if total > 0:
        pooled = sum(chi2[s] * tau[s] for s in blocks) / total
    else:
        pooled = float(np.mean(list(tau.values()))) if tau else 1.0
    n = len(next(iter(blocks.values()))) if blocks else 0
    return NoiseCorrection(tau, rho1, chi2, n, max(1.0, float(pooled)))


@dataclass(frozen=True)
class Thresholds:
    """Δχ² thresholds of 95 % intervals: pointwise (1 degree of freedom) and simultaneous
    (``k`` degrees of freedom), naive (independent samples) and corrected (× τ̄)."""

    k: int
    tau: float
    confidence: float = CONFIDENCE

    @property
    def pointwise_naive(self) -> float:
        return float(stats.chi2.ppf(self.confidence, 1))

    @property
    def simultaneous_naive(self) -> float:
        return float(stats.chi2.ppf(self.confidence, max(self.k, 1)))

    @property
    def pointwise(self) -> float:
        return self.tau * self.pointwise_naive

    @property
    def simultaneous(self) -> float:
        return self.tau * self.simultaneous_naive

    def to_dict(self) -> dict:
        return {
            "confidence": self.confidence,
            "k": self.k,
            "tau": self.tau,
            "pointwise_naive": self.pointwise_naive,
            "simultaneous_naive": self.simultaneous_naive,
            "pointwise": self.pointwise,
            "simultaneous": self.simultaneous,
        }


def split_blocks(r: np.ndarray, signals: Sequence[str]) -> dict[str, np.ndarray]:
    """A concatenated residual vector (equal blocks, ``signals`` order) as one array per signal."""
    n = len(r) // max(len(signals), 1)
    return {s: np.asarray(r[i * n : (i + 1) * n]) for i, s in enumerate(signals)}
