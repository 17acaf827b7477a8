"""``simulate``: a parameter set, model options and a time grid meet the exact simulator.

>>> import etid
>>> traj = etid.simulate(etid.parameter_set("demo"), t_end=2.0)
>>> list(traj.columns[:4])
['t', 'L', 'L_dot', 'theta']
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from etid.constants import PRESET_EVTMOD, TRAJECTORY_COLUMNS
from etid.errors import EtidError
from etid.model import exact
from etid.model.options import ModelOptions
from etid.parameter_sets import ParameterSet

DEFAULT_DT = 2.5e-4
DEFAULT_OUTPUT_DT = 2.5e-3
log = logging.getLogger(__name__)

SECONDS_PER_STEP = 4e-8
"""About what one step of the exact simulator takes (benchmarks/results/exact.txt)."""
LONG_RUN_STEPS = 50_000_000
"""Runs with more steps say how long they will take (log, INFO)."""
MAX_STEPS = 2**40
"""Most steps of one run (at 2.5·10⁻⁴ s: 8.7 years of simulated time)."""
MAX_RECORDED_BYTES = 2 * 2**30
"""Most memory the recorded rows of one call may take (2 GiB; a DataFrame copies them once
more): record fewer rows (``record_every``) or simulate a shorter time."""


def as_parameter_set(params: ParameterSet | Mapping[str, float]) -> ParameterSet:
    if isinstance(params, ParameterSet):
        return params
    return ParameterSet(dict(params))


def resolve_options(
    params: ParameterSet, preset: str = PRESET_EVTMOD, options: ModelOptions | None = None
) -> ModelOptions:
    """Explicit options win; otherwise the preset with the set's own structure."""
    return options if options is not None else params.options(preset)


def n_steps_for(t_end: float, dt: float) -> int:
    """Steps of ``dt`` in [0, t_end): ``len(numpy.arange(0, t_end, dt))``, counted without
    building the grid (``ceil(t_end/dt)``, numpy's own formula)."""
    if isinstance(t_end, bool) or not (np.isfinite(t_end) and t_end > 0):
        raise EtidError(f"t_end = {t_end!r}: expected a positive duration in s")
    if isinstance(dt, bool) or not (np.isfinite(dt) and 0 < dt <= 0.05):
        raise EtidError(f"dt = {dt!r}: expected a step in (0, 0.05] s")
    n = math.ceil(float(t_end) / float(dt))
    if n > MAX_STEPS:
        raise EtidError(
            f"t_end = {t_end!r} s at dt = {dt!r} s is {n:.3g} steps: expected at most "
            f"{MAX_STEPS:.3g} (a larger dt or a shorter t_end)"
        )
    if n > LONG_RUN_STEPS:
        log.info(
            "%.3g steps of %g s: about %.2g minutes of computing", n, dt, n * SECONDS_PER_STEP / 60
        )
    return n


def check_memory(n_rows: int, n_runs: int = 1) -> None:
    """Refuse, before allocating, recorded rows that would not fit in
    :data:`MAX_RECORDED_BYTES`."""
    need = n_rows * n_runs * len(TRAJECTORY_COLUMNS) * 8
    if need > MAX_RECORDED_BYTES:
        raise EtidError(
            f"{n_rows * n_runs:,} recorded rows × {len(TRAJECTORY_COLUMNS)} columns need "
            f"{need / 2**30:.3g} GiB, above the limit of {MAX_RECORDED_BYTES / 2**30:g} GiB "
            "(expected fewer rows: a larger dt, a shorter t_end or record_every)"
        )


def _check_finite(rows: np.ndarray, dt: float) -> None:
    """A run that became non-finite is an error, not a table of NaN."""
    bad = ~np.isfinite(rows)
    if bad.any():
        i = int(np.argmax(bad.any(axis=-1).reshape(-1)))
        t = float(rows.reshape(-1, rows.shape[-1])[i, 0])
        raise EtidError(
            f"the simulation became non-finite near t = {t:.4g} s (dt = {dt:g} s): expected a "
            "smaller dt or parameter values nearer the rig's (see `etid params`)"
        )


def _frame(rows: np.ndarray) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=list(TRAJECTORY_COLUMNS))
    df["mode"] = df["mode"].astype(np.int8)
    return df


def simulate(
    params: ParameterSet | Mapping[str, float],
    t_end: float = 8.0,
    dt: float = DEFAULT_DT,
    preset: str = PRESET_EVTMOD,
    *,
    options: ModelOptions | None = None,
    record_every: int | None = None,
    sample_times: Sequence[float] | np.ndarray | None = None,
) -> pd.DataFrame:
    """Run the exact simulator from the seed's initial conditions over [0, t_end).

    Rows hold the state *before* each recorded step's integration (columns
    ``etid.constants.TRAJECTORY_COLUMNS``, SI units, pressures absolute). By default a row
    every 2.5 ms; ``record_every=1`` records every step; ``sample_times`` (s, model time)
    records the steps nearest to those times.
    """
    ps = as_parameter_set(params)
    opts = resolve_options(ps, preset, options)
    n = n_steps_for(t_end, dt)
    rec = recorded_steps(n, dt, record_every, sample_times)
    rows = exact.run(ps.model_vector(), opts, dt, n, rec)
    _check_finite(rows, dt)
    return _frame(rows)


def recorded_steps(
    n_steps: int,
    dt: float,
    record_every: int | None = None,
    sample_times: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    if sample_times is not None:
        t = np.asarray(sample_times, float)
        check_memory(len(t))
        steps = np.clip(np.rint(t / dt).astype(np.int64), 0, n_steps - 1)
        if np.any(np.diff(steps) < 0):
            raise EtidError("sample_times: expected non-decreasing times")
        return steps
    every = record_every or max(1, round(DEFAULT_OUTPUT_DT / dt))
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise EtidError(f"record_every = {record_every!r}: expected an integer ≥ 1")
    check_memory(math.ceil(n_steps / every))
    return np.arange(0, n_steps, every, dtype=np.int64)


def simulate_batch(
    param_sets: Sequence[ParameterSet | Mapping[str, float]],
    t_end: float = 8.0,
    dt: float = DEFAULT_DT,
    preset: str = PRESET_EVTMOD,
    *,
    options: ModelOptions | None = None,
    record_every: int | None = None,
    sample_times: Sequence[float] | np.ndarray | None = None,
) -> list[pd.DataFrame]:
    """Simulate many parameter sets in one parallel call (same options for all)."""
    sets = [as_parameter_set(p) for p in param_sets]
    if not sets:
        return []
    opts = resolve_options(sets[0], preset, options)
    n = n_steps_for(t_end, dt)
    rec = recorded_steps(n, dt, record_every, sample_times)
    check_memory(len(rec), len(sets))
    P = np.stack([s.model_vector() for s in sets])
    out = exact.run_batch(P, opts, dt, n, rec)
    return [_frame(o) for o in out]


def options_summary(options: ModelOptions) -> dict[str, Any]:
    return options.to_dict()
