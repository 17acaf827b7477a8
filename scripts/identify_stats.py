"""The README's figures on the lab's identifications, from the saved results
(fits/<trial>.identify.json).

Run from the repository root after ``etid identify --all --reduced``:
``python scripts/identify_stats.py``. Prints the signals of the likelihood, the residuals'
integrated autocorrelation times per signal and the pooled τ̄ (ranges over the trials), the
samples and effective samples per signal, the exact-vs-smooth sensitivity cosines, the
identifiable count and interval half-widths of each parameter, the optima at a Table 1 bound,
and the pooled agreement of repeated trials (Cochran's Q, as in fits/analysis/identify.md).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from etid.identify import across
from etid.identify.result import IdentifyResult

FITS = Path(__file__).resolve().parents[1] / "fits"
PAIRS = (
    ("P_offset", "t_start"),
    ("P_offset", "Psource"),
    ("P_offset", "Tau_coulomb"),
    ("P_offset", "PBA_static"),
    ("Psource", "Rsource"),
    ("Kdrag", "Tau_coulomb"),
)
"""The trade-offs the README names."""


def main() -> None:
    paths = sorted(FITS.glob("*.identify.json"))
    raw = {p.name.split(".")[0]: json.loads(p.read_text()) for p in paths}
    signals = Counter(tuple(d["signals"]) for d in raw.values())
    print(f"trials: {len(raw)}; likelihood signals: {dict(signals)}")
    taus: dict[str, list[float]] = {}
    for d in raw.values():
        for s, t in d["noise"]["tau"].items():
            taus.setdefault(s, []).append(t)
    for s, t in taus.items():
        print(f"  τ {s}: {min(t):.1f}–{max(t):.1f}")
    pooled = [d["noise"]["tau_pooled"] for d in raw.values()]
    n = [d["noise"]["n"] for d in raw.values()]
    neff = [v for d in raw.values() for v in d["noise"]["n_effective"].values()]
    print(
        f"  τ̄ {min(pooled):.1f}–{max(pooled):.1f}; samples per signal {min(n)}–{max(n)}, "
        f"effective {min(neff):.0f}–{max(neff):.0f}"
    )
    cos = {
        (k, name): c
        for k, d in raw.items()
        if (d["local"].get("smooth") or {}).get("cosine")
        for name, c in d["local"]["smooth"]["cosine"].items()
        if c is not None and np.isfinite(c)
    }
    if cos:
        c = np.array(list(cos.values()))
        neg = ", ".join(f"{n} on {k}" for (k, n), v in cos.items() if v < 0) or "none"
        print(
            f"  sensitivity cosines (exact vs smooth): median {np.median(c):.2f}, above 0.9 for "
            f"{int((c > 0.9).sum())} of {len(c)} pairs; opposite in sign: {neg}"
        )
    results = [IdentifyResult.load(p) for p in paths]
    long = across.long_table(results)
    print("identifiable (of trials) and half-width of the corrected interval, % of the value:")
    for name, g in long.groupby("parameter", sort=False):
        ok = g[g["verdict"] == "identifiable"]
        half = 50 * (ok["hi"] - ok["lo"]) / ok["value"].abs()
        width = f", ±{half.min():.1f}–{half.max():.1f} %" if len(ok) else ""
        print(f"  {name}: {len(ok)}/{len(g)}{width}")
    at_bound = Counter()
    for d in raw.values():
        for name, (lo, hi) in d["bounds"].items():
            v = d["optimum"].get(name)
            if v is not None and name in d["profiles"] and min(v - lo, hi - v) <= 1e-3 * (hi - lo):
                at_bound[name] += 1
    print(f"  optima within 0.1 % of a bound: {dict(at_bound)}")
    print("local correlations at the optimum:")
    for a, b in PAIRS:
        r = {}
        for k, d in raw.items():
            names = d["local"]["names"]
            if a in names and b in names:
                c = d["local"]["correlation"][names.index(a)][names.index(b)]
                if c is not None and np.isfinite(c):
                    r[k] = c
        print(f"  {a}–{b}: " + ", ".join(f"{k} {v:+.2f}" for k, v in r.items()))
    agreement = across.agreement_table(results)
    overall = across.overall_heterogeneity(agreement)
    print(
        f"repeated trials: Cochran's Q pooled p = {overall['p']:.3g}, I² = {overall['I2']:.2f} "
        f"({overall['tests']} tests, {overall.get('disagree', 0)} with p < 0.05)"
    )
    none = agreement[agreement["common"] == "none"] if "common" in agreement else agreement[:0]
    print(
        "  no common value: "
        + "; ".join(f"{g}: {', '.join(sorted(x['parameter']))}" for g, x in none.groupby("group"))
    )
    inside = []
    for k, d in raw.items():
        dchi2 = d["chi2_fit_ml"] - d["chi2_opt"]
        inside.append((k, dchi2, d["thresholds"]["pointwise"], d["thresholds"]["simultaneous"]))
    n_sim = sum(1 for _, dc, _, th in inside if dc <= th)
    n_pt = sum(1 for _, dc, th, _ in inside if dc <= th)
    print(
        f"the fit's values, Δχ² above the refined optimum against the corrected pointwise | "
        f"simultaneous thresholds: within {n_pt} | {n_sim} of {len(inside)}: "
        + ", ".join(f"{k} {dc:.1f} ({tp:.0f} | {ts:.0f})" for k, dc, tp, ts in inside)
    )
    for _, row in agreement.dropna(subset=["Q"]).iterrows():
        ok = long[
            (long["group"] == row["group"])
            & (long["parameter"] == row["parameter"])
            & (long["verdict"] == "identifiable")
        ]
        print(
            f"  {row['group']} {row['parameter']}: p = {row['p']:.3g}; identifiable values "
            + ", ".join(f"{v:.4g}" for v in ok["value"])
        )


if __name__ == "__main__":
    main()
