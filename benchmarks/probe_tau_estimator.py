"""Probe: is the identification's correlation correction right on noise whose correlation is
known?

    python benchmarks/probe_tau_estimator.py [--n 300] [--seed 1] [--save]

Draws ``--n`` series of the synthetic trials' sensor noise (:func:`etid.synthetic.
correlated_noise`: AR(1) of correlation time 50 ms on a 20 ms sample grid, smoothed over 3
samples; 300 samples, a 6 s trial) and compares the integrated autocorrelation time the
identification estimates from them (:func:`etid.identify.noise.autocorrelation_time`, Sokal's
window c = 5) with the process's true one (Σ of its autocorrelation function, computed from
the AR(1) and moving-average weights). Beside it, an autoregressive spectral estimate
(Yule–Walker AR(p), order by AIC up to 10 or 20, statsmodels): τ = S(0)/var. The pure noise
is the most favourable case: at a fit's optimum the residuals have lost what the fit
absorbed. Prints a table; with ``--save`` writes ``results/noise_tau.txt``.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np
from _report import environment, publish

from etid.identify.noise import autocorrelation_time
from etid.synthetic import NoiseSpec, correlated_noise

RESULTS = Path(__file__).resolve().parent / "results" / "noise_tau.txt"
STEP_S = 0.02
N_SAMPLES = 300


def true_tau(corr_time_s: float, smooth: int, step_s: float = STEP_S) -> float:
    """Integrated autocorrelation time of AR(1) (φ = exp(−step/corr_time)) smoothed by a
    centred moving average of ``smooth`` samples."""
    phi = np.exp(-step_s / corr_time_s)
    k = np.arange(-400, 401)
    acf = phi ** np.abs(k)
    w = np.ones(smooth) / smooth
    acf_s = np.convolve(acf, np.convolve(w, w), mode="same")
    return float(acf_s.sum() / acf_s[400])


def ar_spectral_tau(x: np.ndarray, max_order: int = 20) -> float:
    """τ = S(0)/var from a Yule–Walker AR(p) fit, p by AIC (statsmodels)."""
    from statsmodels.regression.linear_model import yule_walker
    from statsmodels.tsa.ar_model import ar_select_order

    x = np.asarray(x, float) - np.mean(x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lags = ar_select_order(x, maxlag=max_order, ic="aic", trend="n").ar_lags or []
        p = max(lags) if lags else 0
        if p == 0:
            return 1.0
        rho, sigma = yule_walker(x, order=p, method="mle")
    return float(sigma**2 / (1.0 - rho.sum()) ** 2 / x.var())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--save", action="store_true")
    args = ap.parse_args(argv)
    spec = NoiseSpec()
    rng = np.random.default_rng(args.seed)
    t = np.arange(1, N_SAMPLES + 1) * STEP_S
    series = [
        correlated_noise(t, 1.0, spec.corr_time_s, spec.smooth_samples, rng) for _ in range(args.n)
    ]
    truth = true_tau(spec.corr_time_s, spec.smooth_samples)
    lines = [
        "# identify: the correlation correction on noise of known correlation",
        "",
        f"Command: `python benchmarks/probe_tau_estimator.py --n {args.n} --seed {args.seed}"
        + (" --save`" if args.save else "`"),
        "",
        f"{args.n} series of {N_SAMPLES} samples ({STEP_S * 1e3:g} ms apart) of the synthetic "
        f"trials' noise: AR(1) of correlation time {spec.corr_time_s * 1e3:g} ms smoothed over "
        f"{spec.smooth_samples} samples; its true integrated autocorrelation time τ = "
        f"{truth:.2f}.",
        "",
        "| estimator | median τ | mean τ | 10th–90th percentile | median ÷ true |",
        "| --- | ---: | ---: | --- | ---: |",
    ]
    for label, f in (
        ("the identification's (Sokal window, c = 5)", autocorrelation_time),
        ("AR(p) spectral, p ≤ 10 by AIC (statsmodels)", lambda x: ar_spectral_tau(x, 10)),
        ("AR(p) spectral, p ≤ 20 by AIC (statsmodels)", lambda x: ar_spectral_tau(x, 20)),
    ):
        tau = np.array([f(x) for x in series])
        lo, hi = np.percentile(tau, [10, 90])
        lines.append(
            f"| {label} | {np.median(tau):.2f} | {tau.mean():.2f} | {lo:.2f}–{hi:.2f} | "
            f"{np.median(tau) / truth:.2f} |"
        )
    lines += ["", environment({})]
    publish(lines, RESULTS, save=args.save)


if __name__ == "__main__":
    main()
