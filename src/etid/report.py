"""Tables of saved fits (``etid report fits``): etid's exact-simulator errors beside the
author's hand-tuned fits, and parameters across trials."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from etid.errors import EtidError
from etid.paths import fits_dir
from etid.results import FitResult


def load_fits(directory: Path | None = None) -> list[FitResult]:
    d = directory or fits_dir()
    files = sorted(d.glob("*.json"))
    if not files:
        raise EtidError(f"no fits in {d}: run `etid fit --all` first")
    return [FitResult.load(f) for f in files]


def fits_frame(directory: Path | None = None) -> pd.DataFrame:
    rows = []
    for r in load_fits(directory):
        e = r.rmse["exact"]
        h = r.rmse.get("hand_tuned")
        row = {
            "trial": r.trial_id,
            "model": f"{r.model_options.get('compartments')}c/{r.model_options.get('split')}",
            "P_kPa": e["pressure_kPa"],
            "flow_Lmin": e["flow_Lmin"],
            "L_mm": e["length_mm"],
        }
        if h:
            row.update(
                {
                    "hand_P_kPa": h["pressure_kPa"],
                    "hand_flow_Lmin": h["flow_Lmin"],
                    "hand_L_mm": h["length_mm"],
                }
            )
            row["beats_hand"] = (
                e["pressure_kPa"] < h["pressure_kPa"]
                and e["flow_Lmin"] < h["flow_Lmin"]
                and e["length_mm"] < h["length_mm"]
            )
        row["flow_gain"] = r.nuisance.get("flow_gain")
        row["at_bounds"] = ", ".join(f"{k}({v[0]})" for k, v in sorted(r.at_bounds.items()))
        row["wall_s"] = r.wall_time_s
        rows.append(row)
    return pd.DataFrame(rows)


def fits_table(directory: Path | None = None, markdown: bool = False) -> str:
    """The README's table of fits."""
    df = fits_frame(directory)
    fmt = {
        "P_kPa": "{:.2f}",
        "flow_Lmin": "{:.2f}",
        "L_mm": "{:.1f}",
        "hand_P_kPa": "{:.2f}",
        "hand_flow_Lmin": "{:.2f}",
        "hand_L_mm": "{:.1f}",
        "flow_gain": "{:.4f}",
        "wall_s": "{:.0f}",
    }
    out = df.copy()
    for c, f in fmt.items():
        if c in out:
            out[c] = out[c].map(lambda v, f=f: "" if pd.isna(v) else f.format(v))
    if markdown:
        cols = list(out.columns)
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += [
            "| " + " | ".join(str(v) for v in row) + " |" for row in out.itertuples(index=False)
        ]
        return "\n".join(lines)
    return out.to_string(index=False)
