"""The ``etid`` command line: a thin layer over the Python API.

Every error in the user's input ends the command with one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from etid._io import check_writable
from etid.constants import (
    DEMO_TRIAL,
    FLOW,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    PA_PER_PSI,
    PRESETS,
    SPLIT_HOUSING,
    SPLIT_SUPPLY_LINE,
    T,
)
from etid.errors import EtidError


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data-dir",
        help="folder with the lab's recordings (default: $ETID_DATA_DIR or ../shared/data/evtmod)",
    )


def _trial_source(p: argparse.ArgumentParser, required: bool = False) -> None:
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--trial", help=f"trial id or alias (etid trials), or '{DEMO_TRIAL}'")
    g.add_argument("--data", help="a recording in the lab's CSV format (with --rig)")
    p.add_argument("--rig", help="rig description (.toml/.json) with the known parameters")


def _load_trial(args: argparse.Namespace):
    from etid.data import read_recording
    from etid.trials import load_trial

    if getattr(args, "data", None):
        return read_recording(args.data, rig=args.rig)
    if getattr(args, "trial", None):
        return load_trial(args.trial, args.data_dir)
    return None


def _default_set(trial, args: argparse.Namespace, compartments: int | None = None):
    """The trial's default parameters: the author's hand-tuned set for it (or the demo set)."""
    from etid.parameter_sets import parameter_set

    if trial.id == DEMO_TRIAL:
        return parameter_set("demo")
    ref = trial.info.reference_set
    if ref is None:
        raise EtidError(f"trial {trial.id} has no hand-tuned set: pass --params FILE")
    group = "1comp" if compartments == 1 else "2comp"
    return parameter_set(f"{group}/set{ref}", args.data_dir)


def _nuisance_for(trial, params):
    from etid.model.sensors import author_nuisance, nuisance_values

    if trial is not None and trial.id == DEMO_TRIAL:
        return nuisance_values(params.values)
    campaign = trial.info.campaign if trial is not None else "user"
    return author_nuisance(campaign, params["Patm"])


# ---- commands ------------------------------------------------------------------------------
def cmd_trials(args: argparse.Namespace) -> int:
    from etid.data import trials_table

    df = trials_table()
    with pd.option_context(
        "display.max_rows", None, "display.width", 200, "display.max_colwidth", 60
    ):
        print(df.drop(columns=[c for c in ("file",) if c in df.columns]).to_string(index=False))
    print(
        f"\nalso built in: {DEMO_TRIAL} (synthetic trial from the 'demo' parameter set, "
        "runs without the lab data)"
    )
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from etid.data import check_recording

    print(check_recording(args.file, rig=args.rig))
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    from etid.model.registry import REGISTRY

    if args.set:
        from etid.parameter_sets import parameter_set

        ps = parameter_set(args.set, args.data_dir)
        print(f"# {ps.name}: {ps.source}")
        if ps.structure:
            print("# model: " + ", ".join(f"{k}={v}" for k, v in ps.structure.items()))
        for n in REGISTRY:
            mark = "" if n in ps else "   (registry default)"
            print(f"{n:18s} {ps[n]:<14.6g} {REGISTRY[n].unit}{mark}")
        return 0
    df = REGISTRY.table()
    cols = ["name", "symbol", "unit", "role", "default", "lower", "upper", "description"]
    with pd.option_context(
        "display.max_rows", None, "display.width", 220, "display.max_colwidth", 70
    ):
        print(df[cols].to_string(index=False))
    return 0


def _simulate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=PRESETS, default="evtmod")
    p.add_argument("--model", choices=("one", "two"), help="compartments (default: the set's)")
    p.add_argument("--split", choices=(SPLIT_HOUSING, SPLIT_SUPPLY_LINE))
    p.add_argument("--t-end", type=float, default=None, help="s (default 8, or the data's end)")
    p.add_argument("--dt", type=float, default=2.5e-4, help="integration step, s")


def _options(params, args: argparse.Namespace):
    over = {}
    if args.model:
        over["compartments"] = 1 if args.model == "one" else 2
    if getattr(args, "split", None):
        over["split"] = args.split
    return params.options(args.preset, **over)


def cmd_simulate(args: argparse.Namespace) -> int:
    from etid._io import atomic_write_text
    from etid.fitting.result import FitResult
    from etid.model.sensors import data_in_model_units, measured
    from etid.parameter_sets import parameter_set
    from etid.simulate import simulate

    trial = _load_trial(args)
    if args.fit:
        fit = FitResult.load(args.fit)
        params, opts, nu = fit.parameter_set(), fit.options(), fit.nuisance
        if trial is None:
            from etid.trials import load_trial

            try:
                trial = load_trial(fit.trial_id, args.data_dir)
            except EtidError:
                trial = None
    elif args.params:
        params = parameter_set(args.params, args.data_dir)
        opts = _options(params, args)
        nu = _nuisance_for(trial, params)
    elif trial is not None:
        params = _default_set(trial, args, 1 if args.model == "one" else None)
        opts = _options(params, args)
        nu = _nuisance_for(trial, params)
    else:
        raise EtidError("simulate needs --params FILE, --trial ID, --data FILE or --fit FILE")
    t_end = args.t_end or (min(8.0, trial.t_end_s + 0.01) if trial is not None else 8.0)
    t_end_model = t_end - nu.get("t_start", 0.0)
    traj = simulate(params, t_end=t_end_model, dt=args.dt, options=opts)
    if args.fit or trial is not None:
        sens = measured(traj, nu, params["Patm"])
        traj["t_data"] = sens[T]
        traj["P_meas_psi"] = sens[P_GAUGE] / PA_PER_PSI
        traj["flow_meas_lpm"] = sens[FLOW] / M3_S_PER_LPM
        traj["L_meas_mm"] = sens[L_REEL] * 1e3
    if trial is not None:
        d = data_in_model_units(trial.data, nu, params["Patm"])
        for col, src in (
            ("data_P_sensor", "P_sensor"),
            ("data_f_source", "f_source"),
            ("data_L", "L"),
        ):
            traj[col] = np.interp(traj["t"], d["t"], d[src], left=np.nan, right=np.nan)
    if args.fit and trial is not None:
        # what the sensors would read, at the raw file's own sample times
        t_data = trial.data[T].to_numpy()
        keep = t_data <= t_end
        out = pd.DataFrame({"t": t_data[keep]})
        for c in ("P_meas_psi", "flow_meas_lpm", "L_meas_mm"):
            out[c] = np.interp(out["t"], traj["t_data"], traj[c])
        traj_out = out
    else:
        traj_out = traj
    if args.out:
        atomic_write_text(args.out, traj_out.to_csv(index=False))
        print(f"wrote {args.out} ({len(traj_out)} rows)")
    else:
        print(traj_out.iloc[:: max(1, len(traj_out) // 20)].to_string(index=False, max_cols=12))
    if args.plot:
        stem = (
            Path(args.out).with_suffix("")
            if args.out
            else Path(f"etid_{trial.id if trial is not None else params.name}").resolve()
        )
        _plot(traj, trial, params, nu, stem, title=params.name)
    return 0


def _plot(traj, trial, params, nu, stem, title=None, extra=()) -> list[Path]:
    from etid.report.figures.six_panel import save_figure, six_panel

    fig, _ = six_panel(traj, trial, params, nu, title=title, extra_sims=extra)
    paths = save_figure(fig, stem)
    for p in paths:
        print(f"wrote {p}")
    return paths


def cmd_plot(args: argparse.Namespace) -> int:
    from etid.parameter_sets import parameter_set
    from etid.simulate import simulate

    trial = _load_trial(args)
    if trial is None:
        raise EtidError("plot needs --trial ID or --data FILE")
    params = parameter_set(args.params, args.data_dir) if args.params else _default_set(trial, args)
    opts = _options(params, args)
    nu = _nuisance_for(trial, params)
    t_end = args.t_end or min(8.0, trial.t_end_s + 0.01)
    traj = simulate(params, t_end=t_end - nu["t_start"], dt=args.dt, options=opts)
    stem = Path(args.out) if args.out else Path(f"etid_{trial.id}").resolve()
    _plot(traj, trial, params, nu, stem.with_suffix("") if stem.suffix else stem, title=params.name)
    return 0


def _fit_options(args: argparse.Namespace):
    from etid.constants import ENV_FAST
    from etid.fitting.options import FitOptions

    kw = {
        "compartments": 1 if args.model == "one" else 2,
        "bounds": args.bounds,
        "seed": args.seed,
        "preset": args.preset,
        "t_end_s": args.t_end,
    }
    if args.split:
        kw["split"] = args.split
    if args.starts is not None:
        kw["n_starts"] = args.starts
    if args.fast or os.environ.get(ENV_FAST):
        return FitOptions.quick(**kw)
    return FitOptions(**kw)


def cmd_fit(args: argparse.Namespace) -> int:
    from etid.fitting import batch
    from etid.report.figures.fit import fit_figure

    options = _fit_options(args)
    out_dir = Path(args.out_dir) if args.out_dir else None
    if args.all or args.tube is not None:
        ids = batch.select_trials(all_trials=args.all, tube=args.tube)
        summary = batch.fit_many(
            ids,
            options,
            out_dir=out_dir,
            force=args.force,
            jobs=args.jobs,
            scheduler=args.scheduler,
            data_dir=args.data_dir,
            figure=fit_figure,
        )
        print(summary.to_string(index=False))
        return 0 if (summary["status"] != "failed").all() else 1
    trial = _load_trial(args)
    if trial is None:
        raise EtidError("fit needs --trial ID, --data FILE, --tube N or --all")
    res, path, skipped = batch.fit_and_save(
        trial,
        options,
        out_dir=out_dir,
        force=args.force,
        data_dir=args.data_dir,
        verbose=True,
        figure=fit_figure,
    )
    if skipped:
        print(f"{path}: already fitted with the same data and options (use --force to refit)")
    print(res.summary())
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from etid.report import tables as report

    fits = Path(args.dir) if args.dir else None
    if args.what == "fits":
        print(report.fits_table(fits, markdown=args.markdown))
    elif args.what == "params":
        df = report.parameter_table(report.may_fits(fits), args.data_dir)
        print(report.markdown(df) if args.markdown else df.to_string(index=False))
    elif args.what == "bursts":
        df = report.burst_table(fits)
        print(report.markdown(df) if args.markdown else df.to_string(index=False))
    elif args.what == "compartments":
        df = report.compartment_table(fits)
        print(report.markdown(df) if args.markdown else df.to_string(index=False))
    elif args.what == "gain":
        df = report.gain_report(fits, args.data_dir, figure=args.out)
        print(report.markdown(df) if args.markdown else df.to_string(index=False))
        print(report.gain_summary(df))
    elif args.what == "fills":
        from etid.analysis import fills as source
        from etid.report.figures.fills import fills_figure

        table, results = source.fit_fills(args.data_dir, return_fits=True)
        cols = [c for c in FILL_COLUMNS if c in table.columns]
        compact = table[cols]
        print(report.markdown(compact) if args.markdown else compact.to_string(index=False))
        print(table.attrs["consistency"]["statement"])
        cls = source.classification_table(table)
        print(report.markdown(cls) if args.markdown else cls.to_string(index=False))
        if args.out:
            for p in fills_figure(results, args.out, data_dir=args.data_dir):
                print(f"wrote {p}")
    return 0


FILL_COLUMNS = (
    "trial",
    "supply_psi",
    "Psource_gauge",
    "Psource_gauge_se_ar1",
    "Rsource",
    "Rsource_se_ar1",
    "V_total",
    "Vhousing_se_ar1",
    "G_leak",
    "flow_delay_s",
    "flow_lag_s",
    "rmse_P_Pa",
    "rmse_flow_lpm",
    "loadline_slope_Pa_s_m3",
    "rise_30_90_s",
)


def cmd_joint(args: argparse.Namespace) -> int:
    from etid.fitting.joint import joint_fit
    from etid.paths import fits_dir
    from etid.report import tables as report
    from etid.trials import load_trial

    fits_folder = Path(args.dir) if args.dir else fits_dir()
    out = Path(args.out) if args.out else fits_folder / "analysis" / "joint.json"
    check_writable(out)
    fits = report.may_fits(fits_folder)
    trials = [load_trial(f.trial_id, args.data_dir) for f in fits]
    res = joint_fit(fits, trials, cycles=args.cycles, progress=lambda m: print(m, flush=True))
    res.save(out)
    print(f"wrote {out}")
    print(report.joint_table(res, as_markdown=args.markdown))
    return 0


# ---- parser --------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="etid", description="Identify everting-tube eversion models from lab trials."
    )
    from etid._version import __version__

    p.add_argument("--version", action="version", version=f"etid {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("trials", help="the recorded trials (manifest)")
    s.set_defaults(func=cmd_trials)

    s = sub.add_parser("check", help="validate one recording and summarise it")
    s.add_argument("file")
    s.add_argument("--rig")
    s.set_defaults(func=cmd_check)

    s = sub.add_parser("params", help="the parameter registry, or one parameter set")
    s.add_argument("--set", help="baseline, modified, demo, 2comp/setN, ... or a file")
    _common(s)
    s.set_defaults(func=cmd_params)

    s = sub.add_parser("simulate", help="run the exact simulator")
    _trial_source(s)
    s.add_argument("--params", help="parameter set name or file (.toml/.json/.txt)")
    s.add_argument("--fit", help="a saved fit (fits/<trial>.json): re-simulate it")
    s.add_argument("--out", help="write the trajectory as CSV")
    s.add_argument("--plot", action="store_true", help="also write the six-panel figure")
    _simulate_args(s)
    _common(s)
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("plot", help="six-panel figure of data and simulation")
    _trial_source(s)
    s.add_argument("--params", help="parameter set (default: the trial's hand-tuned set)")
    s.add_argument("--out", help="file stem for the PNG and SVG")
    _simulate_args(s)
    _common(s)
    s.set_defaults(func=cmd_plot)

    s = sub.add_parser("fit", help="fit a trial (or a batch) by multiple shooting")
    _trial_source(s)
    s.add_argument("--all", action="store_true", help="every recorded eversion trial")
    s.add_argument("--tube", type=int, help="every eversion trial of one tube")
    s.add_argument("--model", choices=("one", "two"), default="two")
    s.add_argument("--split", choices=(SPLIT_HOUSING, SPLIT_SUPPLY_LINE))
    s.add_argument("--preset", choices=PRESETS, default="evtmod")
    s.add_argument("--bounds", choices=("table", "wide"), default="table")
    s.add_argument("--t-end", type=float, default=8.0, help="fit window end, s")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--starts", type=int, help="multiple-shooting starts")
    s.add_argument("--fast", action="store_true", help="fewer starts and stages (a quick look)")
    s.add_argument("--force", action="store_true", help="refit even if already fitted")
    s.add_argument("--out-dir", help="where fits go (default: fits/)")
    s.add_argument("--jobs", type=int, default=None, help="parallel processes (batch)")
    s.add_argument("--scheduler", help="Dask scheduler address (batch on a cluster)")
    _common(s)
    s.set_defaults(func=cmd_fit)

    s = sub.add_parser("report", help="tables (and figures) from the saved fits and the data")
    s.add_argument(
        "what",
        choices=("fits", "params", "bursts", "compartments", "gain", "fills"),
        help="fits: errors vs the hand-tuned sets; params: parameters across trials; bursts: "
        "growth bursts in data and fits; compartments: one vs two; gain: the flow-sensor "
        "gain; fills: the source from the fixed-volume fills",
    )
    s.add_argument("--dir", help="folder of fits (default: fits/)")
    s.add_argument("--out", help="file stem for a figure (gain, fills)")
    s.add_argument("--markdown", action="store_true")
    _common(s)
    s.set_defaults(func=cmd_report)

    s = sub.add_parser(
        "joint",
        help="joint fit of the May trials, parameters shared by tube, rig and brake setting",
    )
    s.add_argument("--dir", help="folder of the separate fits (default: fits/)")
    s.add_argument("--out", help="result file (default: <--dir>/analysis/joint.json)")
    s.add_argument("--cycles", type=int, default=4)
    s.add_argument("--markdown", action="store_true")
    _common(s)
    s.set_defaults(func=cmd_joint)

    from etid.identify.cli import add_parser as add_identify
    from etid.report.figures import identify as identify_figures

    add_identify(sub, figures=identify_figures)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except EtidError as exc:
        print(f"etid: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("etid: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `etid trials | head`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except (OSError, ValueError) as exc:
        if os.environ.get("ETID_DEBUG"):
            raise
        print(f"etid: error: {type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
