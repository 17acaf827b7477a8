"""Batches (etid.fitting.batch, ``etid fit --all``): a worker failing with any exception marks
its trial failed with a one-line reason and the summary still prints (exit 1); the output
folder is checked before the work; Ctrl-C stops the workers without tracebacks and says what
was saved (exit 130); ``--scheduler`` is checked (address, the [dask] extra)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from etid.cli import main
from etid.errors import EtidError
from etid.fitting import batch
from etid.fitting.batch import SINGLE_FIT_MAX_JOBS, single_fit_jobs
from etid.fitting.options import FitOptions

WORKERS = '''
import os
import time
from pathlib import Path


def worker(trial_id, options, out_dir, force, data_dir, figure=None):
    """Stands in for etid.fitting.batch._fit_one: fits nothing, fails on tube1_t2."""
    if trial_id == "tube1_t2":
        raise ZeroDivisionError("the stand-in cannot fit tube1_t2")
    return {"trial": trial_id, "status": "fitted", "pressure_kPa": 0.5, "message": ""}


def slow(trial_id, options, out_dir, force, data_dir, figure=None):
    """Stands in for a long fit: says it started, then works for a minute (the trial named by
    $ETID_TEST_QUICK, default tube1_t1, returns at once)."""
    Path(out_dir, f"{trial_id}.started").write_text(str(os.getpid()))
    if trial_id == os.environ.get("ETID_TEST_QUICK", "tube1_t1"):
        return {"trial": trial_id, "status": "fitted", "message": ""}
    time.sleep(60)
    return {"trial": trial_id, "status": "fitted", "message": ""}
'''


@pytest.fixture
def workers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A module of stand-in workers that spawned worker processes can import."""
    folder = tmp_path / "mods"
    folder.mkdir()
    (folder / "etid_test_workers.py").write_text(WORKERS)
    monkeypatch.syspath_prepend(str(folder))
    import etid_test_workers

    return etid_test_workers


def test_a_worker_exception_becomes_a_failed_row(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(name, data_dir=None):
        raise ZeroDivisionError("division by zero in the loader")

    monkeypatch.setattr("etid.trials.load_trial", broken)
    row = batch._fit_one("tube1_t2", FitOptions().to_dict(), None, False, None)
    assert row["status"] == "failed" and row["trial"] == "tube1_t2"
    assert row["message"] == "unexpected ZeroDivisionError: division by zero in the loader"


def test_the_summary_prints_when_a_worker_process_raises(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    workers,
) -> None:
    monkeypatch.setattr(batch, "_fit_one", workers.worker)
    code = main(["fit", "--tube", "1", "--out-dir", str(tmp_path / "fits"), "--jobs", "2"])
    out, err = capsys.readouterr()
    assert code == 1
    ids = batch.select_trials(tube=1)
    rows = {line.split()[0]: line for line in out.splitlines()[1:]}
    assert list(rows) == ids  # every trial of tube 1, in order, in the summary
    assert "failed" in rows["tube1_t2"] and "ZeroDivisionError" in rows["tube1_t2"]
    assert all("fitted" in rows[t] for t in ids if t != "tube1_t2")
    assert "Traceback" not in err and "tube1_t2 failed" in err


def test_the_output_folder_is_checked_before_the_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls: list[str] = []
    monkeypatch.setattr(batch, "run_tasks", lambda *a, **k: calls.append("ran") or [])
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(EtidError, match="cannot create the output folder"):
        batch.fit_many(["demo"], FitOptions(), out_dir=blocker / "fits")
    code = main(["fit", "--all", "--out-dir", str(blocker / "fits")])
    err = capsys.readouterr().err
    assert code == 2 and calls == []
    assert err.count("\n") == 1 and "a-file" in err


def test_ctrl_c_stops_the_batch_without_tracebacks(tmp_path: Path, workers) -> None:
    out = tmp_path / "fits"
    # the trial handed out first returns at once, so that one fit is saved when Ctrl-C comes
    quick = batch.longest_first(batch.select_trials(tube=1), FitOptions())[0]
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(Path(workers.__file__).parent)!r})
        import etid_test_workers
        from etid.fitting import batch
        batch._fit_one = etid_test_workers.slow
        from etid.cli import main
        sys.exit(main(["fit", "--tube", "1", "--jobs", "2", "--out-dir", {str(out)!r}]))
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env={**os.environ, "ETID_TEST_QUICK": quick},
    )
    try:
        deadline = time.monotonic() + 90
        while len(list(out.glob("*.started"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(list(out.glob("*.started"))) >= 3, "the workers did not start"
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole group
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("etid: interrupted: 1 fit saved") and quick in last
    assert "not fitted" in last and "run the same command again to resume" in last
    assert quick in stdout  # the summary of what was done


def test_ctrl_c_in_a_pool_stops_its_workers_and_waits_for_its_manager_thread(
    tmp_path: Path, workers, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C inside ``process_pool`` (fits, profiles and candidate refits all use it)
    terminates the workers at once and leaves the executor's manager thread ended, its
    wake-up pipe closed: the interpreter's exit hook (which writes to that pipe unlocked on
    Python ≤ 3.11) cannot race the close and print a traceback. The manager is slowed, as a
    loaded machine does."""
    from concurrent.futures.process import _ExecutorManagerThread, _threads_wakeups

    from etid._pool import process_pool

    closing = _ExecutorManagerThread.join_executor_internals

    def slow_close(self) -> None:
        time.sleep(0.5)
        closing(self)

    monkeypatch.setattr(_ExecutorManagerThread, "join_executor_internals", slow_close)
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt), process_pool(2) as pool:
        for name in ("tube1_t2", "tube1_t3"):  # each works for a minute
            pool.submit(workers.slow, name, None, str(tmp_path), False, None)
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("*.started"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        processes = list(pool._processes.values())
        manager = pool._executor_manager_thread
        wakeup = _threads_wakeups[manager]
        raise KeyboardInterrupt
    assert time.monotonic() - t0 < 30
    assert not any(proc.is_alive() for proc in processes)
    assert not manager.is_alive()
    assert wakeup._closed


def test_scheduler_needs_a_tcp_or_tls_address(capsys: pytest.CaptureFixture[str]) -> None:
    for address in ("1.2.3.4:8786", "http://host:8786", "tcp://"):
        assert main(["fit", "--all", "--scheduler", address]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "tcp://HOST:PORT or tls://HOST:PORT" in err


def test_scheduler_without_the_dask_extra(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    assert main(["fit", "--all", "--scheduler", "tls://scheduler.lab:8786"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'etid[dask]'" in err


def test_the_scheduler_is_for_batches(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fit", "--trial", "demo", "--scheduler", "tcp://localhost:8786"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "runs batches (--all or --tube N)" in err


def test_a_single_fit_runs_in_one_process_per_core_unless_quick() -> None:
    assert single_fit_jobs(3, FitOptions()) == 3
    assert single_fit_jobs(None, FitOptions.quick()) == 1
    n = single_fit_jobs(None, FitOptions())
    assert 1 <= n <= SINGLE_FIT_MAX_JOBS and n == min(SINGLE_FIT_MAX_JOBS, os.cpu_count() or 1)


def test_scheduler_help_says_it_must_be_trusted(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fit", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "must be trusted" in text and "unpickles" in text and "tls://" in text


def test_a_batch_hands_out_the_longest_trials_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The longest fitted window first (ties in the given order, an unreadable trial first);
    the summary keeps the given order."""
    given = ["tube3_t2", "tube1_t3", "no_such_trial", "tube1_t4"]
    assert batch.longest_first(given, FitOptions()) == [
        "no_such_trial",
        "tube1_t4",
        "tube1_t3",
        "tube3_t2",
    ]
    # cut to 3 s, tube1_t3 and tube1_t4 fit as long a window: the given order stays
    assert batch.longest_first(given, FitOptions(t_end_s=3.0))[1:3] == ["tube1_t3", "tube1_t4"]
    handed: list[str] = []

    def run_tasks(tasks, worker, **_kwargs):
        handed.extend(name for name, _ in tasks)
        return [{"trial": name, "status": "fitted", "message": ""} for name in reversed(handed)]

    monkeypatch.setattr(batch, "run_tasks", run_tasks)
    summary = batch.fit_many(given, FitOptions(), out_dir=tmp_path)
    assert handed == ["no_such_trial", "tube1_t4", "tube1_t3", "tube3_t2"]
    assert list(summary["trial"]) == given
