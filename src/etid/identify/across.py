"""Across trials: verdicts and intervals per parameter × trial, and whether repeated trials of
the same tube agree within their intervals.

Agreement is Cochran's Q of meta-analysis, per tube and parameter, over the trials where the
parameter is identifiable: with each trial's value x_i and a standard error s_i read off its
corrected 95 % interval (half-width on the side facing the weighted mean, ÷ 1.96),
Q = Σ (x_i − x̄)²/s_i² with x̄ the inverse-variance weighted mean; under "one value per tube,
the intervals honest" Q ~ χ²_{n−1}. Reported: Q, its p-value, and I² = max(0, (Q − (n − 1))/Q),
the fraction of the between-trial spread the intervals do not explain — the number for
"parameters vary between trials more than the model allows" (I² = 0: agree; → 1: they vary
far more than their intervals).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from etid.identify.profile import IDENTIFIABLE, PRACTICAL, STRUCTURAL
from etid.identify.result import IdentifyResult

SHORT = {IDENTIFIABLE: "id", PRACTICAL: "open", STRUCTURAL: "flat"}
Z95 = float(stats.norm.ppf(0.975))


def _trial_group(trial_id: str) -> str:
    """The tube a trial belongs to (``tube1``, ``jul23``…), from the manifest when known."""
    try:
        from etid.data import load_manifest

        info = load_manifest().get(trial_id)
    except Exception:
        info = None
    if info is not None and info.tube is not None:
        return f"{info.campaign}/tube{info.tube}"
    return trial_id.split("_")[0]


def _fmt(v: float | None) -> str:
    return "·" if v is None or not np.isfinite(v) else f"{v:.4g}"


def verdict_table(results: Sequence[IdentifyResult]) -> pd.DataFrame:
    """Parameter × trial: ``verdict [lo, hi]`` (corrected pointwise 95 %; · an open end; J a
    jagged profile; M the lowest χ² known lies outside the interval: another basin), and a
    count of identifiable trials per parameter."""
    names: list[str] = []
    for r in results:
        names += [n for n in r.profiles if n not in names]
    rows = []
    for n in names:
        row: dict[str, object] = {"parameter": n}
        k = 0
        for r in results:
            rec = r.profiles.get(n)
            if rec is None:
                row[r.trial_id] = ""
                continue
            lo, hi = rec.ci.get("pointwise", [None, None])
            jag = (" J" if rec.jagged else "") + (" M" if rec.missed_best else "")
            row[r.trial_id] = f"{SHORT.get(rec.verdict, rec.verdict)} [{_fmt(lo)}, {_fmt(hi)}]{jag}"
            k += rec.verdict == IDENTIFIABLE
        row["identifiable_in"] = f"{k}/{sum(n in r.profiles for r in results)}"
        rows.append(row)
    return pd.DataFrame(rows)


def long_table(results: Sequence[IdentifyResult]) -> pd.DataFrame:
    """One row per trial and parameter: value, intervals (corrected and naive), verdict."""
    rows = []
    for r in results:
        for row in r.parameters():
            lo, hi = row["ci95"]
            nlo, nhi = row["ci95_naive"]
            rows.append(
                {
                    "trial": r.trial_id,
                    "group": _trial_group(r.trial_id),
                    "parameter": row["name"],
                    "value": row["value"],
                    "lo": np.nan if lo is None else lo,
                    "hi": np.nan if hi is None else hi,
                    "naive_lo": np.nan if nlo is None else nlo,
                    "naive_hi": np.nan if nhi is None else nhi,
                    "verdict": row["verdict"],
                    "jagged": row["jagged"],
                    "tau": r.noise.get("tau_pooled", np.nan),
                    "b_lo": row["bounds"][0],
                    "b_hi": row["bounds"][1],
                }
            )
    return pd.DataFrame(rows)


def cochran(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict[str, float]:
    """Cochran's Q, its p-value and I² for values with asymmetric 95 % intervals."""
    x = np.asarray(values, float)
    s = np.maximum((hi - lo) / (2 * Z95), 1e-300)
    for _ in range(3):  # the side facing the weighted mean
        w = 1.0 / s**2
        mean = float(np.sum(w * x) / np.sum(w))
        s = np.where(x > mean, x - lo, hi - x) / Z95
        s = np.maximum(s, 1e-300)
    w = 1.0 / s**2
    mean = float(np.sum(w * x) / np.sum(w))
    q = float(np.sum(w * (x - mean) ** 2))
    df = len(x) - 1
    p = float(stats.chi2.sf(q, df)) if df > 0 else float("nan")
    i2 = max(0.0, (q - df) / q) if q > 0 else 0.0
    return {"n": len(x), "mean": mean, "Q": q, "df": df, "p": p, "I2": i2}


def agreement_table(results: Sequence[IdentifyResult]) -> pd.DataFrame:
    """Per tube and parameter: the values, ``common`` — the intersection of every trial's
    corrected interval (an open end at its bound; "none": no one value fits all the tube's
    trials) — and, with ≥ 2 identifiable trials, Cochran's Q, p, I² (the module docstring)."""
    df = long_table(results)
    rows = []
    if df.empty:
        return pd.DataFrame(rows)
    for (group, name), g in df.groupby(["group", "parameter"], sort=True):
        ok = g[(g["verdict"] == IDENTIFIABLE) & g["lo"].notna() & g["hi"].notna()]
        b0, b1 = g["b_lo"].min(), g["b_hi"].max()
        lo_all = g["lo"].fillna(b0).max()
        hi_all = g["hi"].fillna(b1).min()
        row = {
            "group": group,
            "parameter": name,
            "trials": len(g),
            "identifiable": len(ok),
            "values": ", ".join(f"{v:.4g}" for v in g["value"]),
            "common": f"[{lo_all:.4g}, {hi_all:.4g}]" if lo_all <= hi_all else "none",
        }
        if len(ok) >= 2:
            c = cochran(ok["value"].to_numpy(), ok["lo"].to_numpy(), ok["hi"].to_numpy())
            row.update(Q=c["Q"], df=c["df"], p=c["p"], I2=c["I2"], agree=c["p"] >= 0.05)
        rows.append(row)
    return pd.DataFrame(rows)


def overall_heterogeneity(agreement: pd.DataFrame) -> dict[str, float]:
    """Pooled over every tested (tube, parameter): ΣQ, Σdf, p and I² — one number for
    "the parameters vary between trials more than the model allows"."""
    if agreement.empty or "Q" not in agreement:
        return {"Q": float("nan"), "df": 0, "p": float("nan"), "I2": float("nan"), "tests": 0}
    a = agreement.dropna(subset=["Q"])
    q, df = float(a["Q"].sum()), int(a["df"].sum())
    p = float(stats.chi2.sf(q, df)) if df > 0 else float("nan")
    return {
        "Q": q,
        "df": df,
        "p": p,
        "I2": max(0.0, (q - df) / q) if q > 0 else 0.0,
        "tests": len(a),
        "disagree": int((a["p"] < 0.05).sum()),
    }


def markdown(df: pd.DataFrame) -> str:
    """A DataFrame as a GitHub Markdown table."""
    if df.empty:
        return "(empty)"
    cols = list(df.columns)

    def cell(v: object) -> str:
        if isinstance(v, float):
            return "" if not np.isfinite(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)
