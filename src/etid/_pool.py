"""Local worker processes for the batches (fits, profiles, candidate refits) and for the
independent runs inside one fit, one policy.

Workers are spawned (no inherited CasADi or numba state) and ignore SIGINT: Ctrl-C in a
terminal reaches the whole process group, and the main process alone decides what to do.
On Ctrl-C (or any error) in the ``with`` block the workers are terminated at once, not
awaited, and the executor's manager thread is joined, so that nothing prints after the
command's one-line message.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context
from typing import Any, Generic, TypeVar

from threadpoolctl import threadpool_limits

R = TypeVar("R")


def _init(setup: Callable[[], None] | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if setup is not None:
        setup()


def one_thread_each() -> None:
    """A worker's ``setup`` when the parallelism is over tasks: numba's parallel loops and the
    BLAS under numpy's linear algebra (:func:`serial_blas`) use one thread per worker process,
    so two workers do not each start a thread per core."""
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass
    serial_blas()


def serial_blas() -> threadpool_limits:
    """Limit the BLAS under numpy (OpenBLAS) to one thread, in this process; as a context
    manager, for the ``with`` block only. The global search's CMA-ES updates its covariance
    with small eigendecompositions (a few tens of coordinates) once per generation; threaded,
    OpenBLAS's idle threads spin and take the core from the other process of a batch: one
    tube1_t4 forced fit (``forced_refine``) took 5.1 s alone, 11.1–11.8 s with two such
    processes side by side, and 4.4–4.9 s side by side with one thread each, the same J to
    the last digit (``python benchmarks/probe_blas_threads.py``)."""
    import numpy  # noqa: F401  (only a BLAS already loaded can be limited)

    return threadpool_limits(limits=1, user_api="blas")


@contextmanager
def process_pool(
    n_workers: int, setup: Callable[[], None] | None = None
) -> Iterator[ProcessPoolExecutor]:
    """A pool of ``n_workers`` spawned processes, each running ``setup()`` (a module-level
    function) first. Leaving the block normally waits for the work; leaving it by an
    exception (Ctrl-C) stops the workers now (:func:`stop`) and re-raises."""
    pool = ProcessPoolExecutor(
        max_workers=n_workers, mp_context=get_context("spawn"), initializer=_init, initargs=(setup,)
    )
    try:
        yield pool
    except BaseException:
        stop(pool)
        raise
    pool.shutdown(wait=True)


def stop(pool: ProcessPoolExecutor) -> None:
    """Stop a pool's workers now and wait until the executor's manager thread has ended.

    The executor has no public way to (Python 3.14 adds ``terminate_workers``): its worker
    processes are terminated. The manager thread then sees them gone and closes its wake-up
    pipe; it is joined because Python ≤ 3.11 writes to that pipe at exit without a lock, and
    a close racing the exit printed "OSError: Bad file descriptor" with a traceback.
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        proc.terminate()
    for proc in processes:
        proc.join(timeout=10)
    if manager is not None:
        manager.join(timeout=10)


class Tasks:
    """Independent tasks of one job, run in this process or in a pool of worker processes.

    The results are the same either way: every task is a module-level function of its
    arguments alone (its own seed among them), and the results come back in the order of the
    arguments. Here, a task runs when its result is asked for; in a pool, when it is handed
    over, and meanwhile this process goes on.
    """

    def __init__(self, pool: ProcessPoolExecutor | None = None, workers: int = 1) -> None:
        self.pool = pool
        self.workers = workers if pool is not None else 1
        """Worker processes of the pool (1: none, here)."""

    @property
    def serial(self) -> bool:
        return self.pool is None

    def start(self, fn: Callable[..., R], *args: Any) -> Started[R]:
        """``fn(*args)``, started now in a pool (here: when its ``result()`` is asked for)."""
        if self.pool is None:
            return Deferred(fn, args)
        return self.pool.submit(fn, *args)

    def map(self, fn: Callable[..., R], args: Sequence[tuple[Any, ...]]) -> list[R]:
        """``[fn(*a) for a in args]``."""
        started = [self.start(fn, *a) for a in args]
        return [f.result() for f in started]

    def until(
        self,
        fn: Callable[..., R],
        args: Sequence[tuple[Any, ...]],
        done: Callable[[list[R]], bool],
        first: int = 0,
    ) -> list[R]:
        """The results of ``fn(*a)`` in order, stopping before the first task for which
        ``done(results so far)`` holds: the loop ``for a in args: if done(out): break;
        out.append(fn(*a))``. In a pool the ``first`` tasks (those the condition cannot stop)
        start at once, the others one after the other, so that no work past the stop is
        started."""
        out: list[R] = []
        started: dict[int, Started[R]] = {}
        if self.pool is not None:
            started = {i: self.start(fn, *args[i]) for i in range(min(first, len(args)))}
        try:
            for i, a in enumerate(args):
                if done(out):
                    break
                task = started.pop(i, None) or self.start(fn, *a)
                out.append(task.result())
        finally:
            for task in started.values():
                task.cancel()
        return out


class Deferred(Generic[R]):
    """A task of :class:`Tasks` without a pool: run when its result is first asked for."""

    def __init__(self, fn: Callable[..., R], args: tuple[Any, ...]) -> None:
        self.fn, self.args = fn, args
        self.value: list[R] = []

    def result(self) -> R:
        if not self.value:
            self.value.append(self.fn(*self.args))
        return self.value[0]

    def cancel(self) -> bool:
        return not self.value


def default_jobs(limit: int, jobs: int | None = None) -> int:
    """Workers for at most ``limit`` tasks at a time: ``jobs``, else one per core; never more
    than ``limit``, at least one."""
    return max(1, min(jobs or (os.cpu_count() or 1), limit))


@contextmanager
def tasks(jobs: int) -> Iterator[Tasks]:
    """:class:`Tasks` in this process (``jobs`` = 1) or in a pool of ``jobs`` workers (numba
    and BLAS with one thread each, :func:`one_thread_each`)."""
    if jobs <= 1:
        yield Tasks()
        return
    with process_pool(jobs, one_thread_each) as pool:
        yield Tasks(pool, jobs)


Started = Future[R] | Deferred[R]
"""A task handed to :meth:`Tasks.start`: ``result()`` waits for (or computes) its value."""
