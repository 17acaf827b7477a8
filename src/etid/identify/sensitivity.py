"""Global sensitivity: which parameter drives which behaviour (seed goals 2 and 4).

SALib's Sobol' (Saltelli sampling, first-order S1 and total-order ST indices) or Morris
(μ*, σ) over the free parameters' Table 1 ranges, on the exact simulator at a 1 ms step
(:func:`etid.model.exact.run_batch`, every sample in one parallel call), 8 s from rest. The
stop threshold enters as the hysteresis gap PBA − PHalt ∈ [0.3, 15] kPa (so that the stop
threshold stays below the break-away one and inside its Table 1 range, :data:`GAP_RANGE_PA`);
the other parameters are those of the reference fit (its rig's known values).

The four characteristics of the seed (§1.2), each a scalar of a simulated trajectory:

- ``bursts``: complete growth bursts in 8 s — runs of L̇ > 20 mm/s lasting ≥ 80 ms that end
  (:func:`etid.data.find_bursts`, the same definition as for the data);
- ``burst_size_mm``: median length gained per complete burst [mm] (0 without bursts);
- ``p_oscillation_kPa``: RMS of the housing pressure about its 0.5 s centred moving average,
  from the first burst's onset on [kPa] (0 when the tip never moves);
- ``diagonality``: −r, the negated correlation of pressure and source flow after the flow's
  peak (1: the whole trajectory on one falling straight line, the seed's "diagonal");
- ``loop_depth_kPa``: how far the trajectory dips below that straight line (least squares
  P = a + b·f after the flow peak): the largest (line − P) [kPa], the seed's "loops to lower
  pressures".

And each signal's fit error on a reference trial (its saved fit's offsets, gain and start
time, offsets and gain re-profiled per sample in closed form): ``err_pressure`` …, the RMS
residual in units of the fit's noise level.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from etid._io import code_version
from etid.constants import L_DOT_REEL, L_REEL, P_GAUGE, T
from etid.data import find_bursts
from etid.fitting.problem import problem_from_result
from etid.fitting.result import FitResult, SavedResult
from etid.model import exact
from etid.model.registry import MODEL_INDEX

DT_S = 1e-3
DURATION_S = 8.0
RECORD_EVERY = 10
"""Trajectory samples every 10 ms for the characteristics."""
GAP_RANGE_PA = (300.0, 15000.0)
"""Hysteresis gap PBA − PHalt [Pa]: the fits' gaps are 0.5–13 kPa; Table 1 allows up to
57 kPa, but a gap above ~15 kPa never stops a growing tip (a single run-out), which would
only make the burst outputs a rare event."""
BEHAVIOURS = ("bursts", "burst_size_mm", "p_oscillation_kPa", "diagonality", "loop_depth_kPa")
LABELS = {
    "bursts": "bursts (count)",
    "burst_size_mm": "burst size",
    "p_oscillation_kPa": "pressure oscillation",
    "diagonality": "diagonal P–flow",
    "loop_depth_kPa": "downward loops",
    "err_pressure": "fit error: pressure",
    "err_flow": "fit error: flow",
    "err_length": "fit error: length",
    "err_speed": "fit error: speed",
}


def _moving_average(y: np.ndarray, n: int) -> np.ndarray:
    k = np.ones(n) / n
    pad = np.pad(y, (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(pad, k, mode="valid")


def characteristics(rows: np.ndarray, t: np.ndarray, P_atm: float) -> dict[str, float]:
    """The seed's four characteristics of one trajectory (rows at times ``t``, model time)."""
    out = exact.outputs(rows)
    P = out["P_sensor"] - P_atm
    f = out["f_source"]
    L, v = out["L"], out["L_dot"]
    if not (np.isfinite(P).all() and np.isfinite(L).all()):
        return dict.fromkeys(BEHAVIOURS, np.nan)
    data = pd.DataFrame({T: t, P_GAUGE: P, L_REEL: L, L_DOT_REEL: v})
    b = find_bursts(data)
    n_done = len(b.ends)
    size = float(np.median(b.L_end - b.L_onset[:n_done]) * 1e3) if n_done else 0.0
    if len(b.onsets):
        i0 = int(np.searchsorted(t, b.onsets[0]))
        w = max(3, round(0.5 / (t[1] - t[0])))
        osc = float(np.sqrt(np.mean((P[i0:] - _moving_average(P, w)[i0:]) ** 2)) / 1e3)
    else:
        osc = 0.0
    k = int(np.argmax(f))
    ff, pp = f[k:], P[k:]
    if len(ff) > 3 and np.std(ff) > 0 and np.std(pp) > 0:
        r = float(np.corrcoef(ff, pp)[0, 1])
        slope, icpt = np.polyfit(ff, pp, 1)
        depth = float(np.max(icpt + slope * ff - pp) / 1e3)
    else:
        r, depth = 0.0, 0.0
    return {
        "bursts": float(n_done),
        "burst_size_mm": size,
        "p_oscillation_kPa": osc,
        "diagonality": -r,
        "loop_depth_kPa": max(depth, 0.0),
    }


@dataclass
class SensitivityResult(SavedResult):
    """A global sensitivity analysis (see the module docstring): ``indices[output][param]``
    holds S1, S1_conf, ST, ST_conf (Sobol') or mu_star, mu_star_conf, sigma (Morris);
    ``output_mean``/``output_sd`` over the samples; ``failed`` samples not finite."""

    SCHEMA: ClassVar[str] = "etid.sensitivity"
    SCHEMA_VERSION: ClassVar[int] = 1
    WHAT: ClassVar[str] = "etid sensitivity analysis"

    method: str
    n_base: int
    n_runs: int
    reference_trial: str
    parameters: list[str]
    ranges: dict[str, list[float]]
    outputs: list[str]
    indices: dict[str, dict[str, dict[str, float]]]
    output_mean: dict[str, float]
    output_sd: dict[str, float]
    failed: int
    wall_time_s: float
    dt_s: float = DT_S
    definitions: dict[str, str] = field(default_factory=dict)
    version: dict[str, Any] = field(default_factory=dict)
    created: str = ""

    @property
    def index_label(self) -> str:
        return "total-order Sobol' index ST" if self.method == "sobol" else "Morris μ* / max μ*"

    def describe(self) -> str:
        return (
            f"{'Sobol′' if self.method == 'sobol' else 'Morris'}, {self.n_runs} runs of the "
            f"exact simulator at {self.dt_s * 1e3:g} ms, Table 1 ranges"
        )

    def index_table(self) -> pd.DataFrame:
        """Parameters × outputs: ST (Sobol') or μ* normalised by each output's largest."""
        key = "ST" if self.method == "sobol" else "mu_star"
        df = pd.DataFrame(
            {o: {p: self.indices[o][p][key] for p in self.parameters} for o in self.outputs}
        )
        if self.method != "sobol":
            df = df / df.max(axis=0).replace(0.0, np.nan)
        return df.loc[self.parameters, self.outputs]

    def table_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "index": self.index_label,
            "table": {o: self.index_table()[o].to_dict() for o in self.outputs},
        }


def _problem_spec(fit: FitResult) -> tuple[list[str], dict[str, tuple[float, float]]]:
    """The sampled names (PHalt_dyn replaced by the hysteresis gap) and their ranges."""
    names, ranges = [], {}
    for n in fit.free:
        if n == "PHalt_dyn":
            names.append("threshold_gap")
            ranges["threshold_gap"] = GAP_RANGE_PA
        else:
            names.append(n)
            ranges[n] = tuple(fit.bounds[n])
    return names, ranges


def run(
    fit: FitResult,
    trial: Any,
    n: int = 512,
    method: str = "sobol",
    seed: int = 20240523,
    progress: Callable[[str], None] | None = None,
) -> SensitivityResult:
    """The analysis around a saved fit's model (its rig values, model options, offsets) on
    Table 1 ranges; fit errors against that fit's trial."""
    from SALib.analyze import morris as morris_analyze
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import morris as morris_sample
    from SALib.sample import sobol as sobol_sample

    say = progress or (lambda _m: None)
    t0 = time.perf_counter()
    names, ranges = _problem_spec(fit)
    spec = {"num_vars": len(names), "names": names, "bounds": [list(ranges[k]) for k in names]}
    if method == "sobol":
        X = sobol_sample.sample(spec, n, calc_second_order=False, seed=seed)
    elif method == "morris":
        X = morris_sample.sample(spec, n, num_levels=4, seed=seed)
    else:
        raise ValueError(f"method {method!r}: expected sobol or morris")
    problem = problem_from_result(fit, trial)
    problem.options = replace(problem.options, dt_exact_s=DT_S)
    base = problem.model_vector(fit.values)
    P = np.repeat(base[None, :], len(X), axis=0)
    for j, nm in enumerate(names):
        if nm == "threshold_gap":
            continue
        P[:, MODEL_INDEX[nm]] = X[:, j]
    if "threshold_gap" in names:
        gap = X[:, names.index("threshold_gap")]
        P[:, MODEL_INDEX["PHalt_dyn"]] = P[:, MODEL_INDEX["PBA_static"]] - gap
    opts = fit.options()
    n_steps = round(DURATION_S / DT_S) + 2
    rec = np.arange(0, n_steps - 1, RECORD_EVERY, dtype=np.int64)
    t_model = rec * DT_S
    say(f"sensitivity: {len(X)} runs of the exact simulator ({method}, {DT_S * 1e3:g} ms step)")
    rows = exact.run_batch(P, opts, DT_S, n_steps, rec)
    P_atm = float(base[MODEL_INDEX["Patm"]])
    feats = [characteristics(rows[i], t_model, P_atm) for i in range(len(X))]
    # fit errors on the reference trial's grid
    t_start = fit.nuisance.get("t_start", 0.0)
    rows_fit = problem.exact_rows_batch(P, t_start)
    errs = []
    for i in range(len(X)):
        nu = problem.profile_nuisance(rows_fit[i], P_atm, t_start, fit.nuisance)
        pred = problem.predictions(rows_fit[i], P_atm, nu)
        errs.append(
            {
                f"err_{s}": float(
                    np.sqrt(np.mean(((pred[s] - problem.y[s]) / problem.sigma[s]) ** 2))
                )
                for s in problem.fitted_signals()
            }
        )
    Y = pd.DataFrame([{**a, **b} for a, b in zip(feats, errs, strict=True)])
    failed = int((~np.isfinite(Y.to_numpy(float))).any(axis=1).sum())
    Y = Y.fillna(Y.median())
    indices: dict[str, dict[str, dict[str, float]]] = {}
    for col in Y.columns:
        y = Y[col].to_numpy(float)
        if np.ptp(y) == 0.0:
            indices[col] = {
                p: (
                    {"S1": 0.0, "S1_conf": 0.0, "ST": 0.0, "ST_conf": 0.0}
                    if method == "sobol"
                    else {"mu_star": 0.0, "mu_star_conf": 0.0, "sigma": 0.0}
                )
                for p in names
            }
            continue
        if method == "sobol":
            with warnings.catch_warnings():  # constant blocks are expected (e.g. no bursts)
                warnings.simplefilter("ignore", UserWarning)
                Si = sobol_analyze.analyze(spec, y, calc_second_order=False, seed=seed)
            keys = ("S1", "S1_conf", "ST", "ST_conf")
        else:
            Si = morris_analyze.analyze(spec, X, y, num_levels=4, seed=seed)
            keys = ("mu_star", "mu_star_conf", "sigma")
        indices[col] = {
            p: {k: float(np.asarray(Si[k])[j]) for k in keys} for j, p in enumerate(names)
        }
    return SensitivityResult(
        method=method,
        n_base=int(n),
        n_runs=len(X),
        reference_trial=fit.trial_id,
        parameters=names,
        ranges={k: [float(v) for v in ranges[k]] for k in names},
        outputs=list(Y.columns),
        indices=indices,
        output_mean={c: float(Y[c].mean()) for c in Y.columns},
        output_sd={c: float(Y[c].std()) for c in Y.columns},
        failed=failed,
        wall_time_s=time.perf_counter() - t0,
        definitions={k: LABELS[k] for k in Y.columns if k in LABELS},
        version=code_version(),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )


def markdown(res: SensitivityResult) -> str:
    """The index table (parameters × outputs) and each output's spread over the samples."""
    df = res.index_table()
    cols = list(df.columns)
    lines = [
        f"Global sensitivity ({res.describe()}; {res.index_label}; reference trial "
        f"{res.reference_trial}; {res.failed} non-finite runs):",
        "",
        "| parameter | " + " | ".join(LABELS.get(c, c) for c in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for p in df.index:
        lines.append(f"| {p} | " + " | ".join(f"{df.loc[p, c]:.2f}" for c in cols) + " |")
    lines.append(
        "| (mean ± sd over samples) | "
        + " | ".join(f"{res.output_mean[c]:.3g} ± {res.output_sd[c]:.2g}" for c in cols)
        + " |"
    )
    return "\n".join(lines)
