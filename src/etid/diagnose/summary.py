"""A table of saved diagnoses (``etid diagnose --summary``): per trial the verdict, the
selected effects with their magnitudes and intervals, and the RMSE per signal before and
after on fitted and held-out samples."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from etid.diagnose.result import DiagnoseResult
from etid.errors import EtidError

SIGNAL_UNITS = {"pressure": "kPa", "flow": "Lmin", "length": "mm"}


def load_all(folder: Path) -> list[DiagnoseResult]:
    out = []
    for p in sorted(folder.glob("*.diagnose.json")):
        try:
            out.append(DiagnoseResult.load(p))
        except EtidError:
            continue
    return out


def _fmt_selected(res: DiagnoseResult) -> str:
    parts = []
    for s in res.selected:
        vals = ", ".join(
            f"{k} {v:.3g} [{res_iv[0]:.3g}, {res_iv[1]:.3g}]"
            for k, v in s["parameters"].items()
            for res_iv in [s["interval"].get(k, [float("nan"), float("nan")])]
        )
        parts.append(f"{s['effect']}" + (f" ({vals})" if vals else ""))
    return "; ".join(parts) or "—"


def summary_table(folder: Path) -> pd.DataFrame:
    rows = []
    for r in load_all(folder):
        row = {"trial": r.trial_id, "verdict": r.verdict, "selected": _fmt_selected(r)}
        for s, u in SIGNAL_UNITS.items():
            row[f"{s}_{u}"] = (
                f"{r.rmse['baseline'][s]:.3g}→{r.rmse['final'][s]:.3g}"
                f" (held out {r.rmse['held_out_baseline'][s]:.3g}→"
                f"{r.rmse['held_out_final'][s]:.3g})"
            )
        row["located"] = r.located_words if r.located else ""
        row["wall_s"] = round(r.wall_time_s)
        rows.append(row)
    return pd.DataFrame(rows)


def markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(str(v).replace("|", "/") for v in row) + " |")
    return "\n".join(lines)
