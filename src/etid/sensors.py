"""What the rig's sensors read, given a simulated trajectory and the nuisance parameters.

Nuisance parameters (per trial, see the registry): ``flow_gain`` (logged flow / source flow),
``P_offset`` (measured gauge = P_sensor − Patm + ΔP), ``L_offset`` (measured reel length =
L + ΔL) and ``t_start`` (data time at which the model starts from rest).

The author's own comparisons correspond to fixed nuisance values (:func:`author_nuisance`):
his code multiplies the May 2024 flow by ten (gain 0.1), converts gauge psi to absolute with
14.5 psi = 99 974 Pa while the model's Patm is 101 320 Pa (an offset of Patm − 99 974 Pa), and
compares the reel length and time as logged.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from etid.constants import FLOW, L_REEL, P_GAUGE, PA_PER_PSI, T
from etid.params import NUISANCE_NAMES, REGISTRY

AUTHOR_ATMOSPHERE_PA = 14.5 * PA_PER_PSI
"""The author's gauge→absolute conversion (``atmos_Pa`` in his unitConv.txt)."""
AUTHOR_FLOW_GAIN_MAY = 0.1
"""Logged/true flow implied by the author's "10x flow rate hack" (May 2024 sets 0–8)."""


def nuisance_values(values: Mapping[str, float] | None = None) -> dict[str, float]:
    """All nuisance parameters: the given ones, else the registry defaults."""
    values = dict(values or {})
    return {n: float(values.get(n, REGISTRY[n].default)) for n in NUISANCE_NAMES}


def author_nuisance(campaign: str, P_atm_model: float) -> dict[str, float]:
    """Nuisance values equivalent to the author's comparison conventions."""
    gain = AUTHOR_FLOW_GAIN_MAY if campaign == "2024-05" else 1.0
    return nuisance_values({"flow_gain": gain, "P_offset": P_atm_model - AUTHOR_ATMOSPHERE_PA})


def measured(traj: pd.DataFrame, nuisance: Mapping[str, float], P_atm: float) -> pd.DataFrame:
    """Sensor readings of a trajectory, in the tidy trial columns (data time, SI units)."""
    nu = nuisance_values(nuisance)
    return pd.DataFrame(
        {
            T: traj["t"].to_numpy() + nu["t_start"],
            P_GAUGE: traj["P_sensor"].to_numpy() - P_atm + nu["P_offset"],
            FLOW: nu["flow_gain"] * traj["f_source"].to_numpy(),
            L_REEL: traj["L"].to_numpy() + nu["L_offset"],
        }
    )


def data_in_model_units(
    data: pd.DataFrame, nuisance: Mapping[str, float], P_atm: float
) -> pd.DataFrame:
    """A trial's data mapped back to model quantities: model time ``t`` [s], sensed absolute
    pressure ``P_sensor`` [Pa], source flow ``f_source`` [m³/s] and everted length ``L`` [m]."""
    nu = nuisance_values(nuisance)
    return pd.DataFrame(
        {
            "t": data[T].to_numpy() - nu["t_start"],
            "P_sensor": data[P_GAUGE].to_numpy() - nu["P_offset"] + P_atm,
            "f_source": data[FLOW].to_numpy() / nu["flow_gain"],
            "L": data[L_REEL].to_numpy() - nu["L_offset"],
        }
    )


def interpolate_to(times: np.ndarray, traj: pd.DataFrame, column: str) -> np.ndarray:
    """A trajectory column at arbitrary model times (linear between recorded rows)."""
    return np.interp(times, traj["t"].to_numpy(), traj[column].to_numpy())


def reexpress(
    traj: pd.DataFrame, nu_from: Mapping[str, float], nu_to: Mapping[str, float], P_atm: float
) -> pd.DataFrame:
    """A copy of ``traj`` whose sensor readings under ``nu_to`` equal those of ``traj`` under
    ``nu_from``: to overlay two models judged with different sensor conventions on one plot."""
    a, b = nuisance_values(nu_from), nuisance_values(nu_to)
    out = traj.copy()
    out["t"] = traj["t"] + a["t_start"] - b["t_start"]
    dP = a["P_offset"] - b["P_offset"]
    for c in ("P_C1", "P_C2", "P_sensor", "P_breakaway", "P_stuck"):
        if c in out:
            out[c] = traj[c] + dP
    out["f_source"] = traj["f_source"] * a["flow_gain"] / b["flow_gain"]
    out["L"] = traj["L"] + a["L_offset"] - b["L_offset"]
    return out
