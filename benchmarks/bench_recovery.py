"""Recovery benchmark: does ``etid fit`` reach the optimum on synthetic trials it was not
tuned to?

Draws N trials at random across the parameter space (one and two compartments, both splits,
lo and hi brake torque, 2–10 bursts, short and long, lab-like noise, a random length offset,
pressure offset, flow gain and start time), writes each as the lab's CSV + rig TOML + truth
JSON (:mod:`etid.synthetic`) to ``benchmarks/out/recovery/``, fits each through the CLI
(``etid fit --data F.csv --rig F.toml --model one|two --split ... --bounds ...``, in-process via
``etid.cli.main``), and records per trial the fit's and the truth's exact-simulator RMSE per
signal, their ratio, every parameter's relative error, the wall time and the fit's own
optimum verdict. Summary: the fraction of trials within 1.2× and 2× of the truth's RMSE on
every signal.

    python benchmarks/bench_recovery.py --n 30 --bounds wide --jobs 1
    python benchmarks/bench_recovery.py --n 30 --bounds table

Writes ``benchmarks/results/recovery_<bounds>.md`` and ``.csv``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from etid.fitting.options import DEFAULT_FREE

if TYPE_CHECKING:
    from etid.fitting.problem import FitProblem
    from etid.fitting.result import FitResult

HERE = Path(__file__).resolve().parent
OUT = HERE / "out" / "recovery"
RESULTS = HERE / "results"
SIGNALS = ("pressure_kPa", "flow_Lmin", "length_mm")
DRAWN = DEFAULT_FREE
"""The parameters drawn at random: the fit's free ones."""
TORQUE = {"lo": (0.5e-3, 4e-3), "hi": (6e-3, 20e-3)}
"""Brake torque ranges [N·m] of the 'lo' and 'hi' friction draws (inside the prior range)."""


def draw_range(name: str, bounds: str) -> tuple[float, float]:
    """Range a truth value is drawn from: Table 1's (``table``), or Table 1's widened by a
    quarter of its span on each side within the wide bounds (``wide``)."""
    from etid.model.registry import REGISTRY

    p = REGISTRY[name]
    lo, hi = p.bounds_for("table")
    if bounds == "wide":
        wlo, whi = p.bounds_for("wide")
        span = hi - lo
        lo, hi = max(wlo, lo - 0.25 * span), min(whi, hi + 0.25 * span)
    return lo, hi


def draw_trial(rng: np.random.Generator, bounds: str, index: int):
    """One random truth that shows 2–10 growth bursts within its duration."""
    from etid.constants import SPLIT_HOUSING, SPLIT_SUPPLY_LINE
    from etid.model import exact
    from etid.model.options import preset
    from etid.parameter_sets import parameter_set
    from etid.synthetic import NoiseSpec, SyntheticSpec

    base = parameter_set("demo")
    for _attempt in range(4000):
        comp = int(rng.choice([1, 2]))
        split = str(rng.choice([SPLIT_SUPPLY_LINE, SPLIT_HOUSING]))
        friction = str(rng.choice(["lo", "hi"]))
        duration = float(rng.choice([rng.uniform(2.5, 4.5), rng.uniform(4.5, 8.0)]))
        v = {}
        for n in DRAWN:
            lo, hi = draw_range(n, bounds)
            if n == "Rsource":
                v[n] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
            else:
                v[n] = float(rng.uniform(lo, hi))
        tlo, thi = TORQUE[friction]
        v["Tau_coulomb"] = float(np.exp(rng.uniform(np.log(tlo), np.log(thi))))
        plo = draw_range("PHalt_dyn", bounds)[0]
        v["PHalt_dyn"] = float(max(plo, v["PBA_static"] - rng.uniform(800.0, 9000.0)))
        mo = preset(
            "evtmod",
            compartments=comp,
            split=split,
            initial_moles_exclude_supply_line=False,
        )
        ps = base.with_values(name=f"recovery {index}", **v)
        nu = {
            "flow_gain": float(np.exp(rng.uniform(np.log(0.08), np.log(1.5)))),
            "P_offset": float(rng.uniform(-800.0, 800.0)),
            "L_offset": float(rng.uniform(-0.09, -0.005)),
            "t_start": float(rng.uniform(-0.3, -0.02)),
        }
        dt = 2.5e-4
        t = np.arange(0.0, duration, 0.02)
        n = int((duration - nu["t_start"]) / dt) + 4
        steps = np.rint((t - nu["t_start"]) / dt).astype(int)
        rows = exact.run(ps.model_vector(), mo, dt, n, steps)
        if not np.all(np.isfinite(rows)):
            continue
        g = (rows[:, exact.C_MODE] < 2).astype(int)
        bursts = int(np.sum(np.diff(g) == 1) + g[0])
        grew = rows[-1, exact.C_L] - rows[0, exact.C_L]
        if 2 <= bursts <= 10 and grew > 0.15:
            noise = NoiseSpec(
                pressure_Pa=float(rng.uniform(30.0, 80.0)),
                flow_lpm=float(rng.uniform(0.002, 0.006) * max(1.0, nu["flow_gain"] / 0.1)),
                length_mm=float(rng.uniform(0.2, 0.6)),
                corr_time_s=float(rng.uniform(0.02, 0.1)),
            )
            spec = SyntheticSpec(
                ps,
                mo,
                duration_s=duration,
                seed=int(rng.integers(1 << 31)),
                nuisance=nu,
                noise=noise,
                friction=friction,
            )
            return spec, bursts
    raise RuntimeError("no bursting truth found in 4000 draws")


def load_recovery_trial(stem: Path, fit: Path) -> tuple[FitProblem, dict[str, float], FitResult]:
    """A trial as this benchmark wrote it (``stem`` .csv, .toml and .truth.json) and its
    saved fit: (the problem of the fit's options with the truth's model options, the truth's
    values, the fit's :class:`~etid.fitting.result.FitResult`), for the probes that replay
    parts of a fit on one trial."""
    from etid.data import read_recording
    from etid.fitting.options import FitOptions
    from etid.fitting.result import FitResult
    from etid.fitting.truth import truth_problem

    trial = read_recording(stem.with_suffix(".csv"), rig=stem.with_suffix(".toml"))
    result = FitResult.load(fit)
    opts = FitOptions.from_dict(result.fit_options)
    problem, truth = truth_problem(trial, stem.with_suffix(".truth.json"), opts)
    return problem, truth, result


def fit_one(job: dict) -> dict:
    """Fit one written trial through the CLI and score it against its truth."""
    from etid import cli
    from etid.data import read_recording
    from etid.fitting import optimum
    from etid.fitting.options import FitOptions
    from etid.fitting.result import FitResult
    from etid.fitting.truth import truth_scores
    from etid.synthetic import read_truth

    stem = Path(job["stem"])
    ps, mo, _ = read_truth(stem.with_suffix(".truth.json"))
    argv = [
        "fit",
        "--data",
        str(stem.with_suffix(".csv")),
        "--rig",
        str(stem.with_suffix(".toml")),
        "--model",
        "one" if mo.compartments == 1 else "two",
        "--split",
        mo.split,
        "--bounds",
        job["bounds"],
        "--out-dir",
        str(stem.parent / f"fits_{job['tag']}"),
        "--force",
        *job["extra"],
    ]
    trial = read_recording(stem.with_suffix(".csv"), rig=stem.with_suffix(".toml"))
    fits_root = stem.parent / f"fits_{job['tag']}"

    def saved() -> Path | None:
        """The fit `etid fit` saved for this file: named by the file's user id, in the folder
        of its kind under the fits' root (newest, if several kinds were fitted)."""
        found = sorted(fits_root.rglob(f"{trial.id}.json"), key=lambda q: q.stat().st_mtime)
        return found[-1] if found else None

    if job.get("rescore"):
        path = saved()
        if path is None:
            return {"trial": stem.name, "status": "not fitted"}
        res = FitResult.load(path)
        wall = float(res.wall_time_s)
    else:
        buf = io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(buf):
            rc = cli.main(argv)
        wall = time.perf_counter() - t0
        (stem.parent / f"{stem.name}.{job['tag']}.log").write_text(buf.getvalue())
        path = saved()
        if rc != 0 or path is None:
            return {"trial": stem.name, "status": f"exit {rc}", "wall_s": wall}
        res = FitResult.load(path)
    opts = FitOptions.from_dict(res.fit_options)
    truth = truth_scores(trial, stem.with_suffix(".truth.json"), opts).as_dict()
    fitted = res.rmse["exact"].as_dict()
    row = {
        "trial": stem.name,
        "status": "ok",
        "model": f"{mo.compartments}c/{mo.split}",
        "friction": job["friction"],
        "bursts": job["bursts"],
        "duration_s": job["duration_s"],
        "wall_s": round(wall, 1),
    }
    for s in SIGNALS:
        row[f"fit_{s}"] = fitted[s]
        row[f"truth_{s}"] = truth[s]
        row[f"ratio_{s}"] = fitted[s] / truth[s]
    row["worst_ratio"] = max(row[f"ratio_{s}"] for s in SIGNALS)
    opt = res.solver.optimum
    row["verdict"] = "n/a" if opt is None else ("reached" if opt.reached else "not confirmed")
    row["n_agree"] = "" if opt is None else f"{opt.n_agree}/{opt.n_runs}"
    ratios = getattr(opt, "noise_ratio", None) or {}
    row["max_noise_ratio"] = max(ratios.values()) if ratios else np.nan
    gap = None if opt is None else optimum.forced_gap(opt)
    row["forced_gap"] = np.nan if gap is None else gap
    for n in res.free:
        tv = ps[n]
        row[f"relerr_{n}"] = (res.parameters[n] - tv) / tv if tv else np.nan
    return row


def summarise(df: pd.DataFrame, bounds: str, args: argparse.Namespace) -> str:
    ok = df[df["status"] == "ok"]
    n = len(ok)
    w12 = int((ok["worst_ratio"] <= 1.2).sum())
    w2 = int((ok["worst_ratio"] <= 2.0).sum())
    lines = [
        f"# Recovery benchmark ({bounds} bounds)",
        "",
        f"`python benchmarks/bench_recovery.py --n {args.n} --seed {args.seed} --bounds {bounds}"
        + (f" --only {args.only}" if args.only else "")
        + (" --rescore" if args.rescore else "")
        + (f" {' '.join(args.fit_args)}" if args.fit_args else "")
        + "`",
        "",
        f"- trials: {len(df)} of the {args.n} drawn ({n} fitted)",
        f"- within 1.2× of the truth's RMSE on every signal: {w12}/{n} ({100 * w12 / n:.0f} %)",
        f"- within 2× on every signal: {w2}/{n} ({100 * w2 / n:.0f} %)",
        f"- fit's verdict 'optimum reached': {int((ok['verdict'] == 'reached').sum())}/{len(ok)}",
        f"- wall time per trial: median {ok['wall_s'].median():.0f} s, "
        f"max {ok['wall_s'].max():.0f} s (2 shared cores)",
        "",
        "Ratios are fit RMSE / truth RMSE (both exact simulator, on the fit's window).",
        "",
    ]
    cols = [
        "trial",
        "model",
        "friction",
        "bursts",
        "duration_s",
        *(f"ratio_{s}" for s in SIGNALS),
        *(f"truth_{s}" for s in SIGNALS),
        "verdict",
        "n_agree",
        "wall_s",
    ]
    t = ok[cols].copy()
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "---|" * len(cols))
    for _, r in t.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            cells.append(f"{v:.3g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    rel = [c for c in df.columns if c.startswith("relerr_")]
    if rel:
        lines += ["", "Median |relative error| of each parameter:", ""]
        for c in rel:
            lines.append(f"- {c[7:]}: {ok[c].abs().median():.3g}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--bounds", choices=("table", "wide"), default="wide")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--tag", default="etid", help="name of this fitter variant (fit folder)")
    ap.add_argument("--suffix", default="", help="appended to the results file names")
    ap.add_argument("--only", help="comma-separated trial indices to fit (all are drawn)")
    ap.add_argument(
        "--rescore", action="store_true", help="score the saved fits of --tag, do not refit"
    )
    ap.add_argument("fit_args", nargs="*", help="extra `etid fit` arguments (after --)")
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    from etid.synthetic import write_trial

    rng = np.random.default_rng(args.seed)
    jobs = []
    for i in range(args.n):
        spec, bursts = draw_trial(rng, args.bounds, i)
        stem = OUT / f"rec_{args.bounds}_{args.seed}_{i:02d}"
        write_trial(spec, stem)
        jobs.append(
            {
                "stem": str(stem),
                "bounds": args.bounds,
                "tag": args.tag,
                # trials in parallel: each fit in its own process (else on every core)
                "extra": list(args.fit_args) + (["--jobs", "1"] if args.jobs > 1 else []),
                "friction": spec.friction,
                "bursts": bursts,
                "duration_s": round(spec.duration_s, 2),
                "rescore": args.rescore,
            }
        )
    if args.only:  # in the order given
        jobs = [jobs[int(k)] for k in args.only.split(",")]
    rows = []
    RESULTS.mkdir(parents=True, exist_ok=True)
    name = f"recovery_{args.bounds}{args.suffix}"

    def save_rows() -> None:  # after every trial: a stopped run keeps what it measured
        pd.DataFrame(rows).to_csv(RESULTS / f"{name}.csv", index=False)

    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            for r in ex.map(fit_one, jobs):
                print(json.dumps({k: r.get(k) for k in ("trial", "worst_ratio", "wall_s")}))
                rows.append(r)
    else:
        for j in jobs:
            r = fit_one(j)
            print(json.dumps({k: r.get(k) for k in ("trial", "worst_ratio", "verdict", "wall_s")}))
            sys.stdout.flush()
            rows.append(r)
            save_rows()
    save_rows()
    df = pd.DataFrame(rows)
    text = summarise(df, args.bounds, args)
    (RESULTS / f"{name}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
