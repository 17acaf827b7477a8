"""Structure or noise: is a residual what the sensors' own noise would leave?

The lab's noise is correlated over a few samples (the files are smoothed), model error over
tenths of seconds to seconds. The test compares the residual's means over blocks of
``BLOCK_S`` with the variance that short-range correlated noise would give them,
v_b = (γ₀ + 2 Σ_k (1 − k/B) γ_k)/B, from the autocovariances of the residual's deviations from
its block means (lags ≤ ``NOISE_LAGS`` measured, a geometric tail beyond): χ² = Σ m_j²/v_b
over the blocks, about χ²(n_blocks) for noise. Slow structure moves the block means, not the
deviations from them. A residual whose RMS is far above the data's own point-to-point noise
(``MAX_NOISE_RATIO``) is structured whatever its time scale. Also
reported: the Wald–Wolfowitz runs test on the block means' signs and the Ljung–Box test on
the block means (statsmodels), and the lag-1 autocorrelation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats
from statsmodels.sandbox.stats.runs import runstest_1samp
from statsmodels.stats.diagnostic import acorr_ljungbox

from etid.fitting.covariance import lag1_autocorrelation

BLOCK_S = 0.4
"""Block length [s]: longer than the noise's correlation (≲ 0.1 s in the lab's files)."""
NOISE_LAGS = 3
"""Lags [samples] over which the noise may be correlated."""
P_STRUCTURED = 1e-3
"""p-value of the block test below which a residual is called structured."""
MAX_NOISE_RATIO = 12.0
"""A residual whose RMS exceeds this many times the data's own point-to-point noise is
structured whatever its time scale (the block test cannot see oscillations faster than its
blocks; the synthetic lab-like noise leaves residuals 4–7× its point-to-point level)."""


@dataclass(frozen=True)
class Structure:
    """The block test of one residual: ``chi2`` over ``n_blocks``, its ``p_value``,
    ``ratio`` = χ²/n_blocks (≈ 1 for noise), ``structured``; ``block_means``, ``block_t``
    (block centres, s), ``block_var`` (noise variance of a block mean); the lag-1
    autocorrelation ``rho1``; runs-test and Ljung–Box p-values of the block means."""

    chi2: float
    n_blocks: int
    p_value: float
    ratio: float
    structured: bool
    block_means: np.ndarray
    block_t: np.ndarray
    block_var: float
    rho1: float
    runs_p: float
    ljung_box_p: float
    noise_ratio: float = 0.0
    """RMS of the residual over the data's point-to-point noise."""

    @property
    def excess(self) -> float:
        """How far from noise: ln of the block ratio, or of the RMS over the point-to-point
        noise beyond :data:`MAX_NOISE_RATIO`, whichever is larger (0 for noise)."""
        return excess_of(self.ratio, self.noise_ratio)


def excess_of(ratio: float, noise_ratio: float) -> float:
    """How far from noise a residual is (:attr:`Structure.excess`) from its block ratio and
    its RMS over the point-to-point noise."""
    block = float(np.log(ratio)) if ratio > 0 else 0.0
    level = float(np.log(noise_ratio / MAX_NOISE_RATIO)) if noise_ratio > 0 else 0.0
    return max(0.0, block, level)


def block_length(t: np.ndarray) -> int:
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.02
    return max(2 * NOISE_LAGS + 2, round(BLOCK_S / dt))


def structure_test(r: np.ndarray, t: np.ndarray, noise: float | None = None) -> Structure:
    """The block test (module docstring) of residual ``r`` at times ``t``; with ``noise``,
    the data's point-to-point noise, a residual far above it is structured too."""
    r = np.asarray(r, float)
    ratio_pp = float(np.sqrt(np.mean(r * r)) / noise) if noise and len(r) else 0.0
    B = block_length(t)
    nb = len(r) // B
    if nb < 3:
        return Structure(
            0.0, nb, 1.0, 1.0, False, np.array([]), np.array([]), 0.0, 0.0, 1.0, 1.0, ratio_pp
        )
    used = r[: nb * B]
    m = used.reshape(nb, B).mean(axis=1)
    tc = t[: nb * B].reshape(nb, B).mean(axis=1)
    # noise variance of a block mean from the autocovariances of the deviations from the
    # block means (slow structure leaves with the means); demeaning lowers each by about the
    # block mean's variance, which is added back self-consistently; beyond lag 1 the
    # autocovariance decays geometrically at the rate γ₂/γ₁ (AR(1)-like tail)
    a = (used - np.repeat(m, B)).reshape(nb, B)
    dev = [float(np.mean(a * a))]
    for k in range(1, NOISE_LAGS + 1):
        dev.append(float(np.mean(a[:, k:] * a[:, :-k])))
    k = np.arange(1, B)
    v_b = dev[0] / B
    for _ in range(20):
        g = [d + v_b for d in dev]
        rho = float(np.clip(g[2] / g[1], 0.0, 0.95)) if g[1] > 0 else 0.0
        tail = np.maximum(g[1], 0.0) * rho ** (k - 1.0)
        v_new = (g[0] + 2.0 * np.sum((1.0 - k / B) * tail)) / B
        if abs(v_new - v_b) <= 1e-9 * v_new:
            break
        v_b = v_new
    v_b = max(v_b, 1e-300)
    chi2 = float(np.sum(m * m) / v_b)
    p = float(stats.chi2.sf(chi2, nb))
    runs_p = 1.0
    if nb >= 6 and len(np.unique(np.sign(m))) > 1:
        runs_p = float(runstest_1samp(m, cutoff=0.0, correction=True)[1])
    lb = acorr_ljungbox(m, lags=[min(3, nb - 2)], return_df=True)
    return Structure(
        chi2,
        nb,
        p,
        chi2 / nb,
        bool(p < P_STRUCTURED or ratio_pp > MAX_NOISE_RATIO),
        m,
        tc,
        v_b,
        lag1_autocorrelation(r),
        runs_p,
        float(lb["lb_pvalue"].iloc[0]),
        ratio_pp,
    )
