"""Tables of saved fits (``etid report fits``): etid's exact-simulator errors beside the
author's hand-tuned fits, and parameters across trials."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import pandas as pd

from etid.errors import EtidError
from etid.fitting.options import FitOptions
from etid.fitting.result import FitResult
from etid.paths import fits_dir

log = logging.getLogger(__name__)


def fit_kind(fit: FitResult) -> dict[str, object]:
    """What must agree between fits in one table: the model options, bounds and budget."""
    options = FitOptions.from_dict(fit.fit_options)
    return {
        "preset": fit.preset,
        **{f"model.{k}": v for k, v in sorted(fit.model_options.items())},
        "bounds": options.bounds,
        "budget": "fast" if options.is_quick else "full",
    }


def describe_kind(kind: dict[str, object]) -> str:
    return (
        f"{kind.get('model.compartments')}-compartment {kind.get('model.split')}, preset "
        f"{kind.get('preset')}, {kind.get('bounds')} bounds, {kind.get('budget')} budget"
    )


def _other_result(path: Path) -> bool:
    """Whether a JSON file beside the fits is another of etid's saved results (an
    identification ``<trial>.identify.json``, a diagnosis ``<trial>.diagnose.json``, ...): by
    its schema, so that reports pass over it without a warning."""
    try:
        schema = json.loads(path.read_text()).get("schema")
    except (OSError, ValueError, AttributeError):
        return False  # unreadable: FitResult.load names the problem
    return isinstance(schema, str) and schema.startswith("etid.") and schema != FitResult.SCHEMA


def load_fits(directory: Path | None = None) -> list[FitResult]:
    """The saved fits of a folder (``<trial>.json``), every file read through
    :class:`FitResult` (schema, checksum, types, domains).

    Other saved results beside them (identifications, diagnoses) are passed over; a file
    that cannot be used is skipped with a warning naming it; fits of different kinds
    (model options, bounds, budget: :func:`fit_kind`) are refused together, naming two files
    that differ, so that no table mixes them.

    Raises:
        EtidError: the folder is missing or unreadable, holds no usable fit, or mixes kinds.
    """
    d = directory or fits_dir()
    if not d.is_dir():
        raise EtidError(f"{d}: no such folder of fits (run `etid fit --all` first, or --fits-dir)")
    if not os.access(d, os.R_OK | os.X_OK):
        raise EtidError(f"{d}: cannot read the folder of fits (expected read permission)")
    files = sorted(d.glob("*.json"))
    if not files:
        raise EtidError(f"no fits in {d}: run `etid fit --all` first")
    fits: list[FitResult] = []
    kinds: dict[str, tuple[Path, dict[str, object]]] = {}
    for f in files:
        if _other_result(f):
            continue
        try:
            fit = FitResult.load(f)
            kind = fit_kind(fit)
        except EtidError as exc:
            log.warning("skipped %s", exc)
            continue
        key = json.dumps(kind, sort_keys=True, default=str)
        kinds.setdefault(key, (f, kind))
        fits.append(fit)
    if not fits:
        raise EtidError(f"no usable fits in {d} (every file was skipped: see the warnings)")
    if len(kinds) > 1:
        (fa, ka), (fb, kb) = list(kinds.values())[:2]
        diff = ", ".join(f"{k} {ka.get(k)} vs {kb.get(k)}" for k in ka if ka.get(k) != kb.get(k))
        raise EtidError(
            f"{d}: fits of different kinds in one folder: {fa.name} ({describe_kind(ka)}) and "
            f"{fb.name} differ in {diff}: expected one kind per table (keep each kind in its "
            "own folder, as `etid fit` does: fits/, fits/one/, ...)"
        )
    return fits


def fits_frame(directory: Path | None = None) -> pd.DataFrame:
    rows = []
    for r in load_fits(directory):
        e = r.rmse["exact"]
        h = r.rmse.get("hand_tuned")
        row = {
            "trial": r.trial_id,
            "model": f"{r.model_options.get('compartments')}c/{r.model_options.get('split')}",
            "P_kPa": e.pressure_kPa,
            "flow_Lmin": e.flow_Lmin,
            "L_mm": e.length_mm,
        }
        if h:
            row.update(
                {
                    "hand_P_kPa": h.pressure_kPa,
                    "hand_flow_Lmin": h.flow_Lmin,
                    "hand_L_mm": h.length_mm,
                }
            )
            row["beats_hand"] = e.beats(h)
        row["flow_gain"] = r.nuisance.get("flow_gain")
        row["at_bounds"] = ", ".join(f"{k}({v[0]})" for k, v in sorted(r.at_bounds.items()))
        row["wall_s"] = r.wall_time_s
        rows.append(row)
    return pd.DataFrame(rows)


def fits_table(directory: Path | None = None, as_markdown: bool = False) -> str:
    """The README's table of fits (4 significant figures)."""
    df = fits_frame(directory)
    if as_markdown:
        return markdown(df)
    return df.to_string(index=False, float_format=lambda v: f"{v:.4g}")


def author_param_stats(data_dir: Path | None = None) -> pd.DataFrame:
    """The author's across-trial means and spreads (``reference-fits/finalParamStats.txt``)."""
    import re

    from etid.data.layout import REFERENCE_DIR, data_layout
    from etid.model.registry import REGISTRY

    path = data_layout(data_dir).find(
        f"{REFERENCE_DIR}/finalParamStats.txt", "the author's across-trial statistics"
    )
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
    from etid.model.registry import REGISTRY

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


def may_fits(directory: Path | None = None) -> list[FitResult]:
    """Saved fits of the May 2024 eversion trials (the ones with hand-tuned sets)."""
    return [f for f in load_fits(directory) if f.trial_id.startswith("tube")]


def compartment_table(directory: Path | None = None) -> pd.DataFrame:
    """Two- vs one-compartment fits (``fits/`` and ``fits/one/``): exact RMSE per signal and
    the summed weighted cost at the two-compartment fit's noise levels."""
    d = directory or fits_dir()
    two = {f.trial_id: f for f in load_fits(d)}
    one = {f.trial_id: f for f in load_fits(d / "one")}
    rows = []
    for tid in sorted(set(two) & set(one), key=list(two).index):
        a, b = two[tid].rmse["exact"], one[tid].rmse["exact"]
        rows.append(
            {
                "trial": tid,
                "two_P_kPa": a.pressure_kPa,
                "one_P_kPa": b.pressure_kPa,
                "two_flow_Lmin": a.flow_Lmin,
                "one_flow_Lmin": b.flow_Lmin,
                "two_L_mm": a.length_mm,
                "one_L_mm": b.length_mm,
                "two_cost": two[tid].cost.exact,
                "one_cost_at_two_sigma": _cost_at(one[tid], two[tid].sigma),
                "prefers": "",
            }
        )
        r = rows[-1]
        r["prefers"] = "two" if r["two_cost"] < r["one_cost_at_two_sigma"] else "one"
    return pd.DataFrame(rows)


def _cost_at(fit: FitResult, sigma: dict[str, float]) -> float:
    """A fit's exact weighted cost evaluated with other noise levels."""
    from etid.fitting.problem import problem_from_result
    from etid.trials import load_trial

    pr = problem_from_result(fit, load_trial(fit.trial_id))
    pr.sigma = dict(sigma)
    return pr.evaluate(fit.values)[0]


def noise_table(directory: Path | None = None) -> pd.DataFrame:
    """Each fit's exact residual RMS against the data's own point-to-point noise
    (:meth:`~etid.fitting.problem.FitProblem.data_noise`), per signal: how far the fit is from
    "as good as the data allow". The lab's files are smoothed, which lowers their
    point-to-point noise; a fit at the truth of a lab-like synthetic trial is a few times above
    it (``python benchmarks/bench_noise.py``)."""
    from etid.fitting.problem import problem_from_result
    from etid.trials import load_trial

    rows = []
    for fit in load_fits(directory):
        pr = problem_from_result(fit, load_trial(fit.trial_id))
        noise = pr.in_report_units(pr.data_noise()).as_dict()
        rmse = pr.exact_scores(fit.values).as_dict()
        row: dict[str, object] = {"trial": fit.trial_id}
        for s in ("pressure_kPa", "flow_Lmin", "length_mm"):
            row[f"noise_{s}"] = noise[s]
            row[f"rmse_{s}"] = rmse[s]
        for s, short in (("pressure_kPa", "P"), ("flow_Lmin", "flow"), ("length_mm", "L")):
            row[f"{short}_x_noise"] = rmse[s] / noise[s]
        rows.append(row)
    return pd.DataFrame(rows)


def gain_report(
    directory: Path | None = None, data_dir: Path | None = None, figure: str | None = None
) -> pd.DataFrame:
    """The flow-sensor gain per trial: mass balance (independent of any fit) beside the
    fits' estimate with its standard error."""
    import numpy as np

    from etid.analysis import flowgain

    table = flowgain.gain_table(data_dir)
    fits = {f.trial_id: f for f in load_fits(directory)}
    rows = []
    for r in table.itertuples(index=False):
        f = fits.get(r.trial_id)
        g_fit = f.nuisance["flow_gain"] if f else float("nan")
        se = float("nan")
        if f is not None:
            se = _gain_stderr(f)
        rows.append(
            {
                "trial": r.trial_id,
                "campaign": r.campaign,
                "g_mass_balance": r.value,
                "g_mb_stderr": r.stderr,
                "g_mb_syst_low": r.systematic_low,
                "g_mb_syst_high": r.systematic_high,
                "g_mb_no_leak": r.g_no_leak,
                "g_fit": g_fit,
                "g_fit_stderr": se,
                "factor_mass_balance": 1.0 / r.value,
                "factor_fit": 1.0 / g_fit if np.isfinite(g_fit) else float("nan"),
            }
        )
    out = pd.DataFrame(rows)
    out.attrs["summary"] = table.attrs.get("summary", {})
    if figure:
        from etid.report.figures.gain import gain_figure

        for p in gain_figure(table, figure, data_dir=data_dir):
            log.info("wrote %s", p)
    return out


def _gain_stderr(fit: FitResult) -> float:
    """Standard error of a fit's flow gain from its covariance (exact-simulator Jacobian, with
    the residual-correlation correction; :mod:`etid.fitting.covariance`); NaN without one."""
    import math

    if not fit.covariance or not fit.covariance_names or "flow_gain" not in fit.covariance_names:
        return float("nan")
    i = fit.covariance_names.index("flow_gain")
    v = fit.covariance[i][i]
    return math.sqrt(v) if v is not None and v >= 0 else float("nan")


def gain_summary(df: pd.DataFrame) -> str:
    lines = []
    for camp, grp in df.groupby("campaign"):
        lines.append(
            f"{camp}: mass balance g = {grp['g_mass_balance'].mean():.4f} ± "
            f"{grp['g_mass_balance'].std(ddof=1):.4f} (factor "
            f"{grp['factor_mass_balance'].mean():.2f} ± "
            f"{grp['factor_mass_balance'].std(ddof=1):.2f});"
            f" fits g = {grp['g_fit'].mean():.4f} ± {grp['g_fit'].std(ddof=1):.4f} (factor "
            f"{grp['factor_fit'].mean():.2f} ± {grp['factor_fit'].std(ddof=1):.2f})"
        )
    return "\n".join(lines)


def joint_table(res, as_markdown: bool = False) -> str:
    """Per-trial exact RMSE of the joint fit beside the separate fits, and shared values."""
    rows = []
    for tid, j in res.rmse_joint.items():
        s = res.rmse_separate[tid]
        rows.append(
            {
                "trial": tid,
                "joint_P_kPa": j.pressure_kPa,
                "sep_P_kPa": s.pressure_kPa,
                "joint_flow_Lmin": j.flow_Lmin,
                "sep_flow_Lmin": s.flow_Lmin,
                "joint_L_mm": j.length_mm,
                "sep_L_mm": s.length_mm,
            }
        )
    df = pd.DataFrame(rows)
    g = pd.DataFrame([{"group": k, **v} for k, v in res.groups.items()])
    head = (
        f"parameters: joint {res.n_parameters_joint}, separate {res.n_parameters_separate}; "
        f"summed cost joint {res.cost_joint:.4g}, separate {res.cost_separate:.4g}"
    )
    if as_markdown:
        return head + "\n\n" + markdown(df) + "\n\n" + markdown(g)
    return head + "\n" + df.to_string(index=False) + "\n" + g.to_string(index=False)


def burst_table(directory: Path | None = None) -> pd.DataFrame:
    """Growth bursts per trial: in the data (reel speed, :func:`etid.initial.find_bursts`) and
    in the exact simulation of the saved fit (GROWING episodes of its mode)."""
    import numpy as np

    from etid.data.bursts import find_bursts
    from etid.simulate import simulate
    from etid.trials import load_trial

    rows = []
    for f in load_fits(directory):
        traj = simulate(
            f.parameter_set(), t_end=f.window_s[1] - f.nuisance["t_start"], options=f.options()
        )
        mode = traj["mode"].to_numpy()
        starts = int(np.sum((mode[1:] < 2) & (mode[:-1] >= 2)))
        b = find_bursts(load_trial(f.trial_id).window(f.window_s[1]).data)
        rows.append(
            {
                "trial": f.trial_id,
                "data_bursts": len(b.onsets),
                "data_complete_bursts": len(b.ends),
                "fit_bursts": starts,
            }
        )
    return pd.DataFrame(rows)
