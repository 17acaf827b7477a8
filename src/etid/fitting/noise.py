"""The data's own noise, and how far a fit's residuals are from it.

The noise level of a signal is its robust point-to-point scatter: the MAD of the second
differences divided by √6 (for white noise of standard deviation σ, the second difference has
variance 6σ²), :func:`noise_level`. It is blind to slow model mismatch, so the ratio

    residual RMS / point-to-point noise

says how far a fit is from "as good as the data allow" (1 for white noise; the lab's processed
files and the synthetic lab-like noise are correlated in time, so even the truth scores a few
times its point-to-point level, and the ratio is compared with the truth's where it is known).
The fit's likelihood does not use these levels (:mod:`etid.fitting.objective` profiles the
variances); the multiple-shooting stages use them floored at a fraction of the range
(:attr:`etid.fitting.options.FitOptions.noise_floor_fraction`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from etid.model.registry import MODEL_INDEX, NUISANCE_NAMES
from etid.model.sensors import nuisance_values

if TYPE_CHECKING:
    from etid.fitting.problem import FitProblem

MAD_TO_SIGMA = 1.4826
"""Median absolute deviation → standard deviation of a Gaussian."""


def noise_level(y: np.ndarray, floor_fraction: float = 0.0) -> float:
    """Robust point-to-point noise of a signal (MAD of second differences / √6), floored at
    ``floor_fraction`` of the signal's range (and at 1e-12)."""
    y = np.asarray(y, float)
    d2 = np.diff(y, 2)
    hf = MAD_TO_SIGMA * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0) if len(d2) else 0.0
    span = float(np.ptp(y)) if len(y) else 0.0
    return float(max(hf, floor_fraction * span, 1e-12))


def data_noise(problem: FitProblem) -> dict[str, float]:
    """The point-to-point noise of each fitted signal of a problem's data (no range floor),
    in the signal's SI unit."""
    return {s: noise_level(problem.y[s]) for s in problem.fitted_signals()}


def residual_rms(problem: FitProblem, values: Mapping[str, float]) -> dict[str, float]:
    """Residual RMS of each fitted signal on the exact simulator at decision values (offsets,
    gain and start time as given), in the signal's SI unit."""
    p = problem.model_vector(values)
    nu = nuisance_values({k: v for k, v in values.items() if k in NUISANCE_NAMES})
    rows = problem.exact_rows(p, nu["t_start"])
    rms = problem.residual_rms(problem.predictions(rows, p[MODEL_INDEX["Patm"]], nu))
    return {s: rms[s] for s in problem.fitted_signals()}


def noise_ratios(problem: FitProblem, values: Mapping[str, float]) -> dict[str, float]:
    """Residual RMS over the data's point-to-point noise, per fitted signal."""
    noise = data_noise(problem)
    return {s: r / noise[s] for s, r in residual_rms(problem, values).items()}
