"""The data's own noise, and how far a fit's residuals are from it.

The noise level of a signal is its robust point-to-point scatter: the MAD of the second
differences divided by √6 (for white noise of standard deviation σ, the second difference has
variance 6σ²), :func:`noise_level`. It is blind to slow model mismatch, so the ratio

    residual RMS / point-to-point noise

says how far a fit is from "as good as the data allow" (1 for white noise; the lab's processed
files and the synthetic lab-like noise are correlated in time, so even the truth scores a few
times its point-to-point level: median 2.6×, 2.5×, 1.5× for pressure, flow and length,
``benchmarks/results/noise.md``).
The fit's likelihood does not use these levels (:mod:`etid.fitting.objective` profiles the
variances); the multiple-shooting stages use them floored at a fraction of the range
(:attr:`etid.fitting.options.FitOptions.noise_floor_fraction`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from etid.fitting.problem import FitProblem

MAD_TO_SIGMA = 1.4826
"""Median absolute deviation → standard deviation of a Gaussian."""


def second_difference_noise(d2: np.ndarray) -> float:
    """Robust standard deviation of white noise from its second differences ``d2`` (their MAD
    / √6; 0 for none): the point-to-point noise of :func:`noise_level`, for a chosen subset
    of a signal's second differences."""
    if not len(d2):
        return 0.0
    return float(MAD_TO_SIGMA * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def noise_level(y: np.ndarray, floor_fraction: float = 0.0) -> float:
    """Robust point-to-point noise of a signal (MAD of second differences / √6), floored at
    ``floor_fraction`` of the signal's range (and at 1e-12)."""
    y = np.asarray(y, float)
    hf = second_difference_noise(np.diff(y, 2))
    span = float(np.ptp(y)) if len(y) else 0.0
    return float(max(hf, floor_fraction * span, 1e-12))


def noise_ratios(problem: FitProblem, values: Mapping[str, float]) -> dict[str, float]:
    """Residual RMS on the exact simulator at decision values (offsets, gain and start time as
    given) over the data's point-to-point noise
    (:meth:`~etid.fitting.problem.FitProblem.data_noise`), per fitted signal."""
    rms = problem.residual_rms(problem.exact_predictions(values)[0])
    noise = problem.data_noise()
    return {s: rms[s] / noise[s] for s in problem.fitted_signals()}
