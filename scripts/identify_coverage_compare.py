"""The README's figures comparing the identification benchmark before and after the
profile-step fix, from the committed rows.

Run from the repository root: ``python scripts/identify_coverage_compare.py``. Reads
``benchmarks/results/identify_before_minstep_rows.csv`` (code of fa7b587) and
``benchmarks/results/identify_coverage.csv`` (today's), the 6 s trials, and prints per
parameter: how far the estimate lay from the truth in half-widths of its corrected interval
before (mean and maximum over identifiable pairs), the median interval width in % of the
truth before and now, coverage now; and the trials whose truth lies inside the corrected
simultaneous region.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
SETTING = "6 s"


def rows(name: str) -> pd.DataFrame:
    d = pd.read_csv(RESULTS / name)
    d = d[d["setting"] == SETTING].copy()
    d["width_pct"] = (d["hi"] - d["lo"]) / d["truth"].abs() * 100
    d["off_half_widths"] = ((d["truth"] - d["value"]) / ((d["hi"] - d["lo"]) / 2)).abs()
    return d


def main() -> None:
    before, now = rows("identify_before_minstep_rows.csv"), rows("identify_coverage.csv")
    ident_before = before[before["verdict"] == "identifiable"]
    ident_now = now[now["verdict"] == "identifiable"]
    table = pd.DataFrame(
        {
            "off_before_mean": ident_before.groupby("parameter")["off_half_widths"].mean(),
            "off_before_max": ident_before.groupby("parameter")["off_half_widths"].max(),
            "width_pct_before": before.groupby("parameter")["width_pct"].median(),
            "width_pct_now": now.groupby("parameter")["width_pct"].median(),
            "covered_now": ident_now.groupby("parameter")["covered"].sum(),
            "identifiable_now": ident_now.groupby("parameter")["covered"].size(),
        }
    )
    print(table.round(3).to_string())
    for label, d in (("before", before), ("now", now)):
        t = d.groupby("trial").first()
        inside = int((t["delta_chi2_truth"] <= t["simultaneous"]).sum())
        ident = d[d["verdict"] == "identifiable"]
        print(
            f"{label}: covered {int(ident['covered'].sum())} of {len(ident)} "
            f"({ident['covered'].mean():.1%}); truth inside the corrected simultaneous region "
            f"on {inside} of {len(t)} trials"
        )


if __name__ == "__main__":
    main()
