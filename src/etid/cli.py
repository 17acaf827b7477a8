"""The ``etid`` command line: a thin layer over the Python API.

Conventions (:mod:`etid.cli_common`, which every package's subcommand uses): results on
stdout (``--json`` on every command that reports something), progress and warnings on stderr
through :mod:`logging` (``--quiet``, ``--verbose``), one flag for one meaning.

Exit codes: 0 ok; 1 a batch item failed (the others were done) or an unexpected error;
2 bad input (one line naming the file, column, option or parameter and what was expected;
also a full disk or an unreadable folder); 130 interrupted (Ctrl-C).

Adding a subcommand: write ``add_parser(subparsers)`` in your package (see
:mod:`etid.cli_common` for the pattern and the option helpers) and add one call to it in
:func:`build_parser`.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from etid._io import check_writable
from etid.cli_common import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    HelpFormatter,
    Parser,
    add_batch,
    add_command,
    add_data_dir,
    add_fits_dir,
    add_json,
    add_out,
    add_out_dir,
    add_params,
    add_trial_source,
    add_verbosity,
    configure_logging,
    emit,
    env_flag,
    format_table,
    log,
    name_value,
    nonnegative_int,
    positive_float,
    positive_int,
    print_table,
    progress_enabled,
    require_dask,
)
from etid.constants import (
    DEMO_TRIAL,
    ENV_FAST,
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

FIGURE_SUFFIXES = (".png", ".svg", ".pdf")


# ---- helpers --------------------------------------------------------------------------------
def _trial(args: argparse.Namespace):
    from etid.trials import trial_from

    return trial_from(
        getattr(args, "trial", None),
        getattr(args, "data", None),
        getattr(args, "rig", None),
        getattr(args, "data_dir", None),
    )


def _with_overrides(params, args: argparse.Namespace):
    """A parameter set with the ``--param NAME=VALUE`` values over it (domains checked)."""
    from etid.model.registry import REGISTRY, check_value, suggest

    over = {}
    for name, value in getattr(args, "param", None) or []:
        if name not in REGISTRY:
            raise EtidError(
                f"--param {name}={value:g}: unknown parameter{suggest(name, list(REGISTRY))} "
                "(expected a name of `etid params`)"
            )
        over[name] = check_value(name, value, where="--param: ")
    return params.with_values(**over) if over else params


def _parameter_set(name: str, args: argparse.Namespace):
    from etid.parameter_sets import parameter_set

    return _with_overrides(parameter_set(name, args.data_dir), args)


def _default_set(trial, args: argparse.Namespace, compartments: int | None = None):
    """The trial's default parameters: the author's hand-tuned set for it (or the demo set)."""
    from etid.parameter_sets import parameter_set

    if trial.id == DEMO_TRIAL:
        return _with_overrides(parameter_set("demo"), args)
    ref = trial.info.reference_set
    if ref is None:
        raise EtidError(f"trial {trial.id} has no hand-tuned set: pass --params NAME|FILE")
    group = "1comp" if compartments == 1 else "2comp"
    return _with_overrides(parameter_set(f"{group}/set{ref}", args.data_dir), args)


def _nuisance_for(trial, params):
    from etid.model.sensors import author_nuisance, nuisance_values

    if trial is not None and trial.id == DEMO_TRIAL:
        return nuisance_values(params.values)
    campaign = trial.info.campaign if trial is not None else "user"
    return author_nuisance(campaign, params["Patm"])


def _options(params, args: argparse.Namespace):
    over = {}
    if args.model:
        over["compartments"] = 1 if args.model == "one" else 2
    if getattr(args, "split", None):
        over["split"] = args.split
    return params.options(args.preset, **over)


def _figure_target(out: str | None, default: Path) -> tuple[Path, tuple[str, ...]]:
    """(file stem, formats) of a figure: ``--out fig.png`` one format, no suffix PNG and SVG."""
    if not out:
        return default, ("png", "svg")
    p = Path(out)
    if p.suffix.lower() in FIGURE_SUFFIXES:
        return p.with_suffix(""), (p.suffix.lower().lstrip("."),)
    if p.suffix:
        raise EtidError(
            f"--out {out}: unsupported figure type {p.suffix!r} (expected "
            + ", ".join(FIGURE_SUFFIXES)
            + ", or no suffix for PNG and SVG)"
        )
    return p, ("png", "svg")


def _fit_trial_for(fit, args: argparse.Namespace):
    """The trial a saved fit was made from: the one named by --trial/--data, else its id; the
    data must be there and unchanged."""
    from etid.trials import load_trial

    trial = _trial(args)
    if trial is None:
        if fit.trial_id.startswith("user-"):
            raise EtidError(
                f"--fit {args.fit}: fitted to a user's recording ({fit.trial_id}): expected "
                "--data FILE, the recording it was fitted to"
            )
        try:
            trial = load_trial(fit.trial_id, args.data_dir)
        except EtidError as exc:
            raise EtidError(
                f"--fit {args.fit}: the recording of trial {fit.trial_id} is needed (the "
                f"sensors are read at its sample times): {exc}"
            ) from None
    if trial.sha256 != fit.data_sha256:
        raise EtidError(
            f"--fit {args.fit}: fitted to other data (sha256 {fit.data_sha256[:12]}…) than "
            f"{trial.path or trial.id} ({trial.sha256[:12]}…): expected the recording it was "
            "fitted to"
        )
    return trial


# ---- commands --------------------------------------------------------------------------------
def cmd_trials(args: argparse.Namespace) -> int:
    from etid import paths
    from etid.data import trials_table

    df = trials_table()
    base = paths.data_dir(args.data_dir, required=False)
    df["found"] = [bool(f) and (base / f).is_file() for f in df["file"]]
    df["flow_gain_prior"] = [f"{lo:g}–{hi:g}" for lo, hi in df["flow_gain_prior"]]
    df = df.drop(columns=["file"])
    df = df[[c for c in df.columns if c != "aliases"] + ["aliases"]]
    df = df.astype(object).where(df.notna(), None)
    if args.json:
        emit(args, data=[*df.to_dict("records"), {"id": DEMO_TRIAL, "kind": "synthetic"}])
        return EXIT_OK
    table = df.rename(columns={"flow_gain_prior": "gain_prior", "reference_set": "set"})
    print(
        format_table(
            table, shrink=["aliases"], optional=["aliases", "gain_prior", "found", "trial", "hash"]
        )
    )
    print(
        f"\nalso built in: {DEMO_TRIAL} (synthetic trial from the 'demo' parameter set, runs "
        "without the lab data)\nfound: the recording is in the data folder"
    )
    return EXIT_OK


def _check_one(path: Path, args: argparse.Namespace) -> dict:
    """Validate one input file of any kind: a recording, a rig, a parameter file, a fit."""
    import json
    import tomllib

    from etid._io import read_text
    from etid.data import load_rig, read_recording

    suffix = path.suffix.lower()
    if suffix == ".csv":
        trial = read_recording(path, rig=args.rig, data_dir=args.data_dir)
        return {
            "file": str(path),
            "kind": "recording",
            "trial": trial.id,
            "sha256": trial.sha256,
            "samples": trial.n_samples,
            "t_end_s": trial.t_end_s,
            "rig": trial.rig,
            "warnings": list(trial.warnings),
            "text": trial.summary(),
        }
    text = read_text(path, "a recording (.csv), rig, parameter file or saved fit")
    doc = None
    if suffix == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError:
            doc = None
    elif suffix == ".toml":
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            doc = None
    if isinstance(doc, dict) and isinstance(doc.get("schema"), str):
        from etid.fitting.result import FitResult

        res = FitResult.load(path)
        return {
            "file": str(path),
            "kind": "saved fit",
            "trial": res.trial_id,
            "warnings": [],
            "text": f"{path}: a saved fit of {res.trial_id}, checksum and values valid\n"
            + res.summary(),
        }
    if isinstance(doc, dict) and "known" in doc:
        return _rig_record(path, load_rig(path))
    from etid.parameter_sets import read_parameter_file

    ps = read_parameter_file(path)
    lines = [f"{path}: a parameter set of {len(ps.values)} values ({ps.name})"]
    lines += [f"  {k:18s} {v:.6g}" for k, v in ps.values.items()]
    return {
        "file": str(path),
        "kind": "parameter set",
        "parameters": dict(ps.values),
        "model": dict(ps.structure),
        "warnings": [],
        "text": "\n".join(lines),
    }


def _rig_record(path: Path | str, known: dict[str, float]) -> dict:
    from etid.model.registry import REGISTRY

    lines = [f"{path}: a rig with {len(known)} known parameters"]
    lines += [f"  {k:18s} {v:<12.6g} {REGISTRY[k].unit}" for k, v in known.items()]
    return {"file": str(path), "kind": "rig", "known": known, "text": "\n".join(lines)}


def cmd_check(args: argparse.Namespace) -> int:
    from etid.data import load_rig

    files = [Path(f) for f in args.files]
    if not files and not args.rig:
        raise EtidError(
            "check needs FILE ... (recordings, rigs, parameter files, saved fits) or --rig FILE"
        )
    results, failed = [], 0
    if not files:  # the rig alone
        results.append(_rig_record(args.rig, load_rig(args.rig)))
    for path in files:
        try:
            results.append(_check_one(path, args))
        except EtidError as exc:
            failed += 1
            print(f"etid: error: {exc}", file=sys.stderr)
            results.append({"file": str(path), "error": str(exc)})
    if args.json:
        emit(args, data=[{k: v for k, v in r.items() if k != "text"} for r in results])
    else:
        print("\n\n".join(r["text"] for r in results if "text" in r))
    return EXIT_BAD_INPUT if failed else EXIT_OK


def cmd_params(args: argparse.Namespace) -> int:
    from etid.model.registry import REGISTRY

    if args.set or args.param or args.out:
        from etid.parameter_sets import ParameterSet

        ps = _parameter_set(args.set, args) if args.set else _with_overrides(ParameterSet({}), args)
        if args.out:
            out = check_writable(args.out)
            ps.write(out)
            log.info("wrote %s", out)
        if args.json:
            emit(
                args,
                data={
                    "name": ps.name,
                    "source": ps.source,
                    "model": dict(ps.structure),
                    "given": dict(ps.values),
                    "parameters": ps.complete(),
                    "units": {n: REGISTRY[n].unit for n in REGISTRY},
                },
            )
            return EXIT_OK
        print(f"# {ps.name}: {ps.source}")
        if ps.structure:
            print("# model: " + ", ".join(f"{k}={v}" for k, v in ps.structure.items()))
        for n in REGISTRY:
            mark = "" if n in ps else "   (registry default)"
            print(f"{n:18s} {ps[n]:<14.6g} {REGISTRY[n].unit}{mark}")
        return EXIT_OK
    df = REGISTRY.table()
    df["domain"] = [REGISTRY[n].domain.interval() for n in df["name"]]
    cols = ["name", "symbol", "unit", "role", "default", "lower", "upper", "domain", "description"]
    print_table(args, df[cols], shrink=["description"])
    return EXIT_OK


def _simulate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=PRESETS, default="evtmod", help="model preset")
    p.add_argument(
        "--model", choices=("one", "two"), help="compartments (default: the parameter set's)"
    )
    p.add_argument("--split", choices=(SPLIT_HOUSING, SPLIT_SUPPLY_LINE), help="compartment split")
    p.add_argument(
        "--t-end",
        type=positive_float,
        metavar="S",
        help="simulated time in s (default: 8, or the data's end)",
    )
    p.add_argument("--dt", type=positive_float, default=2.5e-4, metavar="S", help="step, s")


def _summary_of(traj, written, args, out) -> dict:
    """What ``simulate --json`` prints: the rows and columns of what was (or would be) written
    and the trajectory's end."""
    last = traj.iloc[-1]
    return {
        "rows": len(written),
        "columns": list(written.columns),
        "t_end_s": float(traj["t"].iloc[-1]),
        "dt_s": args.dt,
        "out": str(out) if out else None,
        "final": {c: float(last[c]) for c in ("L", "L_dot", "P_sensor") if c in traj},
        "peak_P_sensor_Pa": float(traj["P_sensor"].max()) if "P_sensor" in traj else None,
    }


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from etid._io import atomic_write_text
    from etid.fitting.result import FitResult
    from etid.model.sensors import data_in_model_units, measured
    from etid.simulate import simulate

    if args.out:
        check_writable(args.out)
    if args.fit:
        if args.params or args.param:
            raise EtidError("--fit and --params/--param name two parameter sets: expected one")
        fit = FitResult.load(args.fit)
        trial = _fit_trial_for(fit, args)
        params, opts, nu = fit.parameter_set(), fit.options(), fit.nuisance
    else:
        trial = _trial(args)
        if args.params:
            params = _parameter_set(args.params, args)
        elif trial is not None:
            params = _default_set(trial, args, 1 if args.model == "one" else None)
        else:
            raise EtidError(
                "simulate needs --params NAME|FILE, --trial ID, --data FILE or --fit FILE"
            )
        opts = _options(params, args)
        nu = _nuisance_for(trial, params)
    # the whole recording by default (a fit's window is only where it was fitted)
    t_end = args.t_end or (trial.t_end_s + 0.01 if trial is not None else 8.0)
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
    if args.fit:
        # what the sensors would read, at the recording's own sample times
        t_data = trial.data[T].to_numpy()
        out = pd.DataFrame({"t": t_data[t_data <= t_end]})
        for c in ("P_meas_psi", "flow_meas_lpm", "L_meas_mm"):
            out[c] = np.interp(out["t"], traj["t_data"], traj[c])
        traj_out = out
    else:
        traj_out = traj
    if args.out:
        atomic_write_text(args.out, traj_out.to_csv(index=False))
        log.info("wrote %s (%d rows)", args.out, len(traj_out))
    if args.json:
        emit(args, data=_summary_of(traj, traj_out, args, args.out))
    elif not args.out:
        preview = [
            c
            for c in (
                "t",
                "L",
                "L_dot",
                "mode",
                "P_C1",
                "P_C2",
                "P_sensor",
                "f_source",
                "F_ever",
                "F_net",
                "P_meas_psi",
                "L_meas_mm",
            )
            if c in traj_out
        ]
        print(format_table(traj_out.iloc[:: max(1, len(traj_out) // 20)][preview]))
    if args.plot:
        name = trial.id if trial is not None else params.name.replace("/", "_")
        default = Path(args.out_dir or ".") / f"etid_{name}"
        stem = Path(args.out).with_suffix("") if args.out else default
        _plot(traj, trial, params, nu, stem, ("png", "svg"))
    return EXIT_OK


def _plot(traj, trial, params, nu, stem, formats, title=None) -> list[Path]:
    from etid.report.figures.six_panel import save_figure, six_panel

    check_writable(Path(f"{stem}.{formats[0]}"))
    fig, _ = six_panel(traj, trial, params, nu, title=title)
    paths = save_figure(fig, stem, formats=formats, close=True)
    for p in paths:
        log.info("wrote %s", p)
    return paths


def cmd_plot(args: argparse.Namespace) -> int:
    from etid.simulate import simulate

    if args.fit:
        from etid.fitting.result import FitResult
        from etid.report.figures.fit import fit_figure

        if args.params or args.param:
            raise EtidError("--fit and --params/--param name two parameter sets: expected one")
        fit = FitResult.load(args.fit)
        trial = _fit_trial_for(fit, args)
        if args.out:  # FILE.png, .svg, .pdf, or a stem for PNG and SVG, as every plot
            stem, formats = _figure_target(args.out, Path(args.fit).with_suffix(""))
        else:  # the fit's own figure, beside it (as `etid fit` writes it)
            stem, formats = Path(args.fit).with_suffix(""), ("png",)
        check_writable(Path(f"{stem}.{formats[0]}"))
        figure = fit_figure(fit, trial, stem, args.data_dir, t_end=args.t_end, formats=formats)
        for p in figure:
            log.info("wrote %s", p)
        return EXIT_OK
    trial = _trial(args)
    if trial is None:
        raise EtidError("plot needs --trial ID, --data FILE or --fit FILE")
    params = _parameter_set(args.params, args) if args.params else _default_set(trial, args)
    opts = _options(params, args)
    nu = _nuisance_for(trial, params)
    stem, formats = _figure_target(args.out, Path(f"etid_{trial.id}"))
    check_writable(Path(f"{stem}.{formats[0]}"))
    t_end = args.t_end or trial.t_end_s + 0.01
    traj = simulate(params, t_end=t_end - nu["t_start"], dt=args.dt, options=opts)
    _plot(traj, trial, params, nu, stem, formats)
    return EXIT_OK


def _fit_options(args: argparse.Namespace):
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
    if args.search is not None:
        kw["search"] = args.search
    kw["physical_start"] = args.start == "atmosphere"
    if getattr(args, "verbose", 0) >= 2:
        kw["ipopt_print_level"] = 5
    if args.fast or env_flag(ENV_FAST):
        return FitOptions.quick(**kw)
    return FitOptions(**kw)


def _rmse_dict(res) -> dict:
    from dataclasses import asdict

    return {k: asdict(v) for k, v in res.rmse.items()}


def cmd_fit(args: argparse.Namespace) -> int:
    from etid.fitting import batch
    from etid.report.figures.fit import fit_figure
    from etid.report.text import fit_verdict

    is_batch = bool(args.all or args.tube is not None)
    if not is_batch and args.scheduler:
        raise EtidError(
            "--scheduler runs batches (--all or --tube N); a single --trial or --data fits "
            "here, its independent starts and runs in --jobs local processes"
        )
    if is_batch and (args.trial or args.data):
        raise EtidError("--all/--tube fit a batch of recorded trials: expected no --trial/--data")
    options = _fit_options(args)
    root = Path(args.out_dir) if args.out_dir else None
    out_dir = batch.out_dir_for(options, root)
    check_writable(out_dir / "x.json")  # before any work
    if options.variant():
        log.info("fits with these options go to %s/ (their own folder)", out_dir)
    if is_batch:
        if args.scheduler:
            require_dask()
        ids = batch.select_trials(all_trials=args.all, tube=args.tube)
        try:
            summary = batch.fit_many(
                ids,
                options,
                out_dir=out_dir,
                force=args.force,
                jobs=args.jobs,
                scheduler=args.scheduler,
                data_dir=args.data_dir,
                figure=fit_figure,
                progress=progress_enabled(),
            )
        except batch.BatchInterrupted as exc:
            done = batch.summary_frame(exc.rows, ids)
            _print_batch(args, done)
            saved = [r["trial"] for r in exc.rows if r.get("status") in ("fitted", "skipped")]
            print(
                f"etid: interrupted: {len(saved)} fit{'' if len(saved) == 1 else 's'} saved "
                f"in {out_dir}"
                + (f" ({', '.join(saved)})" if saved else "")
                + f"; {len(exc.pending)} not fitted"
                + (f" ({', '.join(exc.pending)})" if exc.pending else "")
                + ": run the same command again to resume",
                file=sys.stderr,
            )
            return EXIT_INTERRUPTED
        _print_batch(args, summary)
        failed = summary[summary["status"] == "failed"]
        for row in failed.itertuples():
            log.error("%s failed: %s", row.trial, row.message)
        return EXIT_OK if failed.empty else EXIT_FAILED
    trial = _trial(args)
    if trial is None:
        raise EtidError("fit needs --trial ID, --data FILE, --tube N or --all")
    res, path, skipped = batch.fit_and_save(
        trial,
        options,
        out_dir=out_dir,
        force=args.force,
        data_dir=args.data_dir,
        figure=fit_figure,
        progress=log.info,
        jobs=batch.single_fit_jobs(args.jobs, options),
    )
    if skipped:
        log.info("%s: already fitted with the same data, options and code (--force refits)", path)
    verdict = fit_verdict(res)
    if args.json:
        emit(
            args,
            data={
                "trial": res.trial_id,
                "file": str(path),
                "skipped": skipped,
                "verdict": verdict,
                "rmse": _rmse_dict(res),
                "free": {n: res.parameters[n] for n in res.free},
                "nuisance": res.nuisance,
                "at_bounds": res.at_bounds,
                "units": {n: res.units.get(n, "") for n in (*res.free, *res.nuisance)},
            },
        )
    else:
        print(res.summary())
        print(verdict)
    return EXIT_OK


def _print_batch(args: argparse.Namespace, summary) -> None:
    cols = [
        c
        for c in (
            "trial",
            "status",
            "pressure_kPa",
            "flow_Lmin",
            "length_mm",
            "wall_time_s",
            "message",
        )
        if c in summary.columns
    ]
    df = summary[cols].astype(object).where(summary[cols].notna(), None)
    print_table(args, df, shrink=["message"])


def cmd_report(args: argparse.Namespace) -> int:
    from etid.report import tables as report

    fits = Path(args.fits_dir) if args.fits_dir else None

    def show(df, extra: str | None = None) -> None:
        if args.json:
            emit(
                args, data={"table": df.to_dict("records"), **({"summary": extra} if extra else {})}
            )
            return
        if args.markdown:
            print(report.markdown(df))
        else:
            text = df.rename(columns=lambda c: _SHORT.get(c, c))
            print(format_table(text, shrink=["bounds", "at_bounds"], optional=["wall_s"]))
        if extra:
            print(extra)

    if args.out and args.what not in ("gain", "fills"):
        raise EtidError(
            f"--out is the figure of `report gain` or `report fills`, not of {args.what}"
        )
    if args.what == "fits":
        df = report.fits_frame(fits)
        if not args.json and not args.markdown:
            print(f"# {df['model'].iloc[0]} fits in {fits or 'fits'}/ (exact simulator RMSE)")
            df = df.drop(columns=["model"])
        show(df)
    elif args.what == "params":
        show(report.parameter_table(report.may_fits(fits), args.data_dir))
    elif args.what == "bursts":
        show(report.burst_table(fits))
    elif args.what == "compartments":
        show(report.compartment_table(fits))
    elif args.what == "noise":
        show(report.noise_table(fits))
    elif args.what == "gain":
        df = report.gain_report(fits, args.data_dir, figure=args.out)
        show(df, report.gain_summary(df))
    elif args.what == "fills":
        from etid.analysis import fills as source
        from etid.report.figures.fills import fills_figure

        table, results = source.fit_fills(args.data_dir, return_fits=True)
        cols = [c for c in FILL_COLUMNS if c in table.columns]
        show(table[cols], table.attrs["consistency"]["statement"])
        cls = source.classification_table(table)
        if not args.json:
            print(report.markdown(cls) if args.markdown else format_table(cls))
        if args.out:
            for p in fills_figure(results, args.out, data_dir=args.data_dir):
                log.info("wrote %s", p)
    return EXIT_OK


_SHORT = {
    "flow_Lmin": "Q_Lmin",
    "hand_P_kPa": "hand_P",
    "hand_flow_Lmin": "hand_Q",
    "hand_L_mm": "hand_L",
    "beats_hand": "beats",
    "flow_gain": "gain",
    "at_bounds": "bounds",
    "two_flow_Lmin": "two_Q_Lmin",
    "one_flow_Lmin": "one_Q_Lmin",
    "one_cost_at_two_sigma": "one_cost@2σ",
}
"""Shorter column names for the text tables (the JSON and Markdown keep the full ones)."""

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

    fits_folder = Path(args.fits_dir) if args.fits_dir else fits_dir()
    out = Path(args.out) if args.out else fits_folder / "analysis" / "joint.json"
    check_writable(out)
    fits = report.may_fits(fits_folder)
    trials = [load_trial(f.trial_id, args.data_dir) for f in fits]
    res = joint_fit(fits, trials, cycles=args.cycles, progress=log.info)
    res.save(out)
    log.info("wrote %s", out)
    if args.json:
        emit(args, data=res.to_dict())
    else:
        print(report.joint_table(res, as_markdown=args.markdown))
    return EXIT_OK


# ---- parser ----------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from etid._version import __version__

    p = Parser(
        prog="etid",
        description="Identify everting-tube eversion models from lab trials.",
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"etid {__version__}")
    add_verbosity(p)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    from etid.data import fetch

    fetch.add_parser(sub)

    s = add_command(
        sub,
        "trials",
        cmd_trials,
        help="the recorded trials of the manifest (and the built-in demo)",
        examples=["etid trials", "etid trials --json"],
    )
    add_json(s)
    add_data_dir(s)

    s = add_command(
        sub,
        "check",
        cmd_check,
        help="validate input files: recordings, rigs, parameter files, saved fits",
        description="Validate input files and summarise each: a recording (.csv) with its "
        "warnings, a rig (.toml/.json with [known]), a parameter file (.toml/.json/.txt) or a "
        "saved fit (.json). Each bad file is one error line; the exit status is 2 if any is.",
        examples=[
            "etid check run1.csv run2.csv --rig my-rig.toml",
            "etid check --rig my-rig.toml",
            "etid check fits/tube1_t2.json",
        ],
    )
    s.add_argument("files", nargs="*", metavar="FILE", help="files to check")
    s.add_argument("--rig", metavar="FILE", help="rig description for the recordings")
    add_json(s)
    add_data_dir(s)

    s = add_command(
        sub,
        "params",
        cmd_params,
        help="the parameter registry, or one parameter set (and write it)",
        description="Without options: every parameter with its unit, role, default, Table 1's "
        "bounds and physical domain. With --set: one parameter set (built in, the author's "
        "hand-tuned sets, or a file), --param values over it, --out to write it.",
        examples=[
            "etid params",
            "etid params --set 2comp/set8",
            "etid params --set demo --param Psource=130000 --out my.toml",
        ],
    )
    s.add_argument(
        "--set",
        "--params",
        dest="set",
        metavar="NAME|FILE",
        help="baseline, modified, demo, 2comp/setN, 1comp/setN, jul23/setN or a file",
    )
    s.add_argument(
        "--param",
        metavar="NAME=VALUE",
        action="append",
        type=name_value,
        default=[],
        help="set one parameter (SI units); repeatable",
    )
    add_out(s, "write the set as a parameter file (.toml or .json)")
    add_json(s)
    add_data_dir(s)

    s = add_command(
        sub,
        "simulate",
        cmd_simulate,
        help="run the exact simulator",
        description="Run the exact simulator: a parameter set (default: the trial's "
        "hand-tuned set) or a saved fit, with the data overlaid when a trial is given. With "
        "--fit, the CSV holds what the sensors would read at the recording's sample times "
        "(the recording is needed).",
        examples=[
            "etid simulate --params modified --preset seed --t-end 8 --out traj.csv",
            "etid simulate --trial tube1_t4 --plot --out-dir figures",
            "etid simulate --fit fits/tube1_t2.json --out sensors.csv",
        ],
    )
    add_trial_source(s)
    add_params(s, "parameter set name or file (.toml/.json/.txt)")
    s.add_argument("--fit", metavar="FILE", help="a saved fit (fits/<trial>.json): re-simulate it")
    add_out(s, "write the trajectory as CSV")
    s.add_argument("--plot", action="store_true", help="also write the six-panel figure")
    add_out_dir(s, "folder for the figure when there is no --out (default: .)")
    _simulate_args(s)
    add_json(s)
    add_data_dir(s)

    s = add_command(
        sub,
        "plot",
        cmd_plot,
        help="six-panel figure of data and simulation, or of a saved fit",
        examples=[
            "etid plot --trial tube2_t1 --params my.toml --out fig.png",
            "etid plot --fit fits/tube1_t2.json --out tube1_t2.png",
        ],
    )
    add_trial_source(s)
    add_params(s, "parameter set (default: the trial's hand-tuned set)")
    s.add_argument(
        "--fit",
        metavar="FILE",
        help="a saved fit: redraw its figure; --t-end beyond the fit window shows the prediction",
    )
    add_out(s, "the figure: FILE.png, .svg or .pdf; without a suffix, PNG and SVG")
    _simulate_args(s)
    add_data_dir(s)

    s = add_command(
        sub,
        "fit",
        cmd_fit,
        help="fit a trial (or a batch) by multiple shooting",
        description="Fit a trial, or a batch (--all, --tube N), by multiple shooting; validate "
        "on the exact simulator; write <out-dir>/<trial>.json and .png (the figure first, the "
        "JSON last) and end with a one-line verdict. A fit already current (same data, options "
        "and code, every output present) is skipped unless --force. Fits of other kinds go to "
        "their own folder under --out-dir: --model one to one/, --bounds wide to wide/, --fast "
        "to fast/ ... "
        f"${ENV_FAST}=1 acts as --fast.",
        examples=[
            "etid fit --trial tube1_t2 --out-dir my-fits",
            "etid fit --all --jobs 2",
            "etid fit --tube 3 --scheduler tls://scheduler.lab:8786",
            "etid fit --data run1.csv --rig my-rig.toml --model one",
        ],
    )
    add_trial_source(s)
    s.add_argument("--all", action="store_true", help="every recorded eversion trial")
    s.add_argument("--tube", type=positive_int, metavar="N", help="every eversion trial of tube N")
    s.add_argument("--model", choices=("one", "two"), default="two", help="compartments")
    s.add_argument(
        "--split", choices=(SPLIT_HOUSING, SPLIT_SUPPLY_LINE), help="split (default: the preset's)"
    )
    s.add_argument("--preset", choices=PRESETS, default="evtmod", help="model preset")
    s.add_argument(
        "--bounds",
        choices=("table", "wide"),
        default="table",
        help="Table 1's bounds, or physically motivated wide ones",
    )
    s.add_argument("--t-end", type=positive_float, default=8.0, metavar="S", help="window end, s")
    s.add_argument("--seed", type=nonnegative_int, default=0, help="random seed of the screen")
    s.add_argument(
        "--starts",
        type=positive_int,
        metavar="N",
        help="multiple-shooting starts (default: 4, --fast 2)",
    )
    s.add_argument(
        "--search",
        choices=("global", "shooting"),
        default=None,
        help="global: multiple shooting, then the staged identification of the seed's §5 and "
        "CMA-ES runs on the exact simulator; shooting: multiple shooting and a polish only "
        "(default: global; --fast: shooting)",
    )
    s.add_argument(
        "--start",
        choices=("atmosphere", "reference"),
        default="atmosphere",
        help="initial pressure: atmospheric (the rig at rest), or the reference code's "
        "one-compartment P(0) ≈ 92 kPa",
    )
    s.add_argument("--fast", action="store_true", help="fewer starts and stages (a quick look)")
    s.add_argument("--force", action="store_true", help="refit even if current, replace any fit")
    add_out_dir(s, "root folder of the fits (default: fits/)")
    add_batch(s)
    add_json(s)
    add_data_dir(s)

    s = add_command(
        sub,
        "report",
        cmd_report,
        help="tables (and figures) from the saved fits and the data",
        description="Tables of saved fits (4 significant figures): fits: errors against the "
        "hand-tuned sets; params: parameters across trials; bursts: growth bursts in data and "
        "fits; compartments: one against two (fits/ and fits/one/); noise: each fit's residual "
        "RMS against the data's own point-to-point noise; gain: the flow-sensor "
        "gain; fills: the source from the fixed-volume fills. A folder that mixes fits of "
        "different kinds is refused.",
        examples=[
            "etid report fits --markdown",
            "etid report params --fits-dir fits/one --json",
            "etid report gain --out fits/analysis/gain",
        ],
    )
    s.add_argument(
        "what",
        choices=("fits", "params", "bursts", "compartments", "noise", "gain", "fills"),
        help="which table",
    )
    add_fits_dir(s)
    add_out(s, "file stem of the figure (gain, fills)")
    add_json(s, markdown=True)
    add_data_dir(s)

    s = add_command(
        sub,
        "joint",
        cmd_joint,
        help="joint fit of the May trials, parameters shared by tube, rig and brake setting",
        examples=[
            "etid joint --markdown",
            "etid joint --fits-dir my-fits --out my-fits/joint.json",
        ],
    )
    add_fits_dir(s, "folder of the separate fits")
    add_out(s, "result file (default: <fits-dir>/analysis/joint.json)")
    s.add_argument("--cycles", type=positive_int, default=4, help="block-coordinate cycles")
    add_json(s, markdown=True)
    add_data_dir(s)

    from etid.tune.cli import add_parser as add_tune_parser

    add_tune_parser(sub)

    from etid.diagnose.cli import add_parser as add_diagnose
    from etid.report.figures.diagnose import diagnose_figure

    add_diagnose(sub, figure=diagnose_figure)

    from etid.identify.cli import add_parser as add_identify
    from etid.report.figures import identify as identify_figures

    add_identify(sub, figures=identify_figures)
    return p


EPILOG = """\
exit status: 0 ok; 1 a batch item failed (the others were done) or an unexpected error;
2 bad input (the one-line message names the file, column, option or parameter); 130
interrupted (what was saved is said).

environment: ETID_DATA_DIR (the lab's data, as --data-dir), ETID_REFERENCE_DIR (the golden
trajectories), ETID_FAST=1 (etid fit --fast, for notebooks and examples).

Results go to stdout, progress and warnings to stderr (--quiet, -v); --debug shows the
traceback of an unexpected error."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (one line, exit 2)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    configure_logging(args.quiet, args.verbose)
    try:
        return int(args.func(args) or EXIT_OK)
    except EtidError as exc:
        print(f"etid: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("etid: interrupted (results already written are complete)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `etid trials | head`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:  # the environment: a full disk, a folder that cannot be read
        if args.debug:
            raise
        from etid._io import os_error

        where = exc.filename if exc.filename is not None else "etid"
        print(f"etid: error: {os_error(where, 'use', exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"etid: error: unexpected {_one_line(exc)} (a bug: run with --debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
