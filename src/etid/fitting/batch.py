"""Fits of many trials: local processes by default, a Dask cluster on request; resumable.

A trial already fitted with the same data (sha256) and the same fit options (digest) is
skipped unless ``force``; every fit is written atomically when it finishes, so an interrupted
batch loses only the fits in flight.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm.auto import tqdm

from etid.constants import KIND_EVERSION
from etid.errors import EtidError
from etid.fitting.problem import FitOptions
from etid.fitting.result import FitResult
from etid.paths import fits_dir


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


def fit_figure(res: FitResult, trial: Any, stem: Path, data_dir: str | Path | None = None) -> list:
    """``fits/<trial>.png`` (and .svg): data against the exact simulation of the fit, with the
    author's hand-tuned set overlaid (re-expressed in the fit's sensor conventions)."""
    from etid.model.sensors import author_nuisance, reexpress
    from etid.parameter_sets import parameter_set
    from etid.report.figures.six_panel import save_figure, six_panel
    from etid.simulate import simulate

    ps = res.parameter_set()
    nu = res.nuisance
    t_end = res.window_s[1] + 0.01
    sim = simulate(ps, t_end=t_end - nu["t_start"], options=res.options())
    extra = []
    ref = trial.info.reference_set
    if ref is not None and trial.info.kind == KIND_EVERSION:
        group = "2comp" if res.options().compartments == 2 else "1comp"
        try:
            hand = parameter_set(f"{group}/set{ref}", data_dir)
            hsim = simulate(hand, t_end=t_end)
            hnu = author_nuisance(trial.info.campaign, hand["Patm"])
            extra.append((f"hand-tuned {group}/set{ref}", reexpress(hsim, hnu, nu, hand["Patm"])))
        except EtidError:
            pass
    r = res.rmse["exact"]
    title = (
        f"etid fit, exact simulator: RMSE P {r['pressure_kPa']:.2f} kPa, flow "
        f"{r['flow_Lmin']:.2f} L/min, L {r['length_mm']:.1f} mm"
    )
    if "hand_tuned" in res.rmse:
        h = res.rmse["hand_tuned"]
        title += (
            f"  (hand-tuned {h['pressure_kPa']:.2f}, {h['flow_Lmin']:.2f}, {h['length_mm']:.1f})"
        )
    fig, _ = six_panel(
        sim,
        trial,
        ps,
        nu,
        title=title,
        t_max=res.window_s[1],
        sim_label="etid fit (exact)",
        extra_sims=extra,
    )
    return save_figure(fig, stem, formats=("png",), close=True)


def fit_and_save(
    trial: Any,
    options: FitOptions,
    *,
    out_dir: Path | None = None,
    force: bool = False,
    data_dir: str | Path | None = None,
    verbose: bool = False,
) -> tuple[FitResult, Path, bool]:
    """Fit one trial unless already fitted; write ``<trial>.json`` and ``<trial>.png``."""
    from etid.fitting.fit import fit, make_problem

    path = fit_path(trial.id, out_dir)
    if not force and is_current(path, trial.sha256, options):
        return FitResult.load(path), path, True

    def say(msg: str) -> None:
        if verbose:
            print(f"[{trial.id}] {msg}", flush=True)

    res = fit(make_problem(trial, options), progress=say, data_dir=data_dir)
    res.save(path)
    fit_figure(res, trial, path.with_suffix(""), data_dir)
    say(f"wrote {path} and {path.with_suffix('.png')}")
    return res, path, False


def _fit_one(
    trial_id: str, options: dict[str, Any], out_dir: str | None, force: bool, data_dir: str | None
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
        "pressure_kPa": r["pressure_kPa"],
        "flow_Lmin": r["flow_Lmin"],
        "length_mm": r["length_mm"],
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
) -> pd.DataFrame:
    """Fit several trials in parallel (processes, or a Dask cluster at ``scheduler``)."""
    args = [
        (
            tid,
            options.to_dict(),
            str(out_dir) if out_dir else None,
            force,
            str(data_dir) if data_dir else None,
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
