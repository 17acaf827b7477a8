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


def author_param_stats(data_dir: Path | None = None) -> pd.DataFrame:
    """The author's across-trial means and spreads (``reference-fits/finalParamStats.txt``)."""
    import re

    from etid import paths
    from etid.params import REGISTRY

    path = paths.data_dir(data_dir) / "reference-fits" / "finalParamStats.txt"
    rows = []
    pat = re.compile(r"^(.+?)\s*:\s*([-+0-9.Ee]+)\s*\+/-\s*([-+0-9.Ee]+)\s*\(([0-9.]+)%")
    for line in path.read_text().splitlines():
        m = pat.match(line.strip())
        if not m:
            continue
        name = REGISTRY.canonical(m.group(1).strip())
        if name is None:
            continue
        rows.append(
            {
                "parameter": name,
                "author_mean": float(m.group(2)),
                "author_sd": float(m.group(3)),
                "author_cv_pct": float(m.group(4)),
            }
        )
    return pd.DataFrame(rows)


def parameter_table(fits: list[FitResult], data_dir: Path | None = None) -> pd.DataFrame:
    """Each free parameter across the fitted trials (mean, sd, CV) beside the author's."""
    from etid.params import REGISTRY

    names = sorted({n for f in fits for n in f.free}, key=list(REGISTRY).index)
    rows = []
    for n in names:
        v = pd.Series([f.parameters[n] for f in fits if n in f.free], dtype=float)
        at = sum(1 for f in fits if n in f.at_bounds)
        rows.append(
            {
                "parameter": n,
                "unit": REGISTRY[n].unit,
                "n": len(v),
                "mean": v.mean(),
                "sd": v.std(ddof=1),
                "cv_pct": 100 * v.std(ddof=1) / abs(v.mean()),
                "at_bound": at,
            }
        )
    df = pd.DataFrame(rows)
    try:
        df = df.merge(author_param_stats(data_dir), on="parameter", how="left")
    except (OSError, EtidError):
        pass
    return df


def markdown(df: pd.DataFrame, floatfmt: str = "{:.4g}") -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        cells = []
        for v in row:
            if isinstance(v, float):
                cells.append("" if pd.isna(v) else floatfmt.format(v))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
