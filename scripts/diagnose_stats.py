"""The README's figures on the lab's diagnoses, from the saved results (fits/<trial>.diagnose.json).

Run from the repository root after ``etid diagnose --all --fast``:
``python scripts/diagnose_stats.py``. Prints, over the May trials, the selected flow gain's
mean ± SD and range, the flow RMSE's shrink (fitted and held out), and per phase the median
shrink of each signal (final / baseline RMSE) on fitted | held-out samples; and the July
trials' selections.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

FITS = Path(__file__).resolve().parents[1] / "fits"


def main() -> None:
    res = {p.name.split(".")[0]: json.loads(p.read_text()) for p in FITS.glob("*.diagnose.json")}
    may = {k: v for k, v in sorted(res.items()) if k.startswith("tube")}
    gains = [
        s["parameters"]["flow_gain"]
        for d in may.values()
        for s in d["selected"]
        if s["effect"] == "flow_gain"
    ]
    print(f"May trials: {len(may)}; flow_gain selected first on {len(gains)}")
    if gains:
        g = np.array(gains)
        print(
            f"  g = {g.mean():.3f} ± {g.std(ddof=1):.3f} ({g.min():.3f}–{g.max():.3f}); "
            f"factor {np.mean(1 / g):.1f} ± {np.std(1 / g, ddof=1):.1f}"
        )
    for key, label in (("", "fitted"), ("held_out_", "held out")):
        folds = [
            d["rmse"][f"{key}baseline"]["flow"] / d["rmse"][f"{key}final"]["flow"]
            for d in may.values()
        ]
        print(f"  flow RMSE shrinks {min(folds):.0f}–{max(folds):.0f}-fold ({label})")
    for group, trials in (("May", may), ("July", {k: v for k, v in res.items() if "jul" in k})):
        table: dict[tuple[str, str, str], list[float]] = defaultdict(list)
        for d in trials.values():
            for row in d["phases"]:
                if np.isfinite(row["shrink"]):
                    table[(row["signal"], row["phase"], row["samples"])].append(row["shrink"])
        print(f"{group}: median shrink per phase (fitted | held out)")
        for sig in ("pressure", "flow", "length"):
            parts = []
            for ph in sorted({p for s, p, _ in table if s == sig}):
                f = table.get((sig, ph, "fitted"), [])
                h = table.get((sig, ph, "held out"), [])
                fs = f"{np.median(f):.2f}" if f else "–"
                hs = f"{np.median(h):.2f}" if h else "–"
                parts.append(f"{ph} {fs} | {hs}")
            print(f"  {sig}: " + "; ".join(parts))
    for k, d in sorted(res.items()):
        if "jul" in k:
            sel = ", ".join(f"{s['effect']} {s['parameters']}" for s in d["selected"])
            print(f"{k}: {d['verdict']}: {sel}")


if __name__ == "__main__":
    main()
