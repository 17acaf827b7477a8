"""Exact hybrid simulator: the seed's discrete-time model (eq. 22), compiled with numba.

One step of ``dt`` (semi-implicit Euler, as in the seed and the reference code):

1. pressures of the compartments from their moles and volumes (eqs. 5, 28, 29);
2. thresholds at the current length (eq. 19 with taper and crossover lock, or eq. 20);
3. mode transition on the drive pressure — the previous step's (reference) or the current
   one (seed) — with the reference's four-state table or the seed's independent eqs. 19, 21;
4. flows (eqs. 14, 30, 31), forces (eqs. 6, 7, 16, 17), inner mass, crumple length (eq. 18);
5. accelerations of the active mode (eqs. 8–13); the row for this step is recorded here;
6. integration: L̇ ← max(0, L̇ + L̈·dt), L ← L + L̇·dt, the reel, N ← N + Ṅ·dt, and the tube
   volume by πR(L)²·ΔL (eq. 23).

All physics comes from :mod:`etid.model.physics` (bound with the exact primitives); this file
holds only the stepping and the mode logic.
"""

from __future__ import annotations

import hashlib
import logging
import sys
import types
from pathlib import Path

import numba
import numpy as np
from numba.np.unsafe.ndarray import to_fixed_tuple

from etid.constants import Mode
from etid.model import backend, physics
from etid.model.backend import bind
from etid.model.options import ModelOptions
from etid.model.registry import MODEL_NAMES

N_PARAMETERS = len(MODEL_NAMES)

FASTMATH = {"arcp", "contract"}
"""Reciprocals of loop-constant divisors and fused multiply-adds only (results agree with the
reference to rounding); no reassociation, so comparisons at the thresholds stay exact."""

ph = bind(wrap=numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy"))

# ---- recorded columns (etid.constants.TRAJECTORY_COLUMNS) --------------------------------------
(
    C_T,
    C_L,
    C_LDOT,
    C_TH,
    C_THDOT,
    C_LC,
    C_MODE,
    C_P1,
    C_P2,
    C_PSENS,
    C_FS,
    C_FT,
    C_V1,
    C_V2,
    C_VET,
    C_N,
    C_PBA,
    C_PST,
    C_FEVER,
    C_FDRAG,
    C_FBRAKE,
    C_FNET,
    N_COLUMNS,
) = range(23)


GT, GS, ST, SS = (
    int(Mode.GROWING_TAUT),
    int(Mode.GROWING_SLACK),
    int(Mode.STUCK_TAUT),
    int(Mode.STUCK_SLACK),
)


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _transition(mode, lo, hi, slack_exists, no_slack, reference_table):
    """Next mode. Reference: the four-state table of the author's code (its sequential ifs
    resolved); independent: eq. 19 for GROWING/STUCK and eq. 21 for TAUT/SLACK."""
    if reference_table:
        if mode == GT:
            if slack_exists:
                return GS
            if lo:
                return ST
            return GT
        if mode == GS:
            if no_slack:
                return GT
            if lo:
                return SS
            return GS
        if mode == ST:
            if slack_exists:
                return SS
            if hi:
                return GT
            return ST
        if hi:
            return GS
        return SS
    growing = mode == GT or mode == GS
    if hi:
        growing = True
    elif lo:
        growing = False
    if growing:
        return GS if slack_exists else GT
    return SS if slack_exists else ST


NO_SCHEDULE = np.zeros(0, dtype=np.int64)
"""The empty mode schedule: the thresholds decide GROWING and STUCK (eq. 19)."""


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _run(p_array, o, L_tab, R_tab, dt, n_steps, rec_steps, out, toggles, release):
    """Simulate ``n_steps`` steps; write the rows of ``rec_steps`` (sorted) into ``out``.

    ``p_array``: model parameters (``etid.model.registry.PARAM`` order); ``o``: encoded options
    (:class:`~etid.model.options.OptionVector`); ``toggles``: a mode schedule, the sorted steps
    at which the tip is switched between STUCK (from the start) and GROWING whatever the
    thresholds say, from step ``release`` on (before it, and with no toggles, the thresholds
    decide)."""
    # the parameters as a tuple: values the compiler knows are not written by the loop (an array
    # might alias ``out``), so everything computed from them alone is hoisted out of the loop
    p = to_fixed_tuple(p_array, N_PARAMETERS)
    two = o.compartments == 2
    r, R0, L_max = p[ph.PARAM.rReel], p[ph.PARAM.ET_radius], p[ph.PARAM.Lmax]
    slope = p[ph.PARAM.radius_slope_per_m]
    payout = o.payout_ratio
    frozen = o.reel_frozen_when_stuck
    reference_table = o.transition_table == ph.CODE_REFERENCE_TABLE

    # ---- initial conditions (section 2.1) -----------------------------------------------------
    L, L_dot, theta, theta_dot, N1, N2, V_et = ph.initial_state(p, o, L_tab, R_tab)
    mode = ST
    x_prev = p[ph.PARAM.Patm]  # the reference starts its switching memory at atmosphere
    if o.switching == ph.CODE_FORCE_SWITCHING:
        x_prev = 0.0
    Lc_prev = 0.0
    scheduled = len(toggles) > 0
    n_toggled = 0

    j = 0
    n_rec = len(rec_steps)
    next_rec = rec_steps[0] if n_rec > 0 else -1
    for k in range(n_steps):
        # 1.–4. the model at this state: pressures, thresholds, flows, forces, accelerations
        a = ph.algebra(k * dt, L, L_dot, theta, theta_dot, N1, N2, V_et, p, o, L_tab, R_tab)

        # mode transition on the switching variable: the previous step's (reference) or this
        # step's (seed), with the reference's four-state table or the seed's eqs. 19 and 21
        x = x_prev if o.switch_on_previous_pressure else a.x_switch
        lo = x < a.x_stuck
        hi = x > a.x_breakaway
        if scheduled:  # the mode schedule overrides the thresholds
            while n_toggled < len(toggles) and toggles[n_toggled] <= k:
                n_toggled += 1
            if k >= release:
                hi = n_toggled % 2 == 1
                lo = not hi
        slack_exists = a.crumple_excess > o.slack_threshold_m
        mode = _transition(
            mode, lo, hi, slack_exists, Lc_prev < o.slack_threshold_m, reference_table
        )

        # 5. accelerations of the active mode (eqs. 8–13)
        theta_ddot = 0.0
        if mode == GT:
            L_ddot = a.a_taut
            if frozen:  # reference: the reel is locked to the tube while growing taut
                theta_dot = ph.reel_rate_taut(L_dot, payout, r)
                theta = payout * L / r
        elif mode == GS:
            L_ddot = a.a_slack
            theta_ddot = a.theta_ddot_brake
        else:
            L_ddot = a.a_stuck
            theta_ddot = a.theta_ddot_brake

        if k == next_rec:
            row = out[j]
            row[C_T] = k * dt
            row[C_L] = L
            row[C_LDOT] = L_dot
            row[C_TH] = theta
            row[C_THDOT] = theta_dot
            row[C_LC] = a.Lc
            row[C_MODE] = mode
            row[C_P1] = a.P_C1
            row[C_P2] = a.P_C2
            row[C_PSENS] = a.P_sensor
            row[C_FS] = a.f_source
            row[C_FT] = a.f_T
            row[C_V1] = a.V_C1
            row[C_V2] = a.V_C2
            row[C_VET] = V_et
            row[C_N] = N1 + N2
            row[C_PBA] = a.P_breakaway
            row[C_PST] = a.P_stuck
            row[C_FEVER] = a.F_ever
            row[C_FDRAG] = a.F_drag
            row[C_FBRAKE] = a.F_brake
            row[C_FNET] = a.F_ever - a.F_drag - a.F_brake
            j += 1
            while j < n_rec and rec_steps[j] == k:  # repeated sample steps
                out[j, :] = out[j - 1, :]
                j += 1
            next_rec = rec_steps[j] if j < n_rec else -1

        # 6. integrate (eq. 22)
        if mode == GS and a.F_drag > a.F_end:
            # SLACK: a few grams of tubing against the viscous drag (time constant ≲ 1 ms, below
            # dt): the viscous term is taken implicitly so that the step stays stable
            c_v = a.c_viscous
            m_s = o.slack_mass_coeff * a.M_T
            L_dot = (L_dot + dt * (L_ddot + c_v * L_dot / m_s)) / (1.0 + dt * c_v / m_s)
        else:
            L_dot = L_dot + L_ddot * dt
        if L_dot < 0.0:
            L_dot = 0.0
        L_new = L + L_dot * dt
        if not frozen:
            if mode == GT:
                theta_dot = ph.reel_rate_taut(L_dot, payout, r)
            else:
                theta_dot = theta_dot + theta_ddot * dt
                if theta_dot < 0.0:
                    theta_dot = 0.0
            theta = theta + theta_dot * dt
        N1 = N1 + a.N1_dot * dt
        if two:
            N2 = N2 + a.N2_dot * dt
        dL = L_new - L
        if dL > 0.0:  # eq. 23, with R at the new length as in the reference
            R_new = ph.tube_radius(L_new, R0, L_max, o.radius_profile, L_tab, R_tab, slope)
            V_et = V_et + ph.tube_volume_rate(ph.area(R_new), dL)
        L = L_new
        x_prev = a.x_switch
        Lc_prev = a.Lc
    return j


@numba.njit(parallel=True, cache=True, fastmath=FASTMATH, error_model="numpy")
def _run_batch(P, o, L_tab, R_tab, dt, n_steps, rec_steps, out):
    for i in numba.prange(P.shape[0]):
        _run(P[i], o, L_tab, R_tab, dt, n_steps, rec_steps, out[i], NO_SCHEDULE, 0)


@numba.njit(parallel=True, cache=True, fastmath=FASTMATH, error_model="numpy")
def _run_batch_each(P, o, L_tab, R_tab, dt, n_steps, rec_steps, out, T, release):
    """As :func:`_run_batch`, each set with its own recorded steps (row i of ``rec_steps``),
    number of steps (``n_steps[i]``) and mode schedule (row i of ``T``, or none, from step
    ``release[i]`` on)."""
    for i in numba.prange(P.shape[0]):
        _run(P[i], o, L_tab, R_tab, dt, n_steps[i], rec_steps[i], out[i], T[i], release[i])


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _run_serial_each(P, o, L_tab, R_tab, dt, n_steps, rec_steps, out, T, release):
    """:func:`_run_batch_each` in the calling thread (small batches: starting the parallel
    workers costs more than the runs)."""
    for i in range(P.shape[0]):
        _run(P[i], o, L_tab, R_tab, dt, n_steps[i], rec_steps[i], out[i], T[i], release[i])


def _model_fingerprint() -> str:
    """Digest of every source file compiled into the kernels (numba's cache checks only the
    file that defines a kernel, not the physics inlined into it) and of the constants frozen
    into them: the parameter positions (``PARAM``), the options' fields and choice codes."""
    from etid import constants
    from etid.model import options, registry

    h = hashlib.sha256(numba.__version__.encode())
    for mod in (physics, backend, options, registry, constants, sys.modules[__name__]):
        h.update(Path(mod.__file__).read_bytes())
    h.update(repr(registry.MODEL_NAMES).encode())
    return h.hexdigest()


def _drop_stale_cache() -> None:
    """Flush the kernels' numba cache when the physics changed since it was written."""
    cache = getattr(_run, "_cache", None)
    path = getattr(cache, "_cache_path", None)
    if not path:
        return
    stamp = Path(path) / "etid-model.sha256"
    fingerprint = _FINGERPRINT
    try:
        if stamp.read_text() == fingerprint:
            return
    except OSError:
        pass
    for kernel in (_run, _run_batch, _run_batch_each, _run_serial_each, _transition):
        kernel._cache.flush()
    for stale in Path(path).glob(f"*{_FOR}*"):  # specialised kernels of older physics
        try:
            stale.unlink(missing_ok=True)
        except OSError:  # a cache we may not write: numba recompiles under the new names
            break
    try:
        stamp.write_text(fingerprint)
    except OSError:
        return


_FINGERPRINT = _model_fingerprint()
_FOR = "_for_options_"
"""Marks the specialised kernels' names (and their files in numba's cache)."""
_drop_stale_cache()


# ---- kernels specialised to one set of model options --------------------------------------------
def _run_specialised(p, o, L_tab, R_tab, dt, n, rec, out, toggles, release):
    """:func:`_run` with the options frozen: ``OPTIONS`` and ``_run_inline`` are globals bound
    per set of options (:func:`_specialised`); the argument ``o`` is ignored (it is the same)."""
    frozen = OPTIONS  # noqa: F821
    return _run_inline(p, frozen, L_tab, R_tab, dt, n, rec, out, toggles, release)  # noqa: F821


_SPECIALISED: dict[tuple, tuple] = {}


def _specialised(o) -> tuple:
    """The kernels (single run, serial batch, parallel batch) compiled for the encoded options
    ``o`` as constants, so that the compiler folds every option's branch: the same code and
    physics as the generic kernels, a quarter to a third less time per run on the May trials
    (``benchmarks/probe_kernel_options.py``), equal to them to rounding
    (the folded branches contract and hoist a few operations differently). Each is cached on
    disk under a name holding a digest of the options and of the physics (numba's cache tells
    functions apart by name only), so it is compiled once per machine per set of options."""
    key = tuple(o)
    if key not in _SPECIALISED:
        digest = hashlib.sha256(f"{key!r} {_FINGERPRINT}".encode()).hexdigest()[:16]

        def jit(f, name: str, g: dict, **flags):
            copy = types.FunctionType(f.__code__, g, name)
            copy.__qualname__ = f"{name}{_FOR}{digest}"
            return numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **flags)(copy)

        generic = _run.py_func
        inline = numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")(
            types.FunctionType(generic.__code__, generic.__globals__, "_run_inline")
        )
        run_one = jit(
            _run_specialised,
            "_run",
            {**globals(), "_run_inline": inline, "OPTIONS": o},
        )
        batch = {"_run": run_one}
        serial = jit(_run_serial_each.py_func, "_run_serial_each", {**globals(), **batch})
        parallel = jit(
            _run_batch_each.py_func, "_run_batch_each", {**globals(), **batch}, parallel=True
        )
        _SPECIALISED[key] = (run_one, serial, parallel)
    return _SPECIALISED[key]


def run(
    p: np.ndarray,
    options: ModelOptions,
    dt: float,
    n_steps: int,
    rec_steps: np.ndarray,
    specialised: bool = False,
) -> np.ndarray:
    """Run one parameter vector (``MODEL_NAMES`` order); rows at the sorted ``rec_steps``.

    ``specialised``: with the kernel compiled for these options (:func:`_specialised`; equal to
    the generic one to rounding, faster, compiled once per machine per set of options)."""
    rec = np.ascontiguousarray(rec_steps, dtype=np.int64)
    out = np.zeros((len(rec), N_COLUMNS))
    L_tab, R_tab = options.radius_arrays()
    o = options.encoded()
    kernel = _specialised(o)[0] if specialised else _run
    _announce_compile(kernel)
    kernel(
        np.ascontiguousarray(p, float),
        o,
        L_tab,
        R_tab,
        float(dt),
        int(n_steps),
        rec,
        out,
        NO_SCHEDULE,
        0,
    )
    return out


PARALLEL_MIN_SETS = 64
"""Batches with per-set recorded steps run in parallel from this many sets on."""


def run_batch(
    P: np.ndarray,
    options: ModelOptions,
    dt: float,
    n_steps: int | np.ndarray,
    rec_steps: np.ndarray,
    schedules: np.ndarray | None = None,
    release: np.ndarray | None = None,
    specialised: bool = False,
) -> np.ndarray:
    """Run many parameter vectors (rows of ``P``) in parallel: shape (n_sets, n_rec, N_COLUMNS).

    ``rec_steps`` is one sorted vector of steps for every set, or a 2-D array with one row per
    set (each set recording only its own samples, e.g. for its own start time; ``n_steps``
    may then be one count per set). Only the recorded rows are written, so a batch costs
    about what its steps cost. ``schedules`` (n_sets × n_toggles, sorted steps): each set's
    mode schedule, the steps at which the tip is switched between STUCK (from the start) and
    GROWING regardless of its thresholds (a teacher-forced run, see
    :mod:`etid.fitting.events`), from the step ``release[i]`` on (default 0: throughout;
    before it the thresholds decide). ``specialised``: as in :func:`run` (the kernels with
    per-set rows only: one vector of steps is given to every set)."""
    P = np.ascontiguousarray(np.atleast_2d(P), float)
    rec = np.ascontiguousarray(rec_steps, dtype=np.int64)
    L_tab, R_tab = options.radius_arrays()
    o = options.encoded()
    if rec.ndim == 2 or schedules is not None or specialised:
        if rec.ndim == 1:
            rec = np.ascontiguousarray(np.broadcast_to(rec, (P.shape[0], len(rec))))
        if rec.shape[0] != P.shape[0]:
            raise ValueError(f"rec_steps has {rec.shape[0]} rows for {P.shape[0]} sets")
        n = np.ascontiguousarray(np.broadcast_to(n_steps, (P.shape[0],)), dtype=np.int64)
        T = np.zeros((P.shape[0], 0), np.int64) if schedules is None else schedules
        T = np.ascontiguousarray(T, dtype=np.int64)
        if T.ndim != 2 or T.shape[0] != P.shape[0]:
            raise ValueError(f"schedules: expected {P.shape[0]} rows of toggle steps")
        R = np.zeros(P.shape[0], np.int64) if release is None else release
        R = np.ascontiguousarray(np.broadcast_to(R, (P.shape[0],)), dtype=np.int64)
        out = np.zeros((P.shape[0], rec.shape[1], N_COLUMNS))
        parallel = P.shape[0] >= PARALLEL_MIN_SETS
        if specialised:
            kernel = _specialised(o)[2 if parallel else 1]
        else:
            kernel = _run_batch_each if parallel else _run_serial_each
        _announce_compile(kernel)
        kernel(P, o, L_tab, R_tab, float(dt), n, rec, out, T, R)
        return out
    out = np.zeros((P.shape[0], len(rec), N_COLUMNS))
    _announce_compile(_run_batch)
    _run_batch(P, o, L_tab, R_tab, float(dt), int(n_steps), rec, out)
    return out


OUTPUT_COLUMNS = {"P_sensor": C_PSENS, "f_source": C_FS, "L": C_L, "L_dot": C_LDOT}
"""Columns of the model outputs the sensors read (:data:`etid.model.sensors.OUTPUTS`)."""


def outputs(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The sensed model outputs of simulator rows (last axis: columns)."""
    return {name: rows[..., c] for name, c in OUTPUT_COLUMNS.items()}


log = logging.getLogger(__name__)
_announced: set[str] = set()


def _announce_compile(kernel) -> None:
    """Say on stderr (log, INFO) that numba compiles a kernel, when its disk cache is cold:
    the first run after an install or a change of the physics waits for it."""
    name = kernel.py_func.__qualname__
    if name in _announced or kernel.signatures:
        return
    _announced.add(name)
    cache = getattr(kernel, "_cache", None)
    try:
        cold = not cache._cache_file._load_index()
    except Exception:  # numba's cache internals: no message rather than a wrong one
        return
    if cold:
        base, _, digest = name.partition(_FOR)
        log.info(
            "compiling the exact simulator's %s kernel%s with numba (10–20 s, once: it is "
            "cached in %s)",
            base.lstrip("_"),
            f" for these model options ({digest})" if digest else "",
            getattr(cache, "_cache_path", "numba's cache folder"),
        )
