"""Fits of a :class:`~etid.diagnose.spec.ModelSpec` on the exact simulator: a multi-start
search (screened in parallel simulator batches) and local refits (SciPy's trust-region least
squares, the Jacobian by forward differences in one batch). The noise variance of each
signal is re-estimated between least-squares rounds (maximum likelihood per signal).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from etid.diagnose.evaluate import SIGNALS, Evaluator, Predictions
from etid.diagnose.likelihood import mean_squares, minus_two_log_l

FD_STEP_Z = 0.01
"""Forward-difference step in the O(1) decision variables (larger than the simulator's
switching-time quantisation to dt)."""
SIGMA_ROUNDS = 2
LSQ_MAX_NFEV = 20
BLOWN_UP = 1e6
"""Residual [noise SDs] that stands for a non-finite or larger one in least squares."""
FTOL = 1e-8
"""Relative change of the cost at which least squares stops (SciPy's default)."""


@dataclass
class Fit:
    """A fitted spec: ``z`` decision vector, ``values`` (decision and profiled nuisance),
    ``m2ll`` −2 ln L on the fitted samples (per-signal ML variances), ``nfev``."""

    evaluator: Evaluator
    z: np.ndarray
    values: dict[str, float]
    m2ll: float
    pred: Predictions
    nfev: int

    @property
    def residuals(self) -> dict[str, np.ndarray]:
        return self.evaluator.residuals(self.pred)


def m2ll_batch(ev: Evaluator, pred: Predictions, floor: Mapping[str, float]) -> np.ndarray:
    """−2 ln L of every prediction of a batch on the fitted samples (1e30 where not finite)."""
    w = ev.fit_mask
    n = {s: float(w.sum()) for s in SIGNALS}
    out = np.empty(len(pred.nuisance))
    for i in range(len(out)):
        ms = mean_squares(ev.residuals(pred, i), w)
        out[i] = minus_two_log_l(ms, n, floor)
    return np.where(np.isfinite(out), out, 1e30)


def fit_of(ev: Evaluator, z: np.ndarray, floor: Mapping[str, float], nfev: int) -> Fit:
    """The fit at decision vector ``z`` (one simulation)."""
    pred = ev.predict(z[None, :])
    m2ll = float(m2ll_batch(ev, pred, floor)[0])
    return Fit(ev, z, ev.full_values(z, pred), m2ll, pred, nfev)


def global_fit(
    ev: Evaluator,
    floor: Mapping[str, float],
    x0: Sequence[Mapping[str, float]],
    seed: int,
    n_screen: int = 256,
    n_local: int = 6,
    jitter: float = 0.5,
    n_seed_local: int = 6,
) -> Fit:
    """Multi-start search: ``n_screen`` points — the starts ``x0``, Gaussian jitter of them
    (``jitter`` in the O(1) variables) and a Latin hypercube over the bounds, half each —
    scored on the exact simulator in parallel batches; least squares (:func:`local_fit`) from
    the ``n_local`` best distinct ones and from ``n_seed_local`` of the starts spread over
    their list. (Differential evolution on this hybrid model's
    rugged likelihood needed 10⁴ runs and still missed the optimum that a few least-squares
    descents from data-informed starts reach.)"""
    k = len(ev.names)
    rng = np.random.default_rng(seed)
    Z0 = np.array([ev.z_of(v) for v in x0]) if x0 else np.zeros((0, k))
    n_rest = max(n_screen - len(Z0), 0)
    n_jit = n_rest // 2 if len(Z0) else 0
    span = ev.z_hi - ev.z_lo
    jit = (
        Z0[rng.integers(0, len(Z0), n_jit)] + jitter * rng.standard_normal((n_jit, k))
        if n_jit
        else np.zeros((0, k))
    )
    lhs = ev.z_lo + span * _latin(n_rest - n_jit, k, rng)
    Z = np.clip(np.vstack([Z0, jit, lhs]), ev.z_lo, ev.z_hi)
    cost = m2ll_batch(ev, ev.predict(Z), floor)
    order = np.argsort(cost)
    picks: list[np.ndarray] = []
    for i in order:
        if all(np.max(np.abs(Z[i] - p)) > 0.05 for p in picks):
            picks.append(Z[i])
        if len(picks) >= n_local:
            break
    # descents from the starts themselves too: a good basin need not screen best
    if len(Z0):
        step = max(1, len(Z0) // n_seed_local)
        picks += [Z0[i] for i in range(0, len(Z0), step)][:n_seed_local]
    best = local_fit(ev, floor, picks)
    best.nfev += len(Z)
    return best


def _latin(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    if n <= 0:
        return np.zeros((0, k))
    return (rng.permuted(np.tile(np.arange(n), (k, 1)), axis=1).T + rng.random((n, k))) / n


def local_fit(
    ev: Evaluator,
    floor: Mapping[str, float],
    starts: Sequence[np.ndarray],
    max_nfev: int = LSQ_MAX_NFEV,
    sigma_rounds: int = SIGMA_ROUNDS,
    ftol: float = FTOL,
) -> Fit:
    """Least squares from each start with the per-signal noise re-estimated between
    ``sigma_rounds`` rounds; the best by −2 ln L (never worse than the best start)."""
    best: Fit | None = None
    nfev_total = 0
    for z0 in starts:
        z = np.clip(np.asarray(z0, float), ev.z_lo, ev.z_hi)
        if not len(z):
            fit = fit_of(ev, z, floor, 1)
        else:
            fit = fit_of(ev, z, floor, 1)
            for _ in range(sigma_rounds):
                sig = noise_sigmas(fit, floor)
                z_new, n = lsq(ev, fit.z, sig, max_nfev, ftol)
                nfev_total += n
                cand = fit_of(ev, z_new, floor, 1)
                if cand.m2ll < fit.m2ll - 1e-9:
                    fit = cand
                else:
                    break
        nfev_total += 1
        if best is None or fit.m2ll < best.m2ll:
            best = fit
    assert best is not None
    best.nfev = nfev_total
    return best


def noise_sigmas(fit: Fit, floor: Mapping[str, float]) -> dict[str, float]:
    """Each signal's ML noise SD of a fit (its RMS residual on the fitted samples, floored)."""
    ms = mean_squares(fit.residuals, fit.evaluator.fit_mask)
    return {s: float(np.sqrt(max(ms[s], floor[s] ** 2))) for s in SIGNALS}


def residual_vector(
    ev: Evaluator, pred: Predictions, sig: Mapping[str, float], i: int
) -> np.ndarray:
    """Prediction ``i``'s residuals on the fitted samples in noise units, signals stacked."""
    w = ev.fit_mask
    r = ev.residuals(pred, i)
    return np.concatenate([r[s][w] / sig[s] for s in SIGNALS])


def lsq(
    ev: Evaluator, z0: np.ndarray, sig: Mapping[str, float], max_nfev: int, ftol: float = FTOL
) -> tuple[np.ndarray, int]:
    """SciPy's trust-region least squares in noise units from ``z0``: (optimum, simulations)."""
    count = [0]

    def fun(z: np.ndarray) -> np.ndarray:
        count[0] += 1
        v = residual_vector(ev, ev.predict(z[None, :]), sig, 0)
        # a run that blew up: a large finite residual (squares that overflow stall the step)
        return np.clip(np.where(np.isfinite(v), v, BLOWN_UP), -BLOWN_UP, BLOWN_UP)

    def jac(z: np.ndarray) -> np.ndarray:
        k = len(z)
        h = np.where(z + FD_STEP_Z <= ev.z_hi, FD_STEP_Z, -FD_STEP_Z)
        Z = np.vstack([z, z + np.diag(h)])
        pred = ev.predict(Z)
        count[0] += k + 1
        f0 = residual_vector(ev, pred, sig, 0)
        cols = [(residual_vector(ev, pred, sig, i + 1) - f0) / h[i] for i in range(k)]
        J = np.column_stack(cols)
        return np.where(np.isfinite(J), J, 0.0)

    lo, hi = ev.z_lo, ev.z_hi
    z0 = np.clip(z0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    res = least_squares(
        fun, z0, jac=jac, bounds=(lo, hi), method="trf", max_nfev=max_nfev, ftol=ftol
    )
    return res.x, count[0]


def jacobian(
    ev: Evaluator, z: np.ndarray, sig: Mapping[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    """(residual vector, central-difference Jacobian) in noise units at ``z`` (one batch)."""
    k = len(z)
    h = np.full(k, FD_STEP_Z)
    zp = np.minimum(z + h, ev.z_hi)
    zm = np.maximum(z - h, ev.z_lo)
    Z = np.vstack(
        [
            z,
            *(np.where(np.arange(k) == i, zp, z) for i in range(k)),
            *(np.where(np.arange(k) == i, zm, z) for i in range(k)),
        ]
    )
    pred = ev.predict(Z)
    f0 = residual_vector(ev, pred, sig, 0)
    cols = []
    for i in range(k):
        d = zp[i] - zm[i]
        cols.append(
            (residual_vector(ev, pred, sig, 1 + i) - residual_vector(ev, pred, sig, 1 + k + i)) / d
            if d > 0
            else np.zeros_like(f0)
        )
    return f0, np.column_stack(cols) if cols else np.zeros((len(f0), 0))
