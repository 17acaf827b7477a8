"""Covariance of fitted parameters: (JᵀJ)⁻¹ of the noise-normalised residuals, corrected for
the residuals' correlation in time.

Least squares with residuals r = (ŷ − y)/σ and Jacobian J gives cov = s²·(JᵀJ)⁻¹ with
s² = Σr²/(n − k). The lab's residuals are strongly correlated from sample to sample (the files
are smoothed, and model mismatch is slow), so n samples carry less information than n
independent ones. The correction used here is the AR(1) variance inflation
(1 + ρ)/(1 − ρ) for the largest lag-1 autocorrelation ρ of the residual blocks (one block per
signal): it scales the covariance, i.e. the standard errors by √((1 + ρ)/(1 − ρ)). Even so the
errors are lower bounds where the residuals are dominated by model mismatch.

One helper for every fit: the fixed-volume fills (:mod:`etid.analysis.fills`) pass the
Jacobian of ``scipy.optimize.least_squares``; the eversion fits a central-difference Jacobian
of the exact simulator's residuals (:func:`decision_covariance`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from etid.fitting.problem import FitProblem
from etid.model.registry import REGISTRY

DEFAULT_STEP_Z = 1e-3
"""Central-difference step in the optimiser's O(1) variables."""


@dataclass(frozen=True)
class Covariance:
    """Covariance of named variables.

    ``covariance`` (k × k), ``stderr``, ``correlation``; ``s2`` the residual variance factor
    Σr²/(n − k); ``rho`` the largest lag-1 autocorrelation of the residual blocks and
    ``inflation`` = (1 + ρ)/(1 − ρ) ≥ 1, already applied to ``covariance`` (``uncorrected`` is
    without it); ``rank`` of JᵀJ (< k: some combination is not determined)."""

    names: tuple[str, ...]
    covariance: np.ndarray
    uncorrected: np.ndarray
    s2: float
    rho: float
    inflation: float
    rank: int

    @property
    def stderr(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        se = self.stderr
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance / np.outer(se, se)


def lag1_autocorrelation(r: np.ndarray) -> float:
    """Lag-1 autocorrelation of a residual series (0 for fewer than 3 samples)."""
    r = np.asarray(r, float)
    if len(r) < 3:
        return 0.0
    r = r - r.mean()
    den = float(np.dot(r, r))
    return float(np.dot(r[1:], r[:-1]) / den) if den > 0 else 0.0


def covariance(
    J: np.ndarray,
    residuals: np.ndarray,
    names: Sequence[str],
    blocks: Sequence[int] | None = None,
    scale: np.ndarray | None = None,
) -> Covariance:
    """Covariance from the Jacobian ``J`` (n × k) of noise-normalised ``residuals`` (n).

    ``blocks``: lengths of consecutive residual blocks (signals) for the autocorrelation
    (default one block); ``scale``: dvalue/dvariable per column, to report the covariance of
    the values rather than of the optimiser's variables.
    """
    J = np.asarray(J, float)
    r = np.asarray(residuals, float)
    n, k = J.shape
    s2 = float(np.dot(r, r)) / max(n - k, 1)
    JTJ = J.T @ J
    rank = int(np.linalg.matrix_rank(JTJ))
    try:
        inv = np.linalg.inv(JTJ) if rank == k else np.linalg.pinv(JTJ)
    except np.linalg.LinAlgError:
        inv = np.linalg.pinv(JTJ)
    cov = inv * s2
    if scale is not None:
        D = np.asarray(scale, float)
        cov = cov * np.outer(D, D)
    edges = np.cumsum([0, *(blocks or [n])])
    rho = max([lag1_autocorrelation(r[a:b]) for a, b in pairwise(edges)] + [0.0])
    inflation = (1.0 + rho) / (1.0 - rho) if rho < 1.0 else math.inf
    return Covariance(tuple(names), cov * inflation, cov, s2, rho, inflation, rank)


def central_jacobian(
    fun: Callable[[np.ndarray], np.ndarray],
    z0: np.ndarray,
    step: float | np.ndarray = DEFAULT_STEP_Z,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> np.ndarray:
    """Jacobian of ``fun`` at ``z0`` by central differences (one-sided at a bound)."""
    z0 = np.asarray(z0, float)
    h = np.broadcast_to(np.asarray(step, float), z0.shape)
    lo = np.full_like(z0, -np.inf) if lower is None else np.asarray(lower, float)
    hi = np.full_like(z0, np.inf) if upper is None else np.asarray(upper, float)
    f0 = None
    cols = []
    for i in range(len(z0)):
        zp, zm = z0.copy(), z0.copy()
        zp[i] = min(z0[i] + h[i], hi[i])
        zm[i] = max(z0[i] - h[i], lo[i])
        if zp[i] == z0[i] or zm[i] == z0[i]:
            f0 = fun(z0) if f0 is None else f0
        fp = fun(zp) if zp[i] != z0[i] else f0
        fm = fun(zm) if zm[i] != z0[i] else f0
        cols.append((fp - fm) / (zp[i] - zm[i]))
    return np.column_stack(cols)


def decision_covariance(
    problem: FitProblem, values: Mapping[str, float], step: float = DEFAULT_STEP_Z
) -> Covariance:
    """Covariance of a fit's decision values (free and fitted nuisance, physical units) from
    the exact simulator's noise-normalised residuals, with the AR(1) correction."""
    names = list(problem.decision_names)
    zlo, zhi = problem.z_bounds(names)
    z0 = np.array([problem.to_z(n, values[n]) for n in names], float)
    fixed = {k: v for k, v in values.items() if k not in names}

    def fun(z: np.ndarray) -> np.ndarray:
        v = {**fixed, **{n: float(problem.from_z(n, z[i])) for i, n in enumerate(names)}}
        return problem.residuals(v, weighted=False)

    J = central_jacobian(fun, z0, step, zlo, zhi)
    r = fun(z0)
    scale = np.array(
        [values[n] if REGISTRY[n].scale == "log" else REGISTRY[n].magnitude for n in names]
    )
    blocks = [len(problem.t)] * len(problem.fitted_signals())
    return covariance(J, r, names, blocks, scale)
