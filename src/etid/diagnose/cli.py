"""``etid diagnose``: where the gap lies, which effect causes it, how far it shrinks.

``--trial ID`` (or ``--data FILE --rig RIG``) diagnoses one trial and writes
``fits/<trial>.diagnose.json`` (and, when the command line passes a figure writer, its figure
page); ``--all`` every eversion trial, resumable (a trial already diagnosed with the same data
and settings is skipped unless ``--force``), on local processes or a Dask cluster
(``--scheduler``); ``--json`` prints the machine summary; ``--benchmark`` checks the diagnosis
on synthetic trials whose effect is withheld.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from etid.constants import ENV_FAST, KIND_EVERSION
from etid.diagnose.effects import LIBRARY, effect
from etid.diagnose.result import DiagnoseResult
from etid.diagnose.run import Settings, diagnose
from etid.diagnose.spec import parse_known
from etid.errors import EtidError
from etid.paths import fits_dir

FigureWriter = Callable[[DiagnoseResult, Any, Path], list]
"""Writes a diagnosis's figure page: (result, trial, file stem) → paths written."""


def add_parser(subparsers: Any, figure: FigureWriter | None = None) -> argparse.ArgumentParser:
    """The ``diagnose`` subcommand (``figure``: the report layer's figure writer)."""
    from etid.cli_common import add_command, add_data_dir, add_json, scheduler_address

    s = add_command(
        subparsers,
        "diagnose",
        lambda args: cmd_diagnose(args, figure),
        help="diagnose the sim-to-real gap: where it lies, which unmodelled effect, how far "
        "it shrinks",
        examples=[
            "etid diagnose --trial tube1_t4",
            "etid diagnose --data my_run.csv --rig my_rig.toml --json",
            "etid diagnose --trial tube1_t4 --known flow_gain=0.097",
            "etid diagnose --all --jobs 2",
            "etid diagnose --benchmark --seed 1",
        ],
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument("--trial", metavar="ID", help="trial id or alias (etid trials)")
    g.add_argument(
        "--data", metavar="FILE", help="a recording in the lab's CSV format (with --rig)"
    )
    g.add_argument("--all", action="store_true", help="every recorded eversion trial")
    g.add_argument(
        "--benchmark", action="store_true", help="check on synthetic trials with withheld effects"
    )
    g.add_argument("--summary", action="store_true", help="a markdown table of the saved diagnoses")
    s.add_argument(
        "--rig", metavar="FILE", help="rig description (.toml/.json) with the known parameters"
    )
    add_json(s)
    s.add_argument(
        "--known",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="declare an effect known, e.g. --known flow_gain=0.097 (SI units)",
    )
    s.add_argument(
        "--baseline",
        action="append",
        default=[],
        metavar="EFFECT",
        help=f"start from the baseline with this effect ({', '.join(LIBRARY)})",
    )
    s.add_argument(
        "--candidates", help="comma-separated effect ids to consider (default: the whole library)"
    )
    s.add_argument("--seed", type=int, default=0, help="random seed of the searches and benchmark")
    s.add_argument("--jobs", type=int, default=None, help="parallel processes")
    s.add_argument(
        "--scheduler",
        type=scheduler_address,
        help="Dask scheduler address, tcp:// or tls:// (--all on a cluster you trust)",
    )
    s.add_argument("--t-end", type=float, default=8.0, help="window end, s")
    s.add_argument("--fast", action="store_true", help="smaller searches (a quick look)")
    s.add_argument("--force", action="store_true", help="diagnose again even if current")
    s.add_argument("--out-dir", metavar="DIR", help="where results go (default: fits/)")
    add_data_dir(s)
    s.add_argument("--per-effect", type=int, default=1, help="benchmark trials per effect")
    s.add_argument("--controls", type=int, default=4, help="benchmark trials with no effect")
    s.set_defaults(func=lambda args: cmd_diagnose(args, figure))
    return s


def settings_of(args: argparse.Namespace) -> Settings:
    kw = {"t_end_s": args.t_end, "seed": args.seed, "jobs": args.jobs}
    if args.fast or os.environ.get(ENV_FAST):
        return Settings.fast(**kw)
    return Settings(**kw)


def digest(trial_sha: str, settings: Settings, known: dict, baseline: list) -> str:
    """What decides whether a saved diagnosis is current."""
    d = asdict(settings)
    d.pop("progress_bar", None)
    d.pop("jobs", None)
    body = json.dumps([trial_sha, d, known, baseline], sort_keys=True)
    return hashlib.sha256(body.encode()).hexdigest()[:16]


def result_path(trial_id: str, out_dir: Path | None) -> Path:
    return (out_dir or fits_dir()) / f"{trial_id}.diagnose.json"


def sibling_of(trial_id: str) -> str | None:
    """Another eversion trial of the same tube and campaign (the held-out trial)."""
    from etid.data import load_manifest

    m = load_manifest()
    info = m.get(trial_id)
    if info is None:
        return None
    same = [
        tid
        for tid, i in m.items()
        if i.kind == KIND_EVERSION and i.campaign == info.campaign and i.tube == info.tube
    ]
    if len(same) < 2 or trial_id not in same:
        return None
    return same[(same.index(trial_id) + 1) % len(same)]


def diagnose_one(
    trial: Any,
    settings: Settings,
    known: dict[str, float],
    baseline: list[str],
    out_dir: Path | None,
    force: bool,
    data_dir: str | None,
    figure: FigureWriter | None,
    verbose: bool = True,
    candidates: list[str] | None = None,
) -> tuple[DiagnoseResult, Path, bool]:
    """Diagnose one trial unless a current result exists; write the result (and figure)."""
    from etid.trials import load_trial

    path = result_path(trial.id, out_dir)
    key = digest(trial.sha256, settings, known, [*baseline, "|", *(candidates or [])])
    if not force and path.is_file():
        try:
            old = DiagnoseResult.load(path)
            if old.settings.get("digest") == key:
                return old, path, True
        except EtidError:
            pass
    sib_id = sibling_of(trial.id)
    sibling = load_trial(sib_id, data_dir) if sib_id else None

    def say(msg: str) -> None:
        if verbose:
            print(f"[{trial.id}] {msg}", file=sys.stderr, flush=True)

    res = diagnose(
        trial, settings, known, baseline, sibling=sibling, progress=say, candidates=candidates
    )
    res.settings["digest"] = key
    res.settings["held_out_trial"] = sib_id
    path.parent.mkdir(parents=True, exist_ok=True)
    if figure is not None:
        for p in figure(res, trial, path.with_suffix("")):
            say(f"wrote {p}")
    res.save(path)
    say(f"wrote {path}")
    return res, path, False


def _job(args: tuple) -> dict[str, Any]:
    tid, settings, known, baseline, out_dir, force, data_dir, figure = args
    from etid.trials import load_trial

    try:
        trial = load_trial(tid, data_dir)
        res, _, skipped = diagnose_one(
            trial, settings, known, baseline, out_dir, force, data_dir, figure, verbose=False
        )
    except EtidError as exc:
        return {"trial": tid, "status": "failed", "verdict": "", "message": str(exc)}
    return {
        "trial": tid,
        "status": "skipped" if skipped else "diagnosed",
        "verdict": res.verdict,
        "selected": ", ".join(s["effect"] for s in res.selected),
        "wall_time_s": round(res.wall_time_s, 1),
    }


def cmd_diagnose(args: argparse.Namespace, figure: FigureWriter | None = None) -> int:
    known = parse_known(args.known)
    for b in args.baseline:
        effect(b)
    settings = settings_of(args)
    out_dir = Path(args.out_dir) if args.out_dir else None
    if args.benchmark:
        return _benchmark(args, settings, out_dir)
    if args.summary:
        from etid.diagnose.summary import markdown, summary_table

        print(markdown(summary_table(out_dir or fits_dir())))
        return 0
    if args.all:
        return _all(args, settings, known, out_dir, figure)
    trial = _load(args)
    settings = Settings(**{**asdict(settings), "progress_bar": True})
    res, path, skipped = diagnose_one(
        trial,
        settings,
        known,
        list(args.baseline),
        out_dir,
        args.force,
        args.data_dir,
        figure,
        candidates=_candidates(args),
    )
    if skipped:
        print(
            f"{path}: already diagnosed with the same data and settings (--force redoes it)",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps(res.summary(), indent=1, default=float))
    else:
        print(res.text())
    return 0


def _candidates(args: argparse.Namespace) -> list[str] | None:
    if not getattr(args, "candidates", None):
        return None
    ids = [c.strip() for c in args.candidates.split(",") if c.strip()]
    for c in ids:
        effect(c)
    return ids


def _load(args: argparse.Namespace):
    from etid.data import read_recording
    from etid.trials import load_trial

    if args.data:
        return read_recording(args.data, rig=args.rig)
    if args.trial:
        return load_trial(args.trial, args.data_dir)
    raise EtidError("diagnose needs --trial ID, --data FILE (with --rig), --all or --benchmark")


def _all(args, settings: Settings, known, out_dir, figure) -> int:
    import pandas as pd
    from tqdm.auto import tqdm

    from etid.fitting.batch import select_trials

    ids = select_trials(all_trials=True)
    # trials one after the other, each with its candidates in parallel (a trial's refits
    # fill the cores); on a cluster, trials in parallel
    jobs = [
        (tid, settings, known, list(args.baseline), out_dir, args.force, args.data_dir, figure)
        for tid in ids
    ]
    rows = []
    bar = tqdm(total=len(jobs), desc="etid diagnose", unit="trial", file=sys.stderr)
    if args.scheduler:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        with Client(args.scheduler) as client:
            futs = [client.submit(_job, j, pure=False) for j in jobs]
            for f in dask_completed(futs):
                rows.append(f.result())
                bar.update()
    else:
        for j in jobs:
            rows.append(_job(j))
            bar.update()
    bar.close()
    df = pd.DataFrame(rows)
    print(df.to_string(index=False))
    return 0 if (df["status"] != "failed").all() else 1


def _benchmark(args, settings: Settings, out_dir: Path | None) -> int:
    from etid.diagnose.benchmark import DURATION_S, run_benchmark

    folder = (out_dir or fits_dir() / "benchmark") / f"diagnose-seed{args.seed}"
    settings = Settings(**{**asdict(settings), "t_end_s": DURATION_S, "transfer": False})
    out = run_benchmark(
        folder,
        seed=args.seed,
        settings=settings,
        per_effect=args.per_effect,
        controls=args.controls,
        progress=lambda m: print(m, file=sys.stderr, flush=True),
    )
    print(benchmark_text(out["summary"]))
    if args.json:
        print(json.dumps(out["summary"], indent=1, default=float))
    return 0


def benchmark_text(summary: dict[str, Any]) -> str:
    """The benchmark's summary: rates and the confusion matrix (rows: true, columns: named)."""
    import pandas as pd

    conf = pd.DataFrame(summary["confusion"]).fillna(0).astype(int)
    lines = [
        f"cases {summary['n_cases']}: top-1 in the library {summary['top1_library']:.0%}, "
        f"false alarms {summary['false_alarms']:.0%} (an effect named on a control: "
        f"{summary['control_named_effect']:.0%}), outside effects unexplained "
        f"{summary['outside_unexplained']:.0%} "
        f"(located right {summary['outside_located_right']:.0%})",
        f"median |magnitude error| {summary['median_abs_magnitude_error']:.1%}, median best "
        f"shrink ×{summary['median_best_shrink']:.2f}, "
        f"median wall {summary['median_wall_time_s']:.0f} s",
        "confusion (rows: true effect, columns: named):",
        conf.to_string(),
    ]
    return "\n".join(lines)
