"""The covariance helper (etid.fitting.covariance) against linear least squares."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from etid.fitting.covariance import central_jacobian, covariance, lag1_autocorrelation


def test_white_noise_gives_the_textbook_covariance() -> None:
    """y = a + b·x with unit-variance white noise: cov = s²(XᵀX)⁻¹, no inflation to speak of."""
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 1.0, 2000)
    X = np.column_stack([np.ones_like(x), x])
    y = X @ [1.0, 2.0] + rng.normal(0.0, 1.0, x.size)
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = X @ beta - y
    cov = covariance(X, r, ["a", "b"])
    s2 = r @ r / (x.size - 2)
    assert cov.uncorrected == pytest.approx(s2 * np.linalg.inv(X.T @ X), rel=1e-12)
    assert abs(cov.rho) < 0.05 and cov.inflation == pytest.approx(1.0, abs=0.1)
    assert cov.rank == 2


def test_correlated_noise_inflates_the_errors_to_their_true_size() -> None:
    """With AR(1) noise (ρ = 0.9) the naive error of a mean is ~√19 too small; the corrected
    one is within 25 % of the spread over repeated experiments."""
    rng = np.random.default_rng(4)
    n, rho = 4000, 0.9
    means, ses, naive = [], [], []
    for _ in range(200):
        e = lfilter([1.0], [1.0, -rho], rng.normal(0.0, 1.0, n))
        X = np.ones((n, 1))
        r = e - e.mean()
        c = covariance(X, r, ["mean"])
        means.append(e.mean())
        ses.append(c.stderr[0])
        naive.append(np.sqrt(c.uncorrected[0, 0]))
    spread = np.std(means)
    assert np.median(ses) == pytest.approx(spread, rel=0.25)
    assert np.median(naive) < 0.35 * spread


def test_scale_reports_the_values_covariance() -> None:
    X = np.column_stack([np.ones(50), np.arange(50.0)])
    r = np.random.default_rng(0).normal(size=50)
    a = covariance(X, r, ["a", "b"])
    b = covariance(X, r, ["a", "b"], scale=np.array([2.0, 10.0]))
    assert b.uncorrected == pytest.approx(a.uncorrected * np.outer([2, 10], [2, 10]))
    assert b.correlation == pytest.approx(a.correlation)


def test_central_jacobian_of_a_known_function() -> None:
    def f(z: np.ndarray) -> np.ndarray:
        return np.array([z[0] ** 2, np.sin(z[1]), z[0] * z[1]])

    z = np.array([0.7, 0.3])
    J = central_jacobian(f, z, 1e-5)
    expected = np.array([[1.4, 0.0], [0.0, np.cos(0.3)], [0.3, 0.7]])
    assert J == pytest.approx(expected, abs=1e-8)
    # at an upper bound the difference is one-sided and still close
    J1 = central_jacobian(f, z, 1e-6, upper=np.array([0.7, 10.0]))
    assert J1[0, 0] == pytest.approx(1.4, abs=1e-5)


def test_lag1_autocorrelation_of_a_sine_is_high() -> None:
    assert lag1_autocorrelation(np.sin(np.linspace(0, 10, 1000))) > 0.99
    assert lag1_autocorrelation(np.array([1.0, 2.0])) == 0.0
