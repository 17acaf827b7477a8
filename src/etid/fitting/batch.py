"""Fits of many trials: local processes by default, a Dask cluster on request; resumable.

A trial already fitted with the same data (sha256) and the same fit options (digest) is
skipped unless ``force``; every fit is written atomically when it finishes, so an interrupted
batch loses only the fits in flight.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm.auto import tqdm

from etid.constants import KIND_EVERSION
from etid.errors import EtidError
from etid.fitting.options import FitOptions
from etid.fitting.result import FitResult
from etid.paths import fits_dir

FigureWriter = Callable[[FitResult, Any, Path, "str | Path | None"], list]
"""Writes the figure of a fit: (result, trial, file stem, data folder) → paths written
(:func:`etid.report.figures.fit.fit_figure`)."""


def select_trials(all_trials: bool = False, tube: int | None = None) -> list[str]:
    """Eversion trials of the manifest: all of them, or those of one tube (May and July)."""
    from etid.data import load_manifest

    ids = [
        tid
        for tid, info in load_manifest().items()
        if info.kind == KIND_EVERSION and (all_trials or info.tube == tube)
    ]
    if not ids:
        raise EtidError(f"no eversion trials of tube {tube}: expected 1, 2 or 3")
    return ids


def fit_path(trial_id: str, out_dir: Path | None = None) -> Path:
    return (out_dir or fits_dir()) / f"{trial_id}.json"


def is_current(path: Path, sha256: str, options: FitOptions) -> bool:
    """True when ``path`` holds a fit of the same data with the same options."""
    if not path.is_file():
        return False
    try:
        d = json.loads(path.read_text())
        saved = FitOptions.from_dict(d["fit_options"])
    except (OSError, ValueError, KeyError, TypeError, EtidError):
        return False
    return d.get("data_sha256") == sha256 and saved.digest() == options.digest()


def fit_and_save(
    trial: Any,
    options: FitOptions,
    *,
    out_dir: Path | None = None,
    force: bool = False,
    data_dir: str | Path | None = None,
    verbose: bool = False,
    figure: FigureWriter | None = None,
) -> tuple[FitResult, Path, bool]:
    """Fit one trial unless already fitted; write ``<trial>.json`` (and, with ``figure``, its
    figure)."""
    from etid.fitting.fit import fit
    from etid.fitting.problem import make_problem

    path = fit_path(trial.id, out_dir)
    if not force and is_current(path, trial.sha256, options):
        return FitResult.load(path), path, True

    def say(msg: str) -> None:
        if verbose:
            print(f"[{trial.id}] {msg}", flush=True)

    res = fit(make_problem(trial, options), progress=say, data_dir=data_dir)
    if figure is not None:  # the figure first: a result on disk means its outputs are complete
        figure(res, trial, path.with_suffix(""), data_dir)
    res.save(path)
    say(f"wrote {path}" + (f" and {path.with_suffix('.png')}" if figure else ""))
    return res, path, False


def _fit_one(
    trial_id: str,
    options: dict[str, Any],
    out_dir: str | None,
    force: bool,
    data_dir: str | None,
    figure: FigureWriter | None = None,
) -> dict[str, Any]:
    """Worker: fit one trial (runs in a separate process or on a Dask worker)."""
    from etid.trials import load_trial

    t0 = time.perf_counter()
    try:
        trial = load_trial(trial_id, data_dir)
        res, path, skipped = fit_and_save(
            trial,
            FitOptions.from_dict(options),
            out_dir=Path(out_dir) if out_dir else None,
            force=force,
            data_dir=data_dir,
            figure=figure,
        )
    except EtidError as exc:
        return {
            "trial": trial_id,
            "status": "failed",
            "message": str(exc),
            "wall_time_s": time.perf_counter() - t0,
        }
    r = res.rmse["exact"]
    return {
        "trial": trial_id,
        "status": "skipped" if skipped else "fitted",
        "pressure_kPa": r.pressure_kPa,
        "flow_Lmin": r.flow_Lmin,
        "length_mm": r.length_mm,
        "wall_time_s": res.wall_time_s,
        "file": str(path),
        "message": "",
    }


def fit_many(
    trial_ids: Sequence[str],
    options: FitOptions,
    *,
    out_dir: Path | None = None,
    force: bool = False,
    jobs: int | None = None,
    scheduler: str | None = None,
    data_dir: str | Path | None = None,
    progress: bool = True,
    figure: FigureWriter | None = None,
) -> pd.DataFrame:
    """Fit several trials in parallel (processes, or a Dask cluster at ``scheduler``)."""
    args = [
        (
            tid,
            options.to_dict(),
            str(out_dir) if out_dir else None,
            force,
            str(data_dir) if data_dir else None,
            figure,
        )
        for tid in trial_ids
    ]
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(args), desc="etid fit", unit="trial", disable=not progress)
    if scheduler:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        with Client(scheduler) as client:
            futures = [client.submit(_fit_one, *a, pure=False) for a in args]
            for fut in dask_completed(futures):
                rows.append(fut.result())
                bar.update()
    else:
        n = jobs or max(1, min(len(args), os.cpu_count() or 1))
        with ProcessPoolExecutor(max_workers=n, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(_fit_one, *a) for a in args]
            for fut in as_completed(futures):
                rows.append(fut.result())
                bar.update()
    bar.close()
    order = {tid: i for i, tid in enumerate(trial_ids)}
    return (
        pd.DataFrame(rows).sort_values("trial", key=lambda s: s.map(order)).reset_index(drop=True)
    )
