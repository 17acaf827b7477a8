"""The everting-tube physics, written once (seed equations cited beside each line).

These functions are the single description of the model: forces, flows, volumes, pressures,
thresholds and the accelerations of each mode. The exact hybrid simulator
(:mod:`etid.model.exact`, compiled with numba) and the smooth CasADi model
(:mod:`etid.model.smooth`) both call *these* functions; they differ only in how the named
switching surfaces are resolved. Every non-smooth operation goes through one of four
switching primitives, each told the scale of its argument:

``ramp(x, scale)``       max(0, x)                 (exact)  | softplus  (smooth)
``step(x, scale)``       1 if x ≥ 0 else 0         (exact)  | logistic  (smooth)
``smax(a, b, scale)``    max(a, b)                 (exact)  | log-sum-exp (smooth)
``interp(x, xs, ys)``    piecewise-linear table    (both; a B-spline in the smooth model)
``exp(x)``, ``sin(x)``   elementary functions      (math | CasADi: the same function)

The primitives defined below are the exact ones; :func:`etid.model.backend.bind` rebinds
them (and the functions calling them) for each backend, so nothing here is copied.

Switching surfaces, by name (``SURFACES``): break-away and stuck (pressure or force
thresholds, hysteresis, eqs. 19–20), slack (crumple length, eq. 21), end stop (drag max,
eq. 16), threshold lock (crossover of the tapered thresholds), no-push (eversion force ≥ 0,
eq. 6), stop decay (eq. 12) and the radius profile's edges.

Units: SI throughout (m, s, Pa absolute unless named gauge, m³, mol, N, kg).
"""

from __future__ import annotations

import math
from collections import namedtuple
from math import pi

from etid.constants import (
    RADIUS_PROFILES,
    SPLIT_SUPPLY_LINE,
    SPLITS,
    SWITCH_FORCE,
    SWITCHINGS,
    TABLE_REFERENCE,
    TRANSITION_TABLES,
)
from etid.model.registry import PARAM

# ---- codes of the option choices (ModelOptions.encoded: a choice is its index) ------------------
PROFILE_CONSTANT = RADIUS_PROFILES.index("constant")
PROFILE_BOX = RADIUS_PROFILES.index("box")
PROFILE_CONSTRICT = RADIUS_PROFILES.index("constrict")
PROFILE_GAP = RADIUS_PROFILES.index("gap")
PROFILE_RAMP = RADIUS_PROFILES.index("ramp")
PROFILE_TABLE = RADIUS_PROFILES.index("table")
PROFILE_CODES = {name: i for i, name in enumerate(RADIUS_PROFILES)}
CODE_SUPPLY_LINE = SPLITS.index(SPLIT_SUPPLY_LINE)
CODE_FORCE_SWITCHING = SWITCHINGS.index(SWITCH_FORCE)
CODE_REFERENCE_TABLE = TRANSITION_TABLES.index(TABLE_REFERENCE)

# ---- typical scales of the switching arguments (the smooth model's widths are multiples) ------
SCALE_PRESSURE_PA = 100.0
SCALE_FORCE_N = 0.05
SCALE_LENGTH_M = 1.0e-3
SCALE_SPEED_M_S = 1.0e-3
SCALE_MASS_KG = 1.0e-6

SURFACES = {
    "break-away": "hysteresis: GROWING when the drive pressure (or F_ever) rises above P₂",
    "stuck": "hysteresis: STUCK when the drive pressure (or F_ever) falls below P₁",
    "slack": "state: SLACK while the crumple length exceeds its threshold",
    "end stop": "max: drag force is the larger of viscous drag and the end-stop force",
    "threshold lock": "latch: tapered thresholds freeze once they come within the lock band",
    "no push": "ramp: the eversion force is never negative",
    "stop decay": "ramp: the STUCK tip decelerates only while moving",
    "radius profile": "steps: edges of box, gap and constrict profiles; kink of the ramp",
}


# ---- switching primitives (exact versions; rebound per backend) --------------------------------
def ramp(x, scale):
    """max(0, x)."""
    return x if x > 0.0 else 0.0


def step(x, scale):
    """Heaviside: 1 where x ≥ 0, else 0."""
    return 1.0 if x >= 0.0 else 0.0


def smax(a, b, scale):
    """max(a, b)."""
    return a if a > b else b


def interp(x, xs, ys):
    """Piecewise-linear interpolation in the table (xs, ys), constant beyond its ends."""
    n = len(xs)
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    i = 0
    while xs[i + 1] < x:
        i += 1
    w = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + w * (ys[i + 1] - ys[i])


def exp(x):
    """eˣ (an elementary function the backends provide: math here, CasADi in the smooth model)."""
    return math.exp(x)


def sin(x):
    """sin x (an elementary function the backends provide)."""
    return math.sin(x)


# ---- geometry ---------------------------------------------------------------------------------
def radius(L, R0, Lmax, profile, L_table, R_table):
    """Tube radius R(L) [m] of a profile (seed §6.1; profiles of the reference code).

    box: 1.25 R₀ for 0.15 ≤ L < 0.30 m; gap: 0.25 R₀ for 0.15 ≤ L < 0.25 m; constrict: 0.5 R₀
    for L > 0.20 m; ramp: R₀ + (L − 0.2)·0.5 R₀/(Lmax − 0.2) for L ≥ 0.2 m; table: interpolated.
    """
    if profile == PROFILE_BOX:
        return R0 * (1.0 + 0.25 * (step(L - 0.15, SCALE_LENGTH_M) - step(L - 0.30, SCALE_LENGTH_M)))
    if profile == PROFILE_GAP:
        return R0 * (1.0 - 0.75 * (step(L - 0.15, SCALE_LENGTH_M) - step(L - 0.25, SCALE_LENGTH_M)))
    if profile == PROFILE_CONSTRICT:
        return R0 * (1.0 - 0.5 * (1.0 - step(0.20 - L, SCALE_LENGTH_M)))
    if profile == PROFILE_RAMP:
        return R0 + ramp(L - 0.2, SCALE_LENGTH_M) * 0.5 * R0 / (Lmax - 0.2)
    if profile == PROFILE_TABLE:
        return interp(L, L_table, R_table)
    return R0


def tube_radius(L, R0, Lmax, profile, L_table, R_table, slope_per_m):
    """R(L)·(1 + κ·L) [m]: the profile's radius (:func:`radius`) with a linear taper κ [1/m]
    along the tube (candidate effect ``radius_profile``; κ = 0: the profile as it is)."""
    return radius(L, R0, Lmax, profile, L_table, R_table) * (1.0 + slope_per_m * L)


def area(R):
    """Tip face area A = πR² [m²] (eq. 2)."""
    return pi * R * R


def tube_volume_rate(A, L_dot):
    """dV_et/dt = πR(L)²·L̇ [m³/s] (eqs. 4, 23): the tube volume grows as L advances."""
    return A * L_dot


def compartment_volumes(V_housing, V_et, supply_fraction, split_supply_line):
    """(V_C1, V_C2) [m³] of the split: housing | tube (seed §6.2) or supply line | housing+tube."""
    if split_supply_line:
        return supply_fraction * V_housing, V_housing + V_et
    return V_housing, V_et


# ---- gas --------------------------------------------------------------------------------------
def pressure(N, RT, V):
    """Ideal gas P = N·RT/V [Pa absolute] (eqs. 5, 28, 29), isothermal."""
    return N * RT / V


def moles(P, RT, V):
    """N = P·V/RT [mol] (initial conditions, section 2.1)."""
    return P * V / RT


def supply_pressure(P_source, P_atm, t, ramp_s, sine_Pa, sine_hz):
    """Supply pressure at model time t [Pa abs] when it varies (option ``supply_dynamics``):
    the regulator ramps from Patm towards Psource with time constant τ (valve and regulator
    start, candidate effect ``supply_ramp``), plus a sinusoidal disturbance A·sin(2πft) (used
    to test the diagnosis with an effect outside its library)."""
    rise = 1.0 - exp(-t / (ramp_s + 1e-12))
    return P_atm + (P_source - P_atm) * rise + sine_Pa * sin(2.0 * pi * sine_hz * t)


def source_flow(P_source, P_C1, R_C1):
    """Thevenin source flow into compartment 1 [m³/s] (eqs. 14, 30)."""
    return (P_source - P_C1) / R_C1


def link_flow(P_C1, P_C2, R_link):
    """Flow from compartment 1 to 2 through the link resistance [m³/s] (eq. 31)."""
    return (P_C1 - P_C2) / R_link


def leak_flow(P, P_atm, G_leak):
    """Linear leak out of the housing, G·(P − Patm) [m³/s] (measured in the fixed-volume fills,
    G ≈ 1.2·10⁻⁹ m³/(s·Pa), docs/notes/fills.md); G = 0: no leak."""
    return G_leak * (P - P_atm)


def molar_rate(flow, moles_per_m3):
    """Molar flow Ṅ = flow·ρ_n [mol/s] (eq. 15)."""
    return flow * moles_per_m3


def polytropic_rate(N_dot, n, P, V_dot, RT):
    """Rate of the pressure-equivalent moles Ñ = P·V/RT of a compartment whose gas is
    compressed polytropically, P·Vⁿ = const (candidate effect ``polytropic_gas``):
    dÑ/dt = n·Ṅ − (n − 1)·P·V̇/RT [mol/s], from dP/dt = (n/V)(RT·Ṅ − P·V̇). n = 1: isothermal
    (eqs. 5, 15), Ñ = N; n = 1.4: adiabatic air."""
    return n * N_dot - (n - 1.0) * P * V_dot / RT


def resistances(R_source, ratio, R_per_m, L, two_compartments, split):
    """(R source→C1, R C1→C2) [Pa·s/m³].

    split (reference): ratio·Rsource and (1 − ratio)·Rsource, Rsource alone for one compartment;
    otherwise (seed §6.2, §7): Rsource and R_T(L) = ratio·Rsource + R_T'·L.
    """
    if split:
        if two_compartments:
            return ratio * R_source, (1.0 - ratio) * R_source
        return R_source, R_source
    return R_source, ratio * R_source + R_per_m * L


# ---- forces on the tip ------------------------------------------------------------------------
def eversion_force(P_drive, P_atm, A, gauge):
    """F_ever = max(0, ½·P·A) [N] (eq. 6): half the pressure force (eversion kinematics), with
    P gauge (reference) or absolute (seed)."""
    P = P_drive - P_atm if gauge else P_drive
    return ramp(0.5 * P * A, SCALE_FORCE_N)


def friction_torque(tau_coulomb, tau_static_excess, L_dot, v_stribeck):
    """Brake torque with static friction, τ_c + Δτ_s/(1 + (L̇/v_s)²) [N·m]: the break-away
    torque τ_c + Δτ_s at rest falls to the Coulomb torque as the tube moves (a Stribeck curve
    in rational form; candidate effect ``static_friction``). Δτ_s = 0: Coulomb only (eq. 7)."""
    u = L_dot / v_stribeck
    return tau_coulomb + tau_static_excess / (1.0 + u * u)


def brake_force(tau_coulomb, r_reel):
    """Coulomb brake torque seen at the tube, F_C = τ_c/r [N] (eq. 7)."""
    return tau_coulomb / r_reel


def end_stop_force(L, L_max, exponent, P_source, P_atm, A, half_gauge):
    """F_end = (L/Lmax)^n × scale [N] (eq. 17): scale Psource·A (seed) or ½(Psource − Patm)·A."""
    scale = 0.5 * (P_source - P_atm) * A if half_gauge else P_source * A
    n = int(exponent)
    if n == exponent:  # an integer exponent: repeated multiplication, much faster than pow
        return (L / L_max) ** n * scale
    return (L / L_max) ** exponent * scale


def viscous_coefficient(L, K_drag, K2_drag):
    """2(K_D + L·K_2D) [N·s/m]: the viscous drag per unit growth speed (eq. 16); the material
    moves at 2L̇."""
    return 2.0 * (K_drag + L * K2_drag)


def drag_force(L, L_dot, K_drag, K2_drag, F_end, K_v2):
    """F_D = max(2(K_D + L·K_2D)·L̇ + K_v2·max(0, L̇)·L̇, F_end) [N] (eq. 16; the quadratic
    wall drag K_v2 is not in the seed: a test effect outside the diagnosis's library, 0 by
    default)."""
    viscous = viscous_coefficient(L, K_drag, K2_drag) * L_dot
    quadratic = K_v2 * ramp(L_dot, SCALE_SPEED_M_S) * L_dot
    return smax(viscous + quadratic, F_end, SCALE_FORCE_N)


def inner_mass(L, mass_per_m, extra_m, floor_kg):
    """Mass of inner tubing pulled through the tube, M_T = (L + extra)·m' [kg] (eq. 8)."""
    return smax((L + extra_m) * mass_per_m, floor_kg, SCALE_MASS_KG)


# ---- accelerations of each mode ---------------------------------------------------------------
def accel_growing_taut(F_ever, F_drag, F_brake, M_T, J, r_reel, a_mass, b_inertia):
    """GROWING and TAUT: L̈ = (F_ever − F_D − F_C)/(a·M_T + b·J/r²) (eq. 10).

    Written as a product with the inverse mass, which depends only on L: the division can
    start before the forces are known (the exact simulator's step is latency-bound)."""
    inverse_mass = 1.0 / (a_mass * M_T + b_inertia * J / (r_reel * r_reel))
    return (F_ever - F_drag - F_brake) * inverse_mass


def accel_growing_slack(F_ever, F_drag, F_brake, M_T, c_mass, brake_when_slack):
    """GROWING and SLACK: L̈ = (F_ever − F_D [− F_C])/(c·M_T) (eq. 8)."""
    F = F_ever - F_drag - F_brake if brake_when_slack else F_ever - F_drag
    return F / (c_mass * M_T)


def accel_stuck(alpha, L_dot):
    """STUCK: L̈ = −max(0, α·L̇) (eq. 12): the tip coasts to rest with time constant 1/α."""
    return -ramp(alpha * L_dot, SCALE_SPEED_M_S * alpha)


def reel_brake_accel(tau_coulomb, J, theta_dot):
    """Reel run-down under its brake while not driven by the tube, θ̈ = −τ_c/J (eqs. 9, 13)
    while θ̇ > 0."""
    return -tau_coulomb / J * step(theta_dot - 1.0e-12, SCALE_SPEED_M_S)


def reel_rate_taut(L_dot, payout_ratio, r_reel):
    """TAUT kinematics: θ̇ = payout·L̇/r (eq. 11)."""
    return payout_ratio * L_dot / r_reel


def crumple_excess(theta, L, r_reel, payout_ratio):
    """r·θ − payout·L [m]: material paid out by the reel but not yet everted (eq. 18 before
    max(0, ·))."""
    return r_reel * theta - payout_ratio * L


def crumple_length(theta, L, r_reel, payout_ratio):
    """Crumple length L_c = max(0, rθ − payout·L) [m] (eq. 18)."""
    return ramp(crumple_excess(theta, L, r_reel, payout_ratio), SCALE_LENGTH_M)


# ---- switching thresholds ---------------------------------------------------------------------
def pressure_thresholds(L, L0, PBA_static, PHalt_dyn, taper, lock_fraction):
    """(P_breakaway, P_stuck) [Pa] at length L (eq. 19 with the threshold taper).

    P₂ = PBA_static − taper·L and P₁ = PHalt_dyn + taper·L converge as the tube grows. With a
    lock fraction f > 0 both freeze at mean·(1 ± f/2) once they come closer than f·mean (the
    reference code's crossover lock). Because L never decreases and taper ≥ 0, the latch is a
    function of L: locked once the gap d(L) = P₂ − P₁ has fallen below f·mean, provided it did
    not start below −f·mean (thresholds that start crossed are used as given).
    """
    P_ba = PBA_static - taper * L
    P_st = PHalt_dyn + taper * L
    if lock_fraction <= 0.0:
        return P_ba, P_st
    mid = 0.5 * (PBA_static + PHalt_dyn)
    band = lock_fraction * mid
    gap_now = P_ba - P_st
    gap_start = (PBA_static - PHalt_dyn) - 2.0 * taper * L0
    locked = step(band - gap_now, SCALE_PRESSURE_PA) * step(gap_start + band, SCALE_PRESSURE_PA)
    P_ba_lock = (1.0 + 0.5 * lock_fraction) * mid
    P_st_lock = (1.0 - 0.5 * lock_fraction) * mid
    return (
        P_ba + locked * (P_ba_lock - P_ba),
        P_st + locked * (P_st_lock - P_st),
    )


def force_thresholds(L, F_halt0, F_break0, dF1dL):
    """(F_breakaway, F_stuck) [N] of the force-switching alternative (eq. 20)."""
    return F_break0 - 0.5 * dF1dL * L, F_halt0 + 0.5 * dF1dL * L


# ---- the model assembled (once, for both backends) ---------------------------------------------
Algebra = namedtuple(
    "Algebra",
    [
        "V_C1",  # compartment volumes [m³] (seed §6.2; one compartment: V_C1 + V_C2 is the system)
        "V_C2",
        "P_C1",  # compartment pressures [Pa abs] (eqs. 5, 28, 29)
        "P_C2",
        "P_drive",  # the pressure at the tip [Pa abs]
        "P_sensor",  # the pressure the rig's sensor reads [Pa abs]
        "A",  # tip face area [m²] (eq. 2)
        "F_ever",  # eversion force [N] (eq. 6)
        "P_breakaway",  # pressure thresholds at L [Pa] (eq. 19)
        "P_stuck",
        "x_switch",  # the switching variable: P_drive (eq. 19) or F_ever (eq. 20)
        "x_breakaway",  # its thresholds: GROWING above, STUCK below
        "x_stuck",
        "switch_scale",  # the switching variable's scale (smoothing widths)
        "crumple_excess",  # r·θ − payout·L [m] (eq. 18 before the max)
        "Lc",  # crumple length [m] (eq. 18)
        "f_source",  # source flow [m³/s] (eqs. 14, 30)
        "f_T",  # flow compartment 1 → 2 [m³/s] (eq. 31)
        "N1_dot",  # molar rates [mol/s] (eqs. 15, 26, 27)
        "N2_dot",
        "F_brake",  # brake force at the tube [N] (eq. 7)
        "F_end",  # end-stop force [N] (eq. 17)
        "F_drag",  # drag force [N] (eq. 16)
        "c_viscous",  # viscous drag coefficient [N·s/m] (eq. 16)
        "M_T",  # inner tubing mass [kg]
        "a_taut",  # L̈ of each mode [m/s²] (eqs. 10, 8, 12)
        "a_slack",
        "a_stuck",
        "theta_ddot_brake",  # reel run-down under its brake [rad/s²] (eqs. 9, 13)
    ],
)
"""Every algebraic quantity of the model at one state (:func:`algebra`)."""


def algebra(t, L, L_dot, theta, theta_dot, N1, N2, V_et, p, o, L_tab, R_tab):
    """The model at one state: volumes → pressures → radius → force → thresholds → flows →
    drag → mass → the accelerations of every mode (:data:`Algebra`).

    ``t`` model time [s]; states L [m], L̇ [m/s], θ [rad], θ̇ [rad/s], N₁, N₂ [mol] (N₂ unused
    with one compartment), V_et [m³]; ``p`` the model parameters (``p[PARAM.name]``), ``o`` the
    encoded options (:meth:`~etid.model.options.ModelOptions.encoded`), (L_tab, R_tab) a radius
    table. The exact simulator and the smooth model both call this one function; they differ
    only in the switching primitives and in how they combine the modes.
    """
    two = o.compartments == 2
    supply_line = o.split == CODE_SUPPLY_LINE
    P_atm, RT = p[PARAM.Patm], p[PARAM.RT]
    V1, V2 = compartment_volumes(p[PARAM.Vhousing], V_et, p[PARAM.Vsupply_fraction], supply_line)
    if two:
        P1 = pressure(N1, RT, V1)
        P2 = pressure(N2, RT, V2)
        P_drive = P2
        P_sensor = P2 if supply_line else P1
    else:
        P1 = pressure(N1, RT, V1 + V2)
        P2 = P1
        P_drive = P1
        P_sensor = P1
    R = tube_radius(
        L,
        p[PARAM.ET_radius],
        p[PARAM.Lmax],
        o.radius_profile,
        L_tab,
        R_tab,
        p[PARAM.radius_slope_per_m],
    )
    A = area(R)
    F_ever = eversion_force(P_drive, P_atm, A, o.gauge_drive)

    P_ba, P_st = pressure_thresholds(
        L,
        o.L0_m,
        p[PARAM.PBA_static],
        p[PARAM.PHalt_dyn],
        p[PARAM.threshold_taper],
        o.threshold_lock_fraction,
    )
    if o.switching == CODE_FORCE_SWITCHING:
        F_ba, F_st = force_thresholds(L, p[PARAM.F_halt0], p[PARAM.F_break0], p[PARAM.dF1dL])
        x, x_ba, x_st, x_scale = F_ever, F_ba, F_st, SCALE_FORCE_N
    else:
        x, x_ba, x_st, x_scale = P_drive, P_ba, P_st, SCALE_PRESSURE_PA

    r = p[PARAM.rReel]
    excess = crumple_excess(theta, L, r, o.payout_ratio)
    Lc = crumple_length(theta, L, r, o.payout_ratio)

    R_c1, R_link = resistances(
        p[PARAM.Rsource], p[PARAM.ET_Res_ratio], p[PARAM.ET_Res_per_m], L, two, o.resistance_split
    )
    P_source = p[PARAM.Psource]
    P_supply = P_source
    if o.supply_dynamics:
        P_supply = supply_pressure(
            P_source,
            P_atm,
            t,
            p[PARAM.supply_ramp_s],
            p[PARAM.supply_sine_Pa],
            p[PARAM.supply_sine_hz],
        )
    f_s = source_flow(P_supply, P1, R_c1)
    n_per_m3 = p[PARAM.moles_per_m3]
    # the leak leaves the housing, i.e. the sensed compartment (C2 in the supply-line split)
    f_leak = leak_flow(P_sensor, P_atm, p[PARAM.G_leak])
    if two:
        f_T = link_flow(P1, P2, R_link)
        leak_1 = 0.0 * f_leak if supply_line else f_leak
        N1_dot = molar_rate(f_s - f_T - leak_1, n_per_m3)
        N2_dot = molar_rate(f_T - (f_leak - leak_1), n_per_m3)
    else:
        f_T = 0.0 * f_s
        N1_dot = molar_rate(f_s - f_leak, n_per_m3)
        N2_dot = 0.0 * f_s
    # polytropic compression (n = 1: isothermal); the tube grows in the last compartment
    n_poly = p[PARAM.polytropic_n]
    V_dot = tube_volume_rate(A, L_dot)
    if two:
        N1_dot = polytropic_rate(N1_dot, n_poly, P1, 0.0 * V_dot, RT)
        N2_dot = polytropic_rate(N2_dot, n_poly, P2, V_dot, RT)
    else:
        N1_dot = polytropic_rate(N1_dot, n_poly, P1, V_dot, RT)

    tau, J = p[PARAM.Tau_coulomb], p[PARAM.J]
    K1, K2 = p[PARAM.Kdrag], p[PARAM.K2drag]
    tau_brake = friction_torque(tau, p[PARAM.Tau_static_excess], L_dot, p[PARAM.stribeck_speed_m_s])
    F_brake = brake_force(tau_brake, r)
    F_end = end_stop_force(
        L, p[PARAM.Lmax], o.end_stop_exponent, P_source, P_atm, A, o.end_stop_half_gauge
    )
    F_drag = drag_force(L, L_dot, K1, K2, F_end, p[PARAM.Kdrag_v2])
    M_T = inner_mass(L, p[PARAM.et_MPM], o.inner_mass_extra_m, o.inner_mass_min_kg)
    a_taut = accel_growing_taut(
        F_ever, F_drag, F_brake, M_T, J, r, o.taut_mass_coeff, o.taut_inertia_coeff
    )
    a_slack = accel_growing_slack(
        F_ever, F_drag, F_brake, M_T, o.slack_mass_coeff, o.brake_when_slack
    )
    a_stuck = accel_stuck(p[PARAM.alpha_stop], L_dot)
    return Algebra(
        V1,
        V2,
        P1,
        P2,
        P_drive,
        P_sensor,
        A,
        F_ever,
        P_ba,
        P_st,
        x,
        x_ba,
        x_st,
        x_scale,
        excess,
        Lc,
        f_s,
        f_T,
        N1_dot,
        N2_dot,
        F_brake,
        F_end,
        F_drag,
        viscous_coefficient(L, K1, K2),
        M_T,
        a_taut,
        a_slack,
        a_stuck,
        reel_brake_accel(tau, J, theta_dot),
    )


def initial_state(p, o, L_tab, R_tab):
    """The seed's initial conditions (section 2.1): (L, L̇, θ, θ̇, N₁, N₂, V_et).

    At rest at atmospheric pressure with the tube at ``o.L0_m``. With one compartment and
    ``o.initial_moles_exclude_supply_line`` (the reference code's quirk) the initial moles
    count Vhousing + tube only, while the pressure divides by a volume that also counts the
    supply line: P(0) ≈ 92 kPa.
    """
    P_atm, RT, V_h = p[PARAM.Patm], p[PARAM.RT], p[PARAM.Vhousing]
    R0 = tube_radius(
        0.0,
        p[PARAM.ET_radius],
        p[PARAM.Lmax],
        o.radius_profile,
        L_tab,
        R_tab,
        p[PARAM.radius_slope_per_m],
    )
    V_et = o.L0_m * area(R0)
    V1, V2 = compartment_volumes(V_h, V_et, p[PARAM.Vsupply_fraction], o.split == CODE_SUPPLY_LINE)
    if o.compartments == 2:
        N1 = moles(P_atm, RT, V1)
        N2 = moles(P_atm, RT, V2)
    else:
        V_n0 = V_h + V_et if o.initial_moles_exclude_supply_line else V1 + V2
        N1 = moles(P_atm, RT, V_n0)
        N2 = 0.0 * N1
    return o.L0_m, 0.0, 0.0, 0.0, N1, N2, V_et
