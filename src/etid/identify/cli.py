"""``etid identify``: profile likelihoods, intervals, verdicts and trade-offs of saved fits.

The figures and pages are drawn by the report layer, which sits above this package: the
command line passes its page writer in (:func:`add_parser`'s ``figures``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from types import ModuleType
from typing import Any

from etid.constants import ENV_FAST
from etid.errors import EtidError
from etid.fitting.result import FitResult
from etid.model.registry import BOUNDS_WIDE
from etid.paths import fits_dir


def fits_folder(compartments: int, bounds: str, base: str | Path | None = None) -> Path:
    """Where the fits of a model and bound kind live: ``fits/`` (two compartments, Table 1),
    ``fits/one/`` (one compartment), with ``wide/`` below either for ``--bounds wide``."""
    folder = Path(base) if base else fits_dir()
    if compartments == 1:
        folder = folder / "one"
    if bounds == BOUNDS_WIDE:
        folder = folder / "wide"
    return folder


def _fit_options(args: argparse.Namespace):
    from etid.fitting.options import FitOptions

    kw = {"compartments": 1 if args.model == "one" else 2, "bounds": args.bounds}
    if args.fast or os.environ.get(ENV_FAST):
        return FitOptions.quick(**kw)
    return FitOptions(**kw)


def _identify_options(args: argparse.Namespace):
    from etid.identify.result import IdentifyOptions

    params = tuple(p.strip() for p in args.params.split(",") if p.strip()) if args.params else ()
    kw: dict[str, Any] = {"params": params, "nuisance": args.nuisance, "pair": args.pair}
    if args.points is not None:
        kw["max_points"] = args.points
    if args.dt is not None:
        kw["dt_exact_s"] = args.dt
    if args.fast or os.environ.get(ENV_FAST):
        return IdentifyOptions.quick(**kw)
    if args.reduced:
        return IdentifyOptions.reduced(**kw)
    return IdentifyOptions(**kw)


def _matching(fit: FitResult, trial: Any, compartments: int, bounds: str) -> bool:
    fo = fit.fit_options
    return (
        fit.data_sha256 == trial.sha256
        and int(fo.get("compartments", 2)) == compartments
        and fo.get("bounds", "table") == bounds
    )


def saved_or_new_fit(
    trial: Any, args: argparse.Namespace, folder: Path, say: Any
) -> tuple[FitResult, Path]:
    """The saved fit of the trial in ``folder`` when it matches the data, model and bounds;
    else a new fit, saved there first."""
    from etid.fitting.batch import fit_and_save, fit_path, single_fit_jobs

    path = fit_path(trial.id, folder)
    compartments = 1 if args.model == "one" else 2
    if path.is_file() and not args.refit:
        fit = FitResult.load(path)
        if _matching(fit, trial, compartments, args.bounds):
            return fit, path
        say(f"{path}: fitted to other data, model or bounds: fitting first")
    else:
        say(f"no saved fit at {path}: fitting first")
    options = _fit_options(args)
    fit, path, _ = fit_and_save(
        trial,
        options,
        out_dir=folder,
        force=True,
        data_dir=args.data_dir,
        verbose=not args.json,  # --json: stdout holds the JSON only
        jobs=single_fit_jobs(args.jobs, options),
    )
    return fit, path


def _trial_for(args: argparse.Namespace, trial_id: str | None = None):
    from etid.data import read_recording
    from etid.trials import load_trial

    if trial_id is not None:
        return load_trial(trial_id, args.data_dir)
    if args.data:
        return read_recording(args.data, rig=args.rig)
    return load_trial(args.trial, args.data_dir)


def _identify_one(
    args: argparse.Namespace,
    fit: Any,
    trial: Any,
    path: Path,
    options: Any,
    figures: ModuleType | None,
    say: Any,
) -> Any:
    """Identify one saved fit (replacing its earlier identification with ``--force``), write
    its figures unless ``--no-figures``; returns the result."""
    from etid.identify.run import identify, identify_path

    out = identify_path(path)
    if args.force and out.is_file():
        out.unlink()
    res = identify(
        fit,
        trial,
        options,
        fit_file=path,
        out=out,
        jobs=args.jobs,
        scheduler=args.scheduler,
        progress=not args.json,
        say=say,
    )
    say(f"wrote {out}")
    if figures is not None and not args.no_figures:
        for p in figures.write_page(res, out.with_suffix("").with_suffix("")):
            say(f"wrote {p}")
    return res


def cmd_identify(args: argparse.Namespace, figures: ModuleType | None = None) -> int:
    """``etid identify``: one trial, every saved fit (``--all``), or the global sensitivity
    analysis (``--sensitivity``)."""
    from etid.identify import across
    from etid.identify.run import summary

    t0 = time.perf_counter()
    quiet = args.json

    def say(msg: str) -> None:
        if not quiet:
            print(msg, flush=True)

    if args.sensitivity:
        return _sensitivity(args, figures, say)
    options = _identify_options(args)
    compartments = 1 if args.model == "one" else 2
    folder = fits_folder(compartments, args.bounds, args.dir)
    if args.all:
        from etid.fitting.batch import select_trials

        items = []
        for tid in select_trials(all_trials=True):
            path = folder / f"{tid}.json"
            if not path.is_file():
                say(f"{tid}: no saved fit in {folder} (etid fit --trial {tid}): skipped")
                continue
            items.append((tid, path))
        if not items:
            raise EtidError(f"no saved fits in {folder}: expected fits/<trial>.json (etid fit)")
        results = []
        for tid, path in items:
            fit = FitResult.load(path)
            results.append(
                _identify_one(args, fit, _trial_for(args, tid), path, options, figures, say)
            )
        table = across.verdict_table(results)
        agreement = across.agreement_table(results)
        if figures is not None and not args.no_figures:
            for p in figures.write_across(results, folder / "analysis" / "identify"):
                say(f"wrote {p}")
        if args.json:
            print(json.dumps([r.machine_summary() for r in results], indent=1))
        else:
            print(across.markdown(table))
            print()
            print(across.markdown(agreement))
        return 0

    if not (args.trial or args.data):
        raise EtidError(
            "identify needs --trial ID, --data FILE (with --rig), --all or --sensitivity"
        )
    trial = _trial_for(args)
    fit, path = saved_or_new_fit(trial, args, folder, say)
    res = _identify_one(args, fit, trial, path, options, figures, say)
    if args.json:
        print(json.dumps(res.machine_summary(time.perf_counter() - t0), indent=1))
    else:
        print(summary(res))
    return 0


def _sensitivity(args: argparse.Namespace, figures: ModuleType | None, say: Any) -> int:
    from etid.identify import sensitivity

    trial_id = args.trial or "tube1_t4"
    trial = _trial_for(args, trial_id) if not args.data else _trial_for(args)
    folder = fits_folder(1 if args.model == "one" else 2, args.bounds, args.dir)
    fit, _ = saved_or_new_fit(trial, args, folder, say)
    n = args.samples or (64 if (args.fast or os.environ.get(ENV_FAST)) else 512)
    res = sensitivity.run(fit, trial, n=n, method=args.method, progress=say)
    out = folder / "analysis" / "sensitivity"
    path = res.save(out.with_suffix(".json"))
    say(f"wrote {path}")
    if figures is not None and not args.no_figures:
        for p in figures.write_sensitivity(res, out):
            say(f"wrote {p}")
    if args.json:
        print(json.dumps(res.table_dict(), indent=1))
    else:
        print(sensitivity.markdown(res))
    return 0


def add_parser(subparsers: Any, figures: ModuleType | None = None) -> argparse.ArgumentParser:
    """The ``identify`` subcommand; ``figures`` is the module that draws the pages
    (``etid.report.figures.identify``)."""
    from etid.cli_common import (
        add_command,
        add_data_dir,
        add_json,
        positive_float,
        positive_int,
        scheduler_address,
    )
    from etid.constants import DEMO_TRIAL

    s = add_command(
        subparsers,
        "identify",
        lambda a: cmd_identify(a, figures),
        help="profile likelihoods, 95 %% intervals, verdicts and trade-offs of a fit",
        description="Profile likelihoods of a saved fit (or of a new one): intervals, "
        "identifiability verdicts and the trade-offs between parameters.",
        examples=[
            "etid identify --trial tube1_t4",
            "etid identify --trial tube1_t4 --json",
            "etid identify --all --reduced",
            "etid identify --sensitivity",
            "etid identify --data F.csv --rig F.toml --bounds wide",
        ],
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument(
        "--trial", metavar="ID", help=f"trial id or alias (etid trials), or '{DEMO_TRIAL}'"
    )
    g.add_argument(
        "--data", metavar="FILE", help="a recording in the lab's CSV format (with --rig)"
    )
    g.add_argument(
        "--all", action="store_true", help="every saved fit, and the across-trials table"
    )
    s.add_argument(
        "--rig", metavar="FILE", help="rig description (.toml/.json) with the known parameters"
    )
    s.add_argument("--model", choices=("one", "two"), default="two", help="compartments")
    s.add_argument("--bounds", choices=("table", "wide"), default="table", help="bounds of the fit")
    s.add_argument("--params", help="comma-separated parameters to profile (default: all free)")
    s.add_argument("--nuisance", action="store_true", help="also profile the nuisance parameters")
    s.add_argument(
        "--pair", action="store_true", help="also the 2-D profile of the most correlated pair"
    )
    s.add_argument("--points", type=positive_int, help="profile points per side (default 14)")
    s.add_argument(
        "--dt",
        type=positive_float,
        metavar="S",
        help="exact simulator step, s (default 5e-05; with --fast: the fit's)",
    )
    s.add_argument("--sensitivity", action="store_true", help="global sensitivity analysis (SALib)")
    s.add_argument(
        "--method", choices=("sobol", "morris"), default="sobol", help="sensitivity method"
    )
    s.add_argument(
        "--samples", type=positive_int, help="base sample size of the sensitivity analysis"
    )
    add_json(s)
    s.add_argument("--fast", action="store_true", help="a quick look: few points")
    s.add_argument(
        "--reduced",
        action="store_true",
        help="fewer, cheaper points, sides stopped past the pointwise threshold (batches)",
    )
    s.add_argument("--force", action="store_true", help="recompute even what is saved")
    s.add_argument("--refit", action="store_true", help="fit first even if a fit is saved")
    s.add_argument(
        "--fits-dir",
        "--dir",
        dest="dir",
        metavar="DIR",
        help="folder of the fits (default: fits/, fits/one/, …/wide/)",
    )
    s.add_argument("--no-figures", action="store_true", help="no page and figures")
    s.add_argument(
        "--jobs", type=positive_int, default=None, help="parallel processes (default: cores)"
    )
    s.add_argument(
        "--scheduler",
        type=scheduler_address,
        help="Dask scheduler address, tcp:// or tls:// (profiles on a cluster you trust)",
    )
    add_data_dir(s)
    s.set_defaults(func=lambda a: cmd_identify(a, figures))
    return s
