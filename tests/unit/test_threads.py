"""One thread per worker process for numba and for the BLAS under numpy
(:func:`etid._pool.one_thread_each`), and BLAS in one thread during a fit
(:func:`etid._pool.serial_blas`): threaded OpenBLAS in two processes side by side made
CMA-ES's forced fits more than twice as slow
(``benchmarks/probe_blas_threads.py``)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from threadpoolctl import threadpool_info

from etid._pool import one_thread_each, process_pool, serial_blas
from etid.fitting import batch
from etid.fitting import fit as fit_module
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem
from etid.trials import load_trial


def _blas_threads(info: list[dict]) -> list[int]:
    """Threads of each BLAS loaded (numpy's, and SciPy's where it has its own)."""
    return [lib["num_threads"] for lib in info if lib["user_api"] == "blas"]


def _one_each(threads: list[int]) -> bool:
    return bool(threads) and set(threads) == {1}


@pytest.mark.parametrize("setup", [one_thread_each, batch._worker_setup])
def test_pool_workers_run_numba_and_blas_in_one_thread(setup) -> None:
    with process_pool(1, setup) as pool:
        info = pool.submit(threadpool_info).result()
        n_numba = pool.submit(numba.get_num_threads).result()
    assert _one_each(_blas_threads(info))
    assert n_numba == 1


def test_serial_blas_limits_this_process_within_its_block_only() -> None:
    np.ones(2) @ np.ones(2)  # the BLAS is loaded
    before = _blas_threads(threadpool_info())
    with serial_blas():
        assert _one_each(_blas_threads(threadpool_info()))
    assert _blas_threads(threadpool_info()) == before


class _StopError(Exception):
    pass


def test_a_fit_runs_its_search_with_one_blas_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[list[int]] = []

    def run_fit(*_args, **_kwargs):
        seen.append(_blas_threads(threadpool_info()))
        raise _StopError

    monkeypatch.setattr(fit_module, "run_fit", run_fit)
    problem = make_problem(load_trial("demo"), FitOptions.quick())
    with pytest.raises(_StopError):
        fit_module.fit(problem)
    assert len(seen) == 1 and _one_each(seen[0])
