"""Local worker processes for the batches (fits, profiles, candidate refits), one policy.

Workers are spawned (no inherited CasADi or numba state) and ignore SIGINT: Ctrl-C in a
terminal reaches the whole process group, and the main process alone decides what to do.
On Ctrl-C (or any error) in the ``with`` block the workers are terminated at once, not
awaited, and the executor's manager thread is joined, so that nothing prints after the
command's one-line message.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context


def _init(setup: Callable[[], None] | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if setup is not None:
        setup()


def one_numba_thread() -> None:
    """A worker's ``setup`` when the parallelism is over tasks: numba's parallel loops use one
    thread per worker process, so two workers do not each start a thread per core."""
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass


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
