"""String keys, enums and column names used across etid (one place for all of them)."""

from __future__ import annotations

from enum import IntEnum

PA_PER_PSI = 6894.757
"""Pascal per psi (the lab's unit constant, ``unitConv.txt``)."""

M3_S_PER_LPM = 1.0e-3 / 60.0
"""m³/s per L/min."""


class Mode(IntEnum):
    """The four combined modes of the seed's section 1.4 (numbering of the reference code)."""

    GROWING_TAUT = 0
    GROWING_SLACK = 1
    STUCK_TAUT = 2
    STUCK_SLACK = 3

    @property
    def growing(self) -> bool:
        return self in (Mode.GROWING_TAUT, Mode.GROWING_SLACK)

    @property
    def slack(self) -> bool:
        return self in (Mode.GROWING_SLACK, Mode.STUCK_SLACK)


# ---- trial kinds -------------------------------------------------------------------------
KIND_EVERSION = "eversion"
KIND_FIXED_VOLUME = "fixed-volume"
KIND_SYNTHETIC = "synthetic"

# ---- raw columns of the lab's CSV format -----------------------------------------------------
RAW_NUMERIC_COLUMNS = (
    "time_sec",
    "tof_pos_mm_1",
    "tof_pos_mm_2",
    "tof_pos_mm_3",
    "reel_radians_1",
    "reel_radians_2",
    "reel_radians_3",
    "reel_lin_mm_1",
    "reel_lin_mm_2",
    "reel_lin_mm_3",
    "press_psi_1",
    "press_psi_2",
    "press_psi_3",
    "flow_lpm_1",
    "flow_lpm_2",
    "flow_lpm_3",
    "supply_psi",
)
RAW_TEXT_COLUMNS = ("fric_level", "inertia_level", "hash")

# ---- tidy trial columns (SI units) ----------------------------------------------------------
T = "t_s"  # time, s
P_GAUGE = "P_gauge_Pa"  # housing pressure, Pa gauge
FLOW = "flow_m3_s"  # flow from the source as logged (no gain applied), m³/s
L_REEL = "L_reel_m"  # everted length from the reel encoder, m
L_DOT_REEL = "L_dot_reel_m_s"  # its derivative (processed), m/s
TIP = "tip_m"  # time-of-flight distance to the tip, m
THETA_REEL = "theta_reel_rad"  # reel angle, rad
TRIAL_COLUMNS = (T, P_GAUGE, FLOW, L_REEL, L_DOT_REEL, TIP, THETA_REEL)

# ---- trajectory columns of the simulators (SI, pressures absolute) ---------------------------
TRAJECTORY_COLUMNS = (
    "t",
    "L",
    "L_dot",
    "theta",
    "theta_dot",
    "Lc",
    "mode",
    "P_C1",
    "P_C2",
    "P_sensor",
    "f_source",
    "f_T",
    "V_C1",
    "V_C2",
    "V_et",
    "N_total",
    "P_breakaway",
    "P_stuck",
    "F_ever",
    "F_drag",
    "F_brake",
    "F_net",
)

# ---- model option values ------------------------------------------------------------------
SPLIT_HOUSING = "housing"  # seed §6.2: compartment 1 = housing, 2 = everted tube
SPLIT_SUPPLY_LINE = "supply_line"  # reference code COMP1=supply_tubing: 1 = line, 2 = housing+tube
SWITCH_PRESSURE = "pressure"  # seed eq. 19
SWITCH_FORCE = "force"  # seed eq. 20
TABLE_REFERENCE = "reference"  # the reference code's four-state transition table
TABLE_INDEPENDENT = "independent"  # seed eqs. 19 and 21: both state variables independently
SPLITS = (SPLIT_HOUSING, SPLIT_SUPPLY_LINE)
SWITCHINGS = (SWITCH_PRESSURE, SWITCH_FORCE)
TRANSITION_TABLES = (TABLE_REFERENCE, TABLE_INDEPENDENT)
RADIUS_PROFILES = ("constant", "box", "constrict", "gap", "ramp", "table")
"""Choices of the model options; the simulators see each as its index in these tuples."""

PRESET_SEED = "seed"
PRESET_EVTMOD = "evtmod"
PRESETS = (PRESET_SEED, PRESET_EVTMOD)

# ---- parameter roles ----------------------------------------------------------------------
ROLE_KNOWN = "known"
ROLE_FREE = "free"
ROLE_NUISANCE = "nuisance"
ROLES = (ROLE_KNOWN, ROLE_FREE, ROLE_NUISANCE)

ENV_DATA_DIR = "ETID_DATA_DIR"
ENV_REFERENCE_DIR = "ETID_REFERENCE_DIR"
ENV_FAST = "ETID_FAST"  # caps starts, stages and windows in notebooks and examples
DEMO_TRIAL = "demo"
