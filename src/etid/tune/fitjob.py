"""The fits of "Fit from here" in a worker process: the page stays responsive, a fit can stop.

The worker is a fresh interpreter (``python -m etid.tune.fitjob``): it reads a pickled
:class:`~etid.tune._etid.FitJobSpec` on stdin, runs :func:`etid.tune._etid.run_fit_job` and
writes its progress lines, then its result or its error, as tagged JSON lines on stdout. A
reader thread puts them on a queue; the page polls :meth:`FitJob.poll` from a periodic
callback. (A subprocess rather than ``multiprocessing``: nothing of the server's process —
its threads, its ``__main__`` — is copied or re-imported.)
"""

from __future__ import annotations

import json
import math
import pickle
import queue
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import IO, Any

from etid.tune._etid import FitJobSpec

TAG = "@@etid-tune@@ "
"""Prefix of the worker's messages on stdout (anything else the fit prints is ignored)."""
PROGRESS, DONE, FAILED = "progress", "done", "failed"
RUNNING, FINISHED, ERROR, STOPPED = "running", "finished", "error", "stopped"


def _send(out: IO[str], kind: str, payload: Any) -> None:
    out.write(TAG + json.dumps({"kind": kind, "payload": payload}) + "\n")
    out.flush()


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def worker_main() -> int:
    """The worker: spec from stdin, messages to stdout."""
    from etid.tune._etid import EtidError, run_fit_job

    out = sys.stdout
    try:
        spec = pickle.load(sys.stdin.buffer)
        result = run_fit_job(spec, lambda line: _send(out, PROGRESS, str(line)))
        _send(out, DONE, _jsonable(result))
    except EtidError as exc:
        _send(out, FAILED, str(exc))
    except Exception as exc:  # a failed fit is reported on the page, not lost
        _send(out, FAILED, f"{type(exc).__name__}: {exc}")
    return 0


@dataclass
class FitJob:
    """One fit in a worker process; :meth:`poll` collects what it has said so far."""

    spec: FitJobSpec
    state: str = RUNNING
    lines: list[str] = field(default_factory=list)
    result: dict[str, Any] | None = None
    error: str | None = None
    started: float = field(default_factory=time.perf_counter)
    ended: float | None = None

    def __post_init__(self) -> None:
        self._messages: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._stderr: deque[str] = deque(maxlen=5)
        self._process = subprocess.Popen(
            [sys.executable, "-m", "etid.tune.fitjob"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        assert self._process.stdin is not None
        self._process.stdin.buffer.write(pickle.dumps(self.spec))
        self._process.stdin.close()
        self._readers = [
            threading.Thread(target=self._read_stdout, daemon=True),
            threading.Thread(target=self._read_stderr, daemon=True),
        ]
        for t in self._readers:
            t.start()

    def _read_stdout(self) -> None:
        assert self._process.stdout is not None
        for line in self._process.stdout:
            if line.startswith(TAG):
                try:
                    msg = json.loads(line[len(TAG) :])
                    self._messages.put((msg["kind"], msg["payload"]))
                except (ValueError, KeyError):
                    continue

    def _read_stderr(self) -> None:
        assert self._process.stderr is not None
        for line in self._process.stderr:
            if line.strip():
                self._stderr.append(line.strip())

    @property
    def elapsed_s(self) -> float:
        return (self.ended or time.perf_counter()) - self.started

    @property
    def fraction(self) -> float:
        """Progress 0–1 from the fit's progress lines (capped below 1 until it is done)."""
        if self.state == FINISHED:
            return 1.0
        return min(0.95, len(self.lines) / max(1, self.spec.expected_messages + 1))

    def _drain(self) -> str:
        while self.state == RUNNING:
            try:
                kind, payload = self._messages.get_nowait()
            except queue.Empty:
                break
            if kind == PROGRESS:
                self.lines.append(str(payload))
            elif kind == DONE:
                self.result = payload
                self._finish(FINISHED)
            else:
                self.error = str(payload)
                self._finish(ERROR)
        return self.state

    def poll(self) -> str:
        """Take what the worker sent; returns the state (running, finished, error, stopped)."""
        if self._drain() != RUNNING:
            return self.state
        if self._process.poll() is not None:
            for t in self._readers:
                t.join(2)
            if self._drain() == RUNNING:
                detail = "; ".join(self._stderr) or "no message"
                self.error = f"the fit's process ended (exit {self._process.returncode}): {detail}"
                self._finish(ERROR)
        return self.state

    def wait(self, timeout_s: float) -> str:
        """Poll until the fit ends or ``timeout_s`` passes (for scripts and tests)."""
        end = time.perf_counter() + timeout_s
        while self.poll() == RUNNING and time.perf_counter() < end:
            time.sleep(0.05)
        return self.state

    def stop(self) -> None:
        """End the worker process."""
        if self.state == RUNNING:
            self._process.terminate()
            self._finish(STOPPED)

    def _finish(self, state: str) -> None:
        self.state = state
        self.ended = time.perf_counter()
        try:
            self._process.wait(5)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait(5)
        for t in self._readers:
            t.join(2)
        for pipe in (self._process.stdout, self._process.stderr):
            if pipe is not None:
                pipe.close()


if __name__ == "__main__":
    sys.exit(worker_main())
