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
import sys
from pathlib import Path

import numba
import numpy as np

from etid.constants import SPLIT_SUPPLY_LINE, SWITCH_FORCE, Mode
from etid.model import backend, physics
from etid.model.backend import bind
from etid.model.options import TABLE_REFERENCE, ModelOptions
from etid.params import MODEL_INDEX

FASTMATH = {"arcp", "contract"}
"""Reciprocals of loop-constant divisors and fused multiply-adds only (results agree with the
reference to rounding); no reassociation, so comparisons at the thresholds stay exact."""

ph = bind(wrap=numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy"))

# ---- parameter vector indices (etid.params.MODEL_INDEX) ----------------------------------------
_I = MODEL_INDEX
I_R0, I_RREEL, I_J, I_VH = _I["ET_radius"], _I["rReel"], _I["J"], _I["Vhousing"]
I_MPM, I_PATM, I_RT, I_NPM = _I["et_MPM"], _I["Patm"], _I["RT"], _I["moles_per_m3"]
I_ALPHA, I_VSUP, I_RPM = _I["alpha_stop"], _I["Vsupply_fraction"], _I["ET_Res_per_m"]
I_F1, I_F2, I_DF = _I["F_halt0"], _I["F_break0"], _I["dF1dL"]
I_LMAX, I_TAU, I_RATIO = _I["Lmax"], _I["Tau_coulomb"], _I["ET_Res_ratio"]
I_K2, I_K1, I_PBA, I_PH = _I["K2drag"], _I["Kdrag"], _I["PBA_static"], _I["PHalt_dyn"]
I_PS, I_RS, I_TAPER = _I["Psource"], _I["Rsource"], _I["threshold_taper"]

# ---- option vector indices ---------------------------------------------------------------------
(
    O_TWO_COMP,
    O_SPLIT_SUPPLY,
    O_SWITCH_FORCE,
    O_PROFILE,
    O_PAYOUT,
    O_MASS_EXTRA,
    O_MASS_MIN,
    O_TAUT_A,
    O_TAUT_B,
    O_SLACK_C,
    O_BRAKE_SLACK,
    O_GAUGE,
    O_END_N,
    O_END_HALF,
    O_SWITCH_PREV,
    O_TABLE_REF,
    O_SLACK_EPS,
    O_L0,
    O_REEL_FROZEN,
    O_LOCK,
    O_RES_SPLIT,
    O_N0_QUIRK,
    N_OPTIONS,
) = range(23)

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


def encode_options(o: ModelOptions) -> np.ndarray:
    """ModelOptions as the float vector the compiled kernel reads."""
    v = np.zeros(N_OPTIONS)
    v[O_TWO_COMP] = o.compartments == 2
    v[O_SPLIT_SUPPLY] = o.split == SPLIT_SUPPLY_LINE
    v[O_SWITCH_FORCE] = o.switching == SWITCH_FORCE
    v[O_PROFILE] = physics.PROFILE_CODES[o.radius_profile]
    v[O_PAYOUT] = o.payout_ratio
    v[O_MASS_EXTRA] = o.inner_mass_extra_m
    v[O_MASS_MIN] = o.inner_mass_min_kg
    v[O_TAUT_A], v[O_TAUT_B] = o.taut_mass_coeffs
    v[O_SLACK_C] = o.slack_mass_coeff
    v[O_BRAKE_SLACK] = o.brake_when_slack
    v[O_GAUGE] = o.gauge_drive
    v[O_END_N] = o.end_stop_exponent
    v[O_END_HALF] = o.end_stop_half_gauge
    v[O_SWITCH_PREV] = o.switch_on_previous_pressure
    v[O_TABLE_REF] = o.transition_table == TABLE_REFERENCE
    v[O_SLACK_EPS] = o.slack_threshold_m
    v[O_L0] = o.L0_m
    v[O_REEL_FROZEN] = o.reel_frozen_when_stuck
    v[O_LOCK] = o.threshold_lock_fraction
    v[O_RES_SPLIT] = o.resistance_split
    v[O_N0_QUIRK] = o.initial_moles_exclude_supply_line
    return v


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


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _run(p, o, L_tab, R_tab, dt, n_steps, rec_steps, out):
    """Simulate ``n_steps`` steps; write the rows of ``rec_steps`` (sorted) into ``out``."""
    R0, r, J, V_h, m_per_m = p[I_R0], p[I_RREEL], p[I_J], p[I_VH], p[I_MPM]
    P_atm, RT, n_per_m3, alpha = p[I_PATM], p[I_RT], p[I_NPM], p[I_ALPHA]
    f_sup, R_per_m, L_max, tau = p[I_VSUP], p[I_RPM], p[I_LMAX], p[I_TAU]
    ratio, K2, K1, PBA, PH = p[I_RATIO], p[I_K2], p[I_K1], p[I_PBA], p[I_PH]
    P_s, R_s, taper = p[I_PS], p[I_RS], p[I_TAPER]
    F1_0, F2_0, dF1dL = p[I_F1], p[I_F2], p[I_DF]

    two = o[O_TWO_COMP] > 0.5
    split_sup = o[O_SPLIT_SUPPLY] > 0.5
    force_switch = o[O_SWITCH_FORCE] > 0.5
    profile = int(o[O_PROFILE])
    payout, m_extra, m_min = o[O_PAYOUT], o[O_MASS_EXTRA], o[O_MASS_MIN]
    a_taut, b_taut, c_slack = o[O_TAUT_A], o[O_TAUT_B], o[O_SLACK_C]
    brake_slack = o[O_BRAKE_SLACK] > 0.5
    gauge = o[O_GAUGE] > 0.5
    end_n, end_half = o[O_END_N], o[O_END_HALF] > 0.5
    end_n_int = int(end_n) if end_n == int(end_n) and end_n >= 0 else -1
    switch_prev = o[O_SWITCH_PREV] > 0.5
    ref_table = o[O_TABLE_REF] > 0.5
    slack_eps, L0 = o[O_SLACK_EPS], o[O_L0]
    frozen = o[O_REEL_FROZEN] > 0.5
    lock = o[O_LOCK]
    res_split = o[O_RES_SPLIT] > 0.5
    n0_quirk = o[O_N0_QUIRK] > 0.5

    # ---- initial conditions (section 2.1) -----------------------------------------------------
    L = L0
    L_dot = 0.0
    theta = 0.0
    theta_dot = 0.0
    V_et = L0 * ph.area(ph.radius(0.0, R0, L_max, profile, L_tab, R_tab))
    V1, V2 = ph.compartment_volumes(V_h, V_et, f_sup, split_sup)
    if two:
        N1 = ph.moles(P_atm, RT, V1)
        N2 = ph.moles(P_atm, RT, V2)
    else:
        V_n0 = V_h + V_et if n0_quirk else V1 + V2
        N1 = ph.moles(P_atm, RT, V_n0)
        N2 = 0.0
    mode = ST
    drive_prev = P_atm  # the reference starts its switching memory at atmosphere
    F_ever_prev = 0.0
    Lc_prev = 0.0

    j = 0
    n_rec = len(rec_steps)
    next_rec = rec_steps[0] if n_rec > 0 else -1
    for k in range(n_steps):
        # 1. volumes and pressures
        V1, V2 = ph.compartment_volumes(V_h, V_et, f_sup, split_sup)
        if two:
            P1 = ph.pressure(N1, RT, V1)
            P2 = ph.pressure(N2, RT, V2)
            P_drive = P2
            P_sensor = P1 if not split_sup else P2
        else:
            P1 = ph.pressure(N1, RT, V1 + V2)
            P2 = P1
            P_drive = P1
            P_sensor = P1
        R_now = ph.radius(L, R0, L_max, profile, L_tab, R_tab)
        A = ph.area(R_now)
        F_ever = ph.eversion_force(P_drive, P_atm, A, gauge)

        # 2. thresholds and 3. mode transition
        P_ba, P_st = ph.pressure_thresholds(L, L0, PBA, PH, taper, lock)
        if force_switch:
            F_ba, F_st = ph.force_thresholds(L, F1_0, F2_0, dF1dL)
            x = F_ever_prev if switch_prev else F_ever
            lo = x < F_st
            hi = x > F_ba
        else:
            x = drive_prev if switch_prev else P_drive
            lo = x < P_st
            hi = x > P_ba
        excess = ph.crumple_excess(theta, L, r, payout)
        mode = _transition(mode, lo, hi, excess > slack_eps, Lc_prev < slack_eps, ref_table)

        # 4. flows and forces
        R_c1, R_link = ph.resistances(R_s, ratio, R_per_m, L, two, res_split)
        f_s = ph.source_flow(P_s, P1, R_c1)
        f_T = ph.link_flow(P1, P2, R_link) if two else 0.0
        F_brake = ph.brake_force(tau, r)
        if end_n_int >= 0:  # integer exponent: repeated multiplication, much faster than pow
            F_end = ph.end_stop_force(L, L_max, end_n_int, P_s, P_atm, A, end_half)
        else:
            F_end = ph.end_stop_force(L, L_max, end_n, P_s, P_atm, A, end_half)
        F_drag = ph.drag_force(L, L_dot, K1, K2, F_end)
        M_T = ph.inner_mass(L, m_per_m, m_extra, m_min)
        Lc = ph.crumple_length(theta, L, r, payout)

        # 5. accelerations of the active mode (eqs. 8–13)
        theta_ddot = 0.0
        if mode == GT:
            L_ddot = ph.accel_growing_taut(F_ever, F_drag, F_brake, M_T, J, r, a_taut, b_taut)
            if frozen:  # reference: the reel is locked to the tube while growing taut
                theta_dot = ph.reel_rate_taut(L_dot, payout, r)
                theta = payout * L / r
        elif mode == GS:
            L_ddot = ph.accel_growing_slack(F_ever, F_drag, F_brake, M_T, c_slack, brake_slack)
            theta_ddot = ph.reel_brake_accel(tau, J, theta_dot)
        else:
            L_ddot = ph.accel_stuck(alpha, L_dot)
            theta_ddot = ph.reel_brake_accel(tau, J, theta_dot)

        if k == next_rec:
            row = out[j]
            row[C_T] = k * dt
            row[C_L] = L
            row[C_LDOT] = L_dot
            row[C_TH] = theta
            row[C_THDOT] = theta_dot
            row[C_LC] = Lc
            row[C_MODE] = mode
            row[C_P1] = P1
            row[C_P2] = P2
            row[C_PSENS] = P_sensor
            row[C_FS] = f_s
            row[C_FT] = f_T
            row[C_V1] = V1
            row[C_V2] = V2
            row[C_VET] = V_et
            row[C_N] = N1 + N2
            row[C_PBA] = P_ba
            row[C_PST] = P_st
            row[C_FEVER] = F_ever
            row[C_FDRAG] = F_drag
            row[C_FBRAKE] = F_brake
            row[C_FNET] = F_ever - F_drag - F_brake
            j += 1
            while j < n_rec and rec_steps[j] == k:  # repeated sample steps
                out[j, :] = out[j - 1, :]
                j += 1
            next_rec = rec_steps[j] if j < n_rec else -1

        # 6. integrate (eq. 22)
        if mode == GS and F_drag > F_end:
            # SLACK: a few grams of tubing against the viscous drag (time constant ≲ 1 ms, below
            # dt): the viscous term is taken implicitly so that the step stays stable
            c_v = 2.0 * (K1 + K2 * L)
            m_s = c_slack * M_T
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
        if two:
            N1 = N1 + ph.molar_rate(f_s - f_T, n_per_m3) * dt
            N2 = N2 + ph.molar_rate(f_T, n_per_m3) * dt
        else:
            N1 = N1 + ph.molar_rate(f_s, n_per_m3) * dt
        dL = L_new - L
        if dL > 0.0:  # eq. 23, with R at the new length as in the reference
            V_et = V_et + ph.tube_volume_rate(
                ph.area(ph.radius(L_new, R0, L_max, profile, L_tab, R_tab)), dL
            )
        L = L_new
        drive_prev = P_drive
        F_ever_prev = F_ever
        Lc_prev = Lc
    return j


@numba.njit(parallel=True, cache=True, fastmath=FASTMATH, error_model="numpy")
def _run_batch(P, o, L_tab, R_tab, dt, n_steps, rec_steps, out):
    for i in numba.prange(P.shape[0]):
        _run(P[i], o, L_tab, R_tab, dt, n_steps, rec_steps, out[i])


def _model_fingerprint() -> str:
    """Digest of every source file compiled into the kernels (numba's cache checks only the
    file that defines a kernel, not the physics inlined into it)."""
    h = hashlib.sha256(numba.__version__.encode())
    for mod in (physics, backend, sys.modules[__name__]):
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()


def _drop_stale_cache() -> None:
    """Flush the kernels' numba cache when the physics changed since it was written."""
    cache = getattr(_run, "_cache", None)
    path = getattr(cache, "_cache_path", None)
    if not path:
        return
    stamp = Path(path) / "etid-model.sha256"
    fingerprint = _model_fingerprint()
    try:
        if stamp.read_text() == fingerprint:
            return
    except OSError:
        pass
    for kernel in (_run, _run_batch, _transition):
        kernel._cache.flush()
    try:
        stamp.write_text(fingerprint)
    except OSError:
        return


_drop_stale_cache()


def run(
    p: np.ndarray,
    options: ModelOptions,
    dt: float,
    n_steps: int,
    rec_steps: np.ndarray,
) -> np.ndarray:
    """Run one parameter vector (``MODEL_NAMES`` order); rows at the sorted ``rec_steps``."""
    rec = np.ascontiguousarray(rec_steps, dtype=np.int64)
    out = np.zeros((len(rec), N_COLUMNS))
    L_tab, R_tab = options.radius_arrays()
    _run(
        np.ascontiguousarray(p, float),
        encode_options(options),
        L_tab,
        R_tab,
        float(dt),
        int(n_steps),
        rec,
        out,
    )
    return out


def run_batch(
    P: np.ndarray,
    options: ModelOptions,
    dt: float,
    n_steps: int,
    rec_steps: np.ndarray,
) -> np.ndarray:
    """Run many parameter vectors (rows of ``P``) in parallel: shape (n_sets, n_rec, N_COLUMNS)."""
    P = np.ascontiguousarray(np.atleast_2d(P), float)
    rec = np.ascontiguousarray(rec_steps, dtype=np.int64)
    out = np.zeros((P.shape[0], len(rec), N_COLUMNS))
    L_tab, R_tab = options.radius_arrays()
    _run_batch(P, encode_options(options), L_tab, R_tab, float(dt), int(n_steps), rec, out)
    return out
