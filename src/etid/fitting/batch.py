"""Fits of many trials: local processes by default, a Dask cluster on request; resumable.

A trial is skipped unless ``force`` when its saved fit is *current*: the same data (sha256),
the same fit options (digest), the same code (etid version and git commit) and every output
present (the JSON and, when a figure is made, its PNG). A saved fit edited by hand (its
checksum no longer matches) or unreadable is refitted with a warning, one without a checksum
(written by an older etid) is refitted. A saved fit of another
kind (model options, bounds or budget: :meth:`FitOptions.kind`) is never replaced silently:
that needs ``force`` (the command line puts each kind in its own folder,
:func:`out_dir_for`).

Every fit is written atomically when it finishes, its figure first and its JSON last, so an
interrupted batch loses only the fits in flight. A worker that fails, for any reason, marks
its trial failed with a one-line reason; the others go on. Ctrl-C stops the workers without
their tracebacks and raises :class:`BatchInterrupted` with the rows of what was done. The
trials are handed out longest first (:func:`longest_first`); the summary keeps their order.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, as_completed
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm.auto import tqdm

from etid._io import check_writable, code_version, read_json
from etid._pool import default_jobs, one_thread_each, process_pool
from etid.constants import KIND_EVERSION
from etid.errors import EtidError
from etid.fitting.options import FitOptions
from etid.fitting.result import FitResult
from etid.paths import fits_dir

log = logging.getLogger(__name__)

FigureWriter = Callable[[FitResult, Any, Path, "str | Path | None"], list]
"""Writes the figure of a fit: (result, trial, file stem, data folder) → paths written
(:func:`etid.report.figures.fit.fit_figure`)."""

FIGURE_SUFFIX = ".png"
"""The figure every fit with a figure writer leaves beside its JSON."""


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C during a batch: ``rows`` are the trials finished (and saved) before it."""

    def __init__(self, rows: list[dict[str, Any]], pending: list[str]) -> None:
        super().__init__("interrupted")
        self.rows = rows
        self.pending = pending


SINGLE_FIT_MAX_JOBS = 4
"""Worker processes worth giving a single fit: it has at most four independent tasks at a
time (its multiple-shooting starts)."""


def single_fit_jobs(jobs: int | None, options: FitOptions) -> int:
    """Worker processes of a single fit (``etid fit --trial``, a fit before an
    identification): ``jobs``, else one per core (at most :data:`SINGLE_FIT_MAX_JOBS`) for
    the full budget and none for a quick look (its few seconds of work would not pay for
    starting them)."""
    if jobs is not None:
        return jobs
    return 1 if options.is_quick else default_jobs(SINGLE_FIT_MAX_JOBS)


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


def out_dir_for(options: FitOptions, root: Path | None = None) -> Path:
    """Where fits of ``options``' kind go under ``root`` (default ``fits/``): the root for the
    default kind, ``<root>/<variant>/`` otherwise (``fits/one/``, ``fits/wide-fast/``)."""
    root = root or fits_dir()
    variant = options.variant()
    return root / variant if variant else root


def _kind_difference(saved: FitOptions, options: FitOptions) -> str:
    a, b = saved.kind(), options.kind()
    return ", ".join(f"{k} {a[k]} → {b[k]}" for k in a if a[k] != b[k])


def _code_difference(saved: dict[str, Any]) -> str:
    now = code_version()
    keys = ("etid_version", "git_commit", "git_dirty")
    if now.get("git_commit") is None or saved.get("git_commit") is None:
        keys = ("etid_version",)
    diff = [f"{k} {saved.get(k)} → {now.get(k)}" for k in keys if saved.get(k) != now.get(k)]
    return ", ".join(diff)


def fit_status(
    path: Path, sha256: str, options: FitOptions, outputs: Sequence[str] = ()
) -> tuple[bool, str]:
    """(current, why not) for the saved fit at ``path``: current when it holds a fit of the
    same data, options and code, and the ``outputs`` suffixes beside it exist.

    Raises:
        EtidError: ``path`` holds a fit of another kind (it must not be replaced silently).
    """
    if not path.is_file():
        return False, "not fitted yet"
    try:
        doc = read_json(path, FitResult.WHAT)
        saved = FitResult.from_dict(doc, str(path))
        saved_options = FitOptions.from_dict(saved.fit_options)
    except EtidError as exc:
        log.warning("%s; refitting", exc)
        return False, "the saved file could not be used"
    if saved_options.kind() != options.kind():
        raise EtidError(
            f"{path}: holds a fit of another kind ({_kind_difference(saved_options, options)}); "
            "fits of each kind belong in their own folder (etid fit puts them in "
            "fits/<variant>/): pass another --out-dir, or --force to replace it"
        )
    if saved.data_sha256 != sha256:
        return False, "the data changed"
    if saved_options.digest() != options.digest():
        changed = [k for k, v in options.to_dict().items() if saved_options.to_dict().get(k) != v]
        return False, "other fit options (" + ", ".join(changed) + ")"
    code = _code_difference(saved.version)
    if code:
        return False, f"other code ({code})"
    if "content_sha256" not in doc:
        return False, "no checksum (written by an older etid: its content cannot be verified)"
    missing = [path.with_suffix(s).name for s in outputs if not path.with_suffix(s).is_file()]
    if missing:
        return False, "missing " + ", ".join(missing)
    return True, ""


def is_current(path: Path, sha256: str, options: FitOptions) -> bool:
    """True when ``path`` holds a fit of the same data, options and code (see
    :func:`fit_status`); a fit of another kind is not current."""
    try:
        return fit_status(path, sha256, options)[0]
    except EtidError:
        return False


def fit_and_save(
    trial: Any,
    options: FitOptions,
    *,
    out_dir: Path | None = None,
    force: bool = False,
    data_dir: str | Path | None = None,
    verbose: bool = False,
    figure: FigureWriter | None = None,
    progress: Callable[[str], None] | None = None,
    jobs: int = 1,
) -> tuple[FitResult, Path, bool]:
    """Fit one trial unless its saved fit is current (:func:`fit_status`); write
    ``<out_dir>/<trial>.json`` and, with ``figure``, its figure (the figure first, the JSON
    last). ``progress`` receives one line per step (``verbose``: printed). ``jobs``: worker
    processes for the fit's independent starts and runs (:func:`etid.fitting.fit.fit`).

    Returns:
        (result, path of the JSON, skipped).

    Raises:
        EtidError: bad input, an output folder that cannot be written (checked before the
            fit), or a saved fit of another kind at the path without ``force``.
    """
    from etid.fitting.fit import fit
    from etid.fitting.problem import make_problem

    path = check_writable(fit_path(trial.id, out_dir))
    say = progress or (print if verbose else (lambda _: None))
    outputs = (FIGURE_SUFFIX,) if figure is not None else ()
    if not force:
        current, why = fit_status(path, trial.sha256, options, outputs)
        if current:
            return FitResult.load(path), path, True
        if path.is_file():
            say(f"[{trial.id}] refitting {path}: {why}")

    def step(msg: str) -> None:
        say(f"[{trial.id}] {msg}")

    res = fit(make_problem(trial, options), progress=step, data_dir=data_dir, jobs=jobs)
    if figure is not None:  # the figure first: a result on disk means its outputs are complete
        figure(res, trial, path.with_suffix(""), data_dir)
    res.save(path)
    step(f"wrote {path}" + (f" and {path.with_suffix(FIGURE_SUFFIX).name}" if figure else ""))
    return res, path, False


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _fit_one(
    trial_id: str,
    options: dict[str, Any],
    out_dir: str | None,
    force: bool,
    data_dir: str | None,
    figure: FigureWriter | None = None,
) -> dict[str, Any]:
    """Worker: fit one trial (runs in a separate process or on a Dask worker). Never raises:
    a failure of any kind is the trial's ``failed`` row with a one-line reason."""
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
        r = res.rmse["exact"]
    except EtidError as exc:
        return failed_row(trial_id, str(exc), time.perf_counter() - t0)
    except Exception as exc:  # a bug or the environment: the batch goes on
        return failed_row(trial_id, f"unexpected {_one_line(exc)}", time.perf_counter() - t0)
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


def failed_row(trial_id: str, message: str, wall_time_s: float = float("nan")) -> dict[str, Any]:
    return {
        "trial": trial_id,
        "status": "failed",
        "message": message,
        "wall_time_s": wall_time_s,
    }


def _worker_setup() -> None:
    """Local workers log warnings as the command line does, and run numba and BLAS in one
    thread each (:func:`etid._pool.one_thread_each`: the parallelism is over trials)."""
    from etid.cli_common import configure_logging

    configure_logging(quiet=True)
    one_thread_each()


def run_tasks(
    tasks: Sequence[tuple[str, tuple[Any, ...]]],
    worker: Callable[..., dict[str, Any]],
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    label: str = "etid",
) -> list[dict[str, Any]]:
    """Run ``worker(*args)`` for each ``(name, args)`` task in parallel (local processes, or
    the Dask scheduler at ``scheduler``) and return its rows, one per task. A worker that
    crashes gives its task a failed row; Ctrl-C raises :class:`BatchInterrupted`.

    ``worker`` must be importable by the workers (a module-level function) and return a dict
    with at least ``trial`` and ``status``.
    """
    rows: list[dict[str, Any]] = []
    names = [name for name, _ in tasks]
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise EtidError(f"jobs = {jobs!r}: expected an integer ≥ 1")
    bar = tqdm(total=len(tasks), desc=label, unit="trial", disable=not progress)

    def collect(name: str, fut: Any) -> None:
        try:
            rows.append(fut.result())
        except Exception as exc:  # the worker process died, or Dask lost it
            rows.append(failed_row(name, f"worker failed: {_one_line(exc)}"))
        bar.update()

    try:
        if scheduler:
            _run_dask(tasks, worker, scheduler, collect, rows, names)
        else:
            n = jobs or default_jobs(len(tasks))
            with process_pool(n, _worker_setup) as pool:
                futures: dict[Future, str] = {
                    pool.submit(worker, *args): name for name, args in tasks
                }
                for fut in as_completed(futures):
                    collect(futures[fut], fut)
    except KeyboardInterrupt:
        bar.close()
        done = {r.get("trial") for r in rows}
        raise BatchInterrupted(rows, [n for n in names if n not in done]) from None
    bar.close()
    return rows


def _run_dask(tasks, worker, scheduler, collect, rows, names) -> None:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise EtidError(
            "--scheduler needs Dask's distributed scheduler: pip install 'etid[dask]'"
        ) from None
    try:
        client = Client(scheduler, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise EtidError(
            f"{scheduler}: cannot reach the Dask scheduler ({_one_line(exc)})"
        ) from None
    with client:
        futures = {client.submit(worker, *args, pure=False): name for name, args in tasks}
        try:
            for fut in dask_completed(list(futures)):
                collect(futures[fut], fut)
        except KeyboardInterrupt:
            client.cancel(list(futures))
            raise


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
    """Fit several trials in parallel (processes, or a Dask cluster at ``scheduler``).

    The output folder's writability is checked before any work. Returns one row per trial
    (``trial``, ``status`` fitted/skipped/failed, RMSE, ``wall_time_s``, ``file``,
    ``message``), in the order of ``trial_ids``.

    Raises:
        EtidError: the output folder cannot be written, or the scheduler cannot be reached.
        BatchInterrupted: Ctrl-C (its ``rows`` are the trials done, saved).
    """
    check_writable(fit_path("x", out_dir))
    tasks = [
        (
            tid,
            (
                tid,
                options.to_dict(),
                str(out_dir) if out_dir else None,
                force,
                str(data_dir) if data_dir else None,
                figure,
            ),
        )
        for tid in longest_first(trial_ids, options, data_dir)
    ]
    rows = run_tasks(
        tasks, _fit_one, jobs=jobs, scheduler=scheduler, progress=progress, label="etid fit"
    )
    return summary_frame(rows, trial_ids)


def longest_first(
    trial_ids: Sequence[str], options: FitOptions, data_dir: str | Path | None = None
) -> list[str]:
    """The trials in the order a batch hands them out: the longest fitted window first (a
    fit's work grows with the time it simulates, to the window's end), ties in the given
    order, so that the last fits to start are short ones and no process waits long for the
    others at the end. A trial that cannot be read goes first: its failed row is immediate.
    The recordings' warnings are not logged here: the worker that fits the trial logs them."""
    from etid.trials import load_trial

    def window_s(tid: str) -> float:
        try:
            trial = load_trial(tid, data_dir)
        except Exception:  # reported by the worker, with its reason
            return math.inf
        return min(trial.t_end_s, options.t_end_s)

    data_log = logging.getLogger("etid.data")
    level = data_log.level
    data_log.setLevel(logging.ERROR)
    try:
        duration = {tid: window_s(tid) for tid in trial_ids}
    finally:
        data_log.setLevel(level)
    return sorted(trial_ids, key=lambda tid: -duration[tid])


def summary_frame(rows: list[dict[str, Any]], order: Sequence[str]) -> pd.DataFrame:
    """Rows of a batch as a table in the order of ``order``."""
    index = {tid: i for i, tid in enumerate(order)}
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=["trial", "status", "message"])
    return df.sort_values("trial", key=lambda s: s.map(index)).reset_index(drop=True)
