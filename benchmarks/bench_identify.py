"""Benchmark: coverage of the identification's 95 % intervals on synthetic trials, a
deliberately unidentifiable setting, a `--data/--rig --bounds wide` trial, and speed.

Run from the repository root: ``python benchmarks/bench_identify.py`` (``--n 20`` trials,
``--jobs 2``; ``--skip-data`` without the CLI trial, ``--real tube1_t4`` to time all profiles
of a recorded trial, ``--quick`` for a smoke run). Prints markdown tables and writes
``results/identify.txt`` and ``results/identify_coverage.csv`` (with ``--tag T``:
``identify_coverageT.csv`` and ``identifyT.txt``; ``--data-dt 2.5e-4`` makes the data with
the identification's own step; ``--inner R,T,N`` gives every inner minimisation R rounds of T
least-squares and N Nelder–Mead evaluations; ``--without speed`` leaves a signal out of the
likelihood).

1. **Coverage**: ``--n`` synthetic trials (:mod:`etid.synthetic`: the exact simulator at
   5·10⁻⁵ s, the lab's CSV format with its own rig file, AR(1) noise of correlation time
   50 ms smoothed over 3 samples, encoder and flow quantisation), truths drawn around the
   ``demo`` set inside Table 1's ranges, 6 s each (bursts and the end stop). The fits are
   **not** run by the fitter: each identification starts from the truth perturbed by 0.2 %
   of every bound range (the fitter is being improved in parallel; coverage is about the
   intervals, not the global search), refines on the likelihood and profiles every free
   parameter. Coverage = share of (trial, parameter) with verdict identifiable whose
   corrected 95 % interval holds the truth (target ≥ 85 %); the naive interval's coverage
   beside it shows the effect of the correction.
2. **Unidentifiable by design**: trials of 1.5 s, before the tip reaches the end stop:
   Lmax must not be called identifiable.
3. **`--data F.csv --rig F.toml --bounds wide`**: one synthetic trial through the command
   line (fitted first by the fitter, wide bounds), its intervals against its truth.
4. **Speed**: wall time of all profiles per trial (``--jobs`` processes); with ``--real ID``
   also a recorded trial from its saved fit (target ≤ 10 min on 2 cores, aim 3 min).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

RESULTS = Path(__file__).resolve().parent / "results"
PERTURB_FRACTION = 2e-4
"""Default start: the truth perturbed by 0.02 % of each bound range (11 Pa of PHalt_dyn's
55 kPa). At 0.2 % the start leaves the truth's basin on most start-stop trials (the
break-away and stop thresholds' basins are ~20 Pa wide) and the local refinement ends in a
worse one (syn_1004: Δχ² ≈ 180 τ̄ above the truth's basin): a test of the global search,
not of the intervals."""


def _bench_options():
    """The batch setting (``--reduced``): the machine is shared, and coverage is about the
    pointwise intervals."""
    from etid.identify.result import IdentifyOptions

    return IdentifyOptions.reduced()


BENCH_OPTIONS = None  # set in main (imports etid lazily)


def truth_set(rng: np.random.Generator):
    """A truth around the demo set: free parameters scaled by up to ±25 % (Rsource, drag,
    torque, taper) or shifted (thresholds, source), inside Table 1's ranges."""
    from etid.model.registry import REGISTRY
    from etid.parameter_sets import parameter_set

    base = parameter_set("demo")
    v = {}
    for name, spread in (
        ("Rsource", 0.2),
        ("Kdrag", 0.25),
        ("K2drag", 0.25),
        ("Tau_coulomb", 0.25),
        ("threshold_taper", 0.25),
        ("ET_Res_ratio", 0.1),
    ):
        lo, hi = REGISTRY[name].bounds_for("table")
        v[name] = float(np.clip(base[name] * (1 + spread * rng.uniform(-1, 1)), lo, hi))
    v["Psource"] = float(base["Psource"] + rng.uniform(-1000.0, 3000.0))
    v["PBA_static"] = float(base["PBA_static"] + rng.uniform(-1500.0, 1500.0))
    v["PHalt_dyn"] = float(v["PBA_static"] - rng.uniform(1500.0, 3000.0))
    v["Lmax"] = float(base["Lmax"] + rng.uniform(-0.03, 0.03))
    return base.with_values(name="bench truth", **v)


def make_trial(folder: Path, seed: int, duration_s: float, dt_sim_s: float | None = None):
    """A synthetic trial (CSV, rig, truth) and the Trial read back from its CSV; the exact
    simulator that makes it runs at ``dt_sim_s`` (default: :data:`etid.synthetic.DT_SIM_S`)."""
    from etid.data import read_recording
    from etid.model.options import preset
    from etid.synthetic import DT_SIM_S, SyntheticSpec, write_trial

    rng = np.random.default_rng(seed)
    ps = truth_set(rng)
    nu = {
        "flow_gain": float(rng.uniform(0.8, 1.2)),
        "P_offset": float(rng.uniform(-500.0, 500.0)),
        "L_offset": float(rng.uniform(-0.05, -0.02)),
        "t_start": float(rng.uniform(-0.1, -0.02)),
    }
    spec = SyntheticSpec(
        params=ps,
        options=preset("evtmod", compartments=2, split="supply_line"),
        duration_s=duration_s,
        seed=seed,
        nuisance=nu,
        dt_sim_s=DT_SIM_S if dt_sim_s is None else float(dt_sim_s),
    )
    files = write_trial(spec, folder / f"syn_{seed}_{duration_s:g}s")
    return read_recording(files.csv, rig=files.rig), files


def parse_inner(text: str, option: str = "--inner") -> tuple[int, int, int]:
    """``R,T,N`` → (rounds, least-squares evaluations, Nelder–Mead evaluations) of an inner
    minimisation; a one-line exit naming the option otherwise."""
    try:
        inner = tuple(int(x) for x in text.split(","))
    except ValueError:
        inner = ()
    if len(inner) != 3 or min(inner) < 1:
        raise SystemExit(f"{option} {text!r}: expected three positive integers R,T,N")
    return inner  # type: ignore[return-value]


def identify_synthetic(
    trial, files, options, jobs: int, seed: int, perturb: float, without: tuple[str, ...] = ()
):
    """Identify a synthetic trial from its truth perturbed (see the module docstring);
    ``without``: signals left out of the likelihood (weight 0)."""
    from etid.fitting.options import DEFAULT_WEIGHTS, FitOptions
    from etid.fitting.problem import make_problem
    from etid.identify.likelihood import Likelihood
    from etid.identify.run import identify_problem, likelihood_problem
    from etid.synthetic import truth_values

    truth = truth_values(files.truth)
    weights = {s: (0.0 if s in without else w) for s, w in DEFAULT_WEIGHTS.items()}
    problem = make_problem(trial, FitOptions(weights=tuple(weights.items())))
    rng = np.random.default_rng(seed + 1)
    start = {n: truth[n] for n in problem.decision_names}
    for n in [*problem.free, "t_start"]:
        lo, hi = problem.z_bounds([n])
        z = problem.to_z(n, truth[n]) + perturb * (hi[0] - lo[0]) * rng.standard_normal()
        start[n] = float(problem.from_z(n, float(np.clip(z, lo[0], hi[0]))))
    t0 = time.perf_counter()
    res = identify_problem(problem, start, options, key=f"bench-{seed}", jobs=jobs, progress=False)
    wall = time.perf_counter() - t0
    problem.sigma.update(res.sigma)  # the likelihood's (re-estimated) noise levels
    chi2_truth = Likelihood(likelihood_problem(problem, options)).chi2(truth)
    truth = {
        **truth,
        "_delta_truth": (chi2_truth - res.chi2_ref) / res.noise["tau_pooled"],
        "_delta_chi2_truth": chi2_truth - res.chi2_ref,
    }
    return res, truth, wall


def coverage_rows(res, truth, setting: str) -> list[dict]:
    rows = []
    for row in res.parameters():
        n = row["name"]
        lo, hi = row["ci95"]
        nlo, nhi = row["ci95_naive"]
        b0, b1 = row["bounds"]
        t = truth[n]
        rows.append(
            {
                "setting": setting,
                "trial": res.trial_id,
                "parameter": n,
                "truth": t,
                "value": row["value"],
                "lo": lo,
                "hi": hi,
                "verdict": row["verdict"],
                "jagged": row["jagged"],
                "covered": (b0 if lo is None else lo) <= t <= (b1 if hi is None else hi),
                "covered_naive": (b0 if nlo is None else nlo) <= t <= (b1 if nhi is None else nhi),
                "tau": res.noise["tau_pooled"],
                "restarts": res.restarts,
                "delta_truth": truth.get("_delta_truth", float("nan")),
                "delta_chi2_truth": truth.get("_delta_chi2_truth", float("nan")),
                "simultaneous": res.thresholds["simultaneous"],
            }
        )
    return rows


def _frac(rows: pd.DataFrame, name: str) -> str:
    """covered/identifiable of one parameter."""
    g = rows[rows["parameter"] == name]
    return f"{int(g['covered'].sum())}/{len(g)}"


def data_trial(folder: Path, fast: bool) -> dict:
    """One synthetic trial through ``etid identify --data --rig --bounds wide --json``."""
    from etid.synthetic import truth_values

    _, files = make_trial(folder, 777, 6.0)
    cmd = [
        sys.executable,
        "-m",
        "etid.cli",
        "identify",
        "--data",
        str(files.csv),
        "--rig",
        str(files.rig),
        "--bounds",
        "wide",
        "--json",
        "--dir",
        str(folder / "fits"),
        "--no-figures",
    ]
    cmd.append("--fast" if fast else "--reduced")
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        return {"ok": False, "message": out.stderr.strip().splitlines()[-1:], "wall_s": wall}
    d = json.loads(out.stdout)
    truth = truth_values(files.truth)
    rows = []
    for p in d["parameters"]:
        lo, hi = p["ci95"]
        b0, b1 = p["bounds"]
        t = truth[p["name"]]
        rows.append(
            {
                "parameter": p["name"],
                "truth": t,
                "value": p["value"],
                "ci95": [lo, hi],
                "verdict": p["verdict"],
                "covered": (b0 if lo is None else lo) <= t <= (b1 if hi is None else hi),
            }
        )
    return {"ok": True, "rows": rows, "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--n-short", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-data", action="store_true")
    ap.add_argument("--real", help="also time all profiles of this recorded trial's saved fit")
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument("--seed0", type=int, default=1000, help="first trial's seed")
    ap.add_argument("--seeds", help="comma-separated seeds of the 6 s trials (instead)")
    ap.add_argument(
        "--perturb",
        type=float,
        default=PERTURB_FRACTION,
        help="start: the truth perturbed by this fraction of each bound range",
    )
    ap.add_argument("--dt", type=float, help="exact simulator step of the identification, s")
    ap.add_argument(
        "--data-dt",
        type=float,
        help="exact simulator step that makes the synthetic data, s (default 5e-5; the fits' "
        "2.5e-4 makes the data with the identification's own model)",
    )
    ap.add_argument(
        "--inner",
        help="R,T,N: every inner minimisation's budget (rounds, least-squares and Nelder–Mead "
        "evaluations; default: --reduced's)",
    )
    ap.add_argument(
        "--without",
        default="",
        help="comma-separated signals left out of the likelihood (e.g. speed, which the lab "
        "derives from the length)",
    )
    ap.add_argument("--tag", default="", help="rows go to results/identify_coverage<tag>.csv")
    ap.add_argument(
        "--report",
        action="store_true",
        help="only write the report from every results/identify_coverage*.csv (with --tag T: "
        "from identify_coverageT.csv alone, into identifyT.txt)",
    )
    args = ap.parse_args()

    from etid import __version__
    from etid.fitting.options import DEFAULT_WEIGHTS
    from etid.identify.result import IdentifyOptions

    global BENCH_OPTIONS
    BENCH_OPTIONS = _bench_options()

    options = IdentifyOptions.quick() if args.quick else BENCH_OPTIONS
    if args.dt:
        options = replace(options, dt_exact_s=args.dt)
    inner = parse_inner(args.inner) if args.inner else None
    if inner:
        options = replace(options, rounds=inner[0], trf_nfev=inner[1], nm_maxfev=inner[2])
    seeds = (
        [int(x) for x in args.seeds.split(",")]
        if args.seeds
        else [args.seed0 + i for i in range(args.n)]
    )
    args.n = len(seeds)
    setting = "6 s" if not args.dt else f"6 s, dt {args.dt:g} s"
    if args.data_dt:
        setting += f", data dt {args.data_dt:g} s"
    if args.perturb != PERTURB_FRACTION:
        setting += f", start {args.perturb:.2%}"
    if inner:
        setting += f", inner {args.inner}"
    without = tuple(x for x in args.without.split(",") if x)
    for x in without:
        if x not in DEFAULT_WEIGHTS:
            raise SystemExit(f"--without {x!r}: expected one of {', '.join(DEFAULT_WEIGHTS)}")
    if without:
        setting += f", without {'+'.join(without)}"
    rows: list[dict] = []
    walls: list[float] = []
    cpus: list[float] = []
    lines = [
        "# identify benchmark",
        "",
        f"Command: `python benchmarks/bench_identify.py {' '.join(sys.argv[1:])}`",
        "",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        rows_path = RESULTS / f"identify_coverage{args.tag}.csv"
        for i in range(0 if args.report else args.n_short):
            trial, files = make_trial(folder, 2000 + i, 1.5)
            res, truth, wall = identify_synthetic(
                trial, files, options, args.jobs, 2000 + i, args.perturb, without
            )
            rows += [
                {**r, "wall_s": wall, "cpu_s": res.cpu_time_s}
                for r in coverage_rows(res, truth, "1.5 s (no end stop)")
            ]
            print(f"short trial {res.trial_id}: Lmax {res.profiles['Lmax'].verdict}", flush=True)
            if not args.no_save:
                pd.DataFrame(rows).to_csv(rows_path, index=False)
        data = None if (args.skip_data or args.report) else data_trial(folder, args.quick)
        if data is not None and not args.no_save:
            (RESULTS / f"identify_data{args.tag}.json").write_text(json.dumps(data, indent=1))
        for i in range(0 if args.report else args.n):
            seed = seeds[i]
            trial, files = make_trial(folder, seed, 6.0, args.data_dt)
            res, truth, wall = identify_synthetic(
                trial, files, options, args.jobs, seed, args.perturb, without
            )
            walls.append(wall)
            cpus.append(res.cpu_time_s)
            rows += [
                {**r, "wall_s": wall, "cpu_s": res.cpu_time_s}
                for r in coverage_rows(res, truth, setting)
            ]
            if not args.no_save:  # every trial as it finishes (a batch may be split)
                RESULTS.mkdir(exist_ok=True)
                pd.DataFrame(rows).to_csv(rows_path, index=False)
            ok = [r for r in rows if r["trial"] == res.trial_id and r["verdict"] == "identifiable"]
            print(
                f"trial {i + 1}/{args.n} {res.trial_id}: {wall:.0f} s, "
                f"τ̄ {res.noise['tau_pooled']:.2f}, identifiable {len(ok)}, "
                f"covered {sum(r['covered'] for r in ok)}",
                flush=True,
            )
    main_setting = setting  # the table's rows: this run's trials
    if args.report:
        paths = (
            [RESULTS / f"identify_coverage{args.tag}.csv"]
            if args.tag
            else sorted(RESULTS.glob("identify_coverage*.csv"))
        )
        frames = [pd.read_csv(p) for p in paths]
        df = pd.concat(frames, ignore_index=True).drop_duplicates(["setting", "trial", "parameter"])
        if args.tag:  # the tagged run's own setting
            main_setting = df[df["setting"].str.startswith("6 s")]["setting"].mode().iloc[0]
        else:  # the main benchmark's
            main_setting = "6 s"
        per_trial = df[df["setting"] == main_setting].groupby("trial").first()
        walls, cpus = list(per_trial["wall_s"]), list(per_trial["cpu_s"])
        args.n = len(per_trial)
        data_files = (
            [RESULTS / f"identify_data{args.tag}.json"]
            if args.tag
            else sorted(RESULTS.glob("identify_data*.json"))
        )
        for p in data_files:
            if p.is_file():
                data = json.loads(p.read_text())
    else:
        df = pd.DataFrame(rows)
    if df.empty:
        df = pd.DataFrame(  # no trial identified (e.g. --n 0 for the --data trial only)
            columns=[
                *("setting", "trial", "parameter", "verdict", "covered", "covered_naive"),
                *("tau", "restarts", "delta_truth", "delta_chi2_truth", "simultaneous"),
                *("jagged", "wall_s", "cpu_s"),
            ]
        )
    long = df[df["setting"] == main_setting]
    ident = long[long["verdict"] == "identifiable"]
    cov = ident["covered"].mean() if len(ident) else float("nan")
    cov_naive = ident["covered_naive"].mean() if len(ident) else float("nan")
    lines += [
        f"Coverage on {args.n} synthetic 6 s trials, setting `{main_setting}` (start: truth "
        "perturbed by "
        f"{args.perturb:.2%} of each range; options {options.to_dict()}):",
        "",
        "| what | value | target |",
        "| --- | ---: | --- |",
        f"| (trial, parameter) pairs called identifiable | {len(ident)} of {len(long)} | |",
        f"| coverage of the truth by the corrected 95 % interval | {cov:.1%} | ≥ 85 % |",
        f"| coverage by the naive interval (independent samples) | {cov_naive:.1%} | |",
        f"| pooled τ̄ (median) | {long['tau'].median():.2f} | |",
        "| wall time per trial, all profiles (as run, on the shared machine), median | "
        f"{np.median(walls):.0f} s | ≤ 600 s (aim 180 s) |",
        f"| CPU time per trial (refinement + all profiles), median; ÷ 2 = wall on an idle "
        f"2-core machine | {np.median(cpus):.0f} s (÷ 2: {np.median(cpus) / 2:.0f} s) | |",
        f"| profiles restarted from a lower point (trials) | "
        f"{int((long.groupby('trial')['restarts'].first() > 0).sum())} | |",
        f"| trials whose truth the likelihood itself excludes (Δχ²(truth)/τ̄ > 3.84) | "
        f"{int((long.groupby('trial')['delta_truth'].first() > 3.84).sum())} of "
        f"{int(long.groupby('trial')['delta_truth'].first().notna().sum())} with the check | |",
        f"| trials where the search missed a point better than its optimum "
        f"(Δχ²(truth) < 0) | "
        f"{int((long.groupby('trial')['delta_truth'].first() < 0).sum())} | |",
        "",
        "Per parameter (6 s trials):",
        "",
        "| parameter | identifiable | covered | naive covered | practically | flat | jagged |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for n, g in long.groupby("parameter", sort=False):
        gi = g[g["verdict"] == "identifiable"]
        lines.append(
            f"| {n} | {len(gi)}/{len(g)} | {int(gi['covered'].sum())} | "
            f"{int(gi['covered_naive'].sum())} | "
            f"{int((g['verdict'] == 'practically_non_identifiable').sum())} | "
            f"{int((g['verdict'] == 'structurally_non_identifiable').sum())} | "
            f"{int(g['jagged'].sum())} |"
        )
    short = df[df["setting"].str.startswith("1.5 s") & (df["parameter"] == "Lmax")]
    if len(short):
        lines += [
            "",
            "Unidentifiable by design (1.5 s, before the end stop): Lmax verdicts "
            + ", ".join(f"{r.trial}: {r.verdict}" for r in short.itertuples())
            + f" ({int((short['verdict'] != 'identifiable').sum())}/{len(short)} flagged).",
        ]
    others = df[df["setting"].str.startswith("6 s,") & (df["setting"] != main_setting)]
    for setting, g in others.groupby("setting"):
        gi = g[g["verdict"] == "identifiable"]
        base = re.sub(r", dt [0-9.e-]+ s", "", setting) if ", dt " in setting else None
        line = (
            f"Setting `{setting}` ({g['trial'].nunique()} trials): coverage "
            f"{gi['covered'].mean():.1%} of {len(gi)} identifiable (naive "
            f"{gi['covered_naive'].mean():.1%}); per parameter "
            + ", ".join(f"{n} {_frac(gi, n)}" for n in g["parameter"].unique())
        )
        if "delta_chi2_truth" in g and g["delta_chi2_truth"].notna().any():
            per = g.groupby("trial")[["delta_chi2_truth", "simultaneous"]].first()
            line += (
                f"; the truth inside the corrected simultaneous region (Δχ²(truth) "
                f"{per['delta_chi2_truth'].min():.1f}–{per['delta_chi2_truth'].max():.1f} against "
                f"thresholds {per['simultaneous'].min():.0f}–{per['simultaneous'].max():.0f}) on "
                f"{int((per['delta_chi2_truth'] <= per['simultaneous']).sum())} of {len(per)}"
            )
        if base is not None:
            same = df[(df["setting"] == base) & df["trial"].isin(set(g["trial"]))]
            si = same[same["verdict"] == "identifiable"]
            line += (
                f"; the same trials at the fits' step (`{base}`): {si['covered'].mean():.1%} of "
                f"{len(si)} ("
                + ", ".join(f"{n} {_frac(si, n)}" for n in g["parameter"].unique())
                + ")"
            )
        lines += ["", line + "."]
    if data is not None:
        if data["ok"]:
            cov_d = [r for r in data["rows"] if r["verdict"] == "identifiable"]
            lines += [
                "",
                f"`etid identify --data F.csv --rig F.toml --bounds wide` ({data['wall_s']:.0f} s, "
                "fit by the fitter first):",
                "",
                "| parameter | truth | value | 95 % | verdict | covered |",
                "| --- | ---: | ---: | --- | --- | --- |",
            ]
            for r in data["rows"]:
                lo, hi = r["ci95"]
                lines.append(
                    f"| {r['parameter']} | {r['truth']:.5g} | {r['value']:.5g} | "
                    f"[{'open' if lo is None else f'{lo:.5g}'}, "
                    f"{'open' if hi is None else f'{hi:.5g}'}] | {r['verdict']} | {r['covered']} |"
                )
            lines.append(
                f"\nidentifiable and covered: {sum(r['covered'] for r in cov_d)}/{len(cov_d)}; "
                f"all intervals covering: {sum(r['covered'] for r in data['rows'])}/"
                f"{len(data['rows'])}"
            )
        else:
            lines += ["", f"`--data` trial failed: {data['message']}"]
    if args.real and not args.report:
        from etid.fitting.result import FitResult
        from etid.identify.run import identify
        from etid.paths import fits_dir
        from etid.trials import load_trial

        fit = FitResult.load(fits_dir() / f"{args.real}.json")
        real_options = IdentifyOptions()
        t0 = time.perf_counter()
        res = identify(fit, load_trial(args.real), real_options, jobs=args.jobs, progress=False)
        wall = time.perf_counter() - t0
        lines += [
            "",
            f"All {len(res.profiles)} profiles of {args.real} from its saved fit, default "
            f"options: {wall:.0f} s wall ({args.jobs} processes; target ≤ 600 s, aim 180 s), "
            f"{res.cpu_time_s:.0f} s CPU (÷ 2: {res.cpu_time_s / 2:.0f} s); "
            f"{res.restarts} restart(s).",
        ]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines += [
        "",
        f"environment: {platform.processor() or platform.machine()}, {os.cpu_count()} logical "
        f"CPUs, load average {load:.1f} at the end (the machine is shared); Python "
        f"{platform.python_version()}; etid {__version__}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_save:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / f"identify{args.tag}.txt").write_text(text)  # a tagged run beside the main one


if __name__ == "__main__":
    main()
