"""The measurement model: what the rig's sensors read, written once.

The model's outputs behind each signal (:data:`OUTPUTS`) and the sensor (nuisance) parameters
of the registry give the readings:

=========  ===========================  ==============================================
signal     reading                      nuisance parameters
=========  ===========================  ==============================================
pressure   P_sensor − Patm + ΔP  [Pa g] ``P_offset`` ΔP
flow       g_f · f_source        [m³/s] ``flow_gain`` g_f (logged / true source flow)
length     L + ΔL                [m]    ``L_offset`` ΔL (tip inside the housing at t = 0)
speed      L̇                    [m/s]  —
time       t_model + t₀          [s]    ``t_start`` t₀ (data time of the model's start)
=========  ===========================  ==============================================

:func:`readings` and its inverse :func:`model_values` are plain arithmetic, so the same code
serves NumPy arrays (the exact simulator's scorer, ``simulate --fit``, the fills) and CasADi
symbols (the multiple-shooting NLP).

Sensor dynamics, optional per signal (``<signal>_delay_s`` and ``<signal>_lag_s`` in the
registry, 0 = off): a pure delay and a first-order lag ``τ·ẏ_s = y − y_s``
(:func:`lag_rate`), integrated exactly on a uniform grid by :func:`lagged`
(:func:`sensed_at` applies both and samples at the data's times).

The author's own comparisons correspond to fixed nuisance values (:func:`author_nuisance`):
his code multiplies the May 2024 flow by the inverse of :data:`AUTHOR_FLOW_GAIN_MAY`,
converts gauge psi to absolute with 14.5 psi = 99 974 Pa while the model's Patm is 101 320 Pa
(an offset of Patm − 99 974 Pa), and compares the reel length and time as logged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from etid.constants import FLOW, L_REEL, P_GAUGE, PA_PER_PSI, T
from etid.model.registry import NUISANCE_NAMES, REGISTRY

SIGNALS = ("pressure", "flow", "length", "speed")
"""Fitted signals: housing pressure, source flow, reel length and the reel's speed."""

DERIVED_SIGNALS = ("speed",)
"""Signals computed from another signal's samples (the reel speed is the lab's derivative of
the reel length, ``reel_lin_mm_2``): a fit may weigh them, a likelihood does not count them
as measurements of their own."""

OUTPUTS = {"pressure": "P_sensor", "flow": "f_source", "length": "L", "speed": "L_dot"}
"""The model output behind each signal (names of the simulators' trajectory columns)."""

DYNAMIC_SIGNALS = ("pressure", "flow")
"""Signals whose sensor may have a delay and a first-order lag (``<signal>_delay_s``,
``<signal>_lag_s``)."""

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


# ---- the readings (NumPy or CasADi) -----------------------------------------------------------
def pressure_reading(P_sensor: Any, P_atm: Any, P_offset: Any) -> Any:
    """Housing gauge pressure as logged [Pa]: P_sensor − Patm + ΔP."""
    return P_sensor - P_atm + P_offset


def flow_reading(f_source: Any, flow_gain: Any) -> Any:
    """Source flow as logged [m³/s]: g_f · f_source."""
    return flow_gain * f_source


def length_reading(L: Any, L_offset: Any) -> Any:
    """Reel length as logged [m]: L + ΔL."""
    return L + L_offset


def processed_speed(L: Any, t: np.ndarray) -> Any:
    """The lab's processed reel speed (the ``reel_lin_mm_2`` column) of a reel length sampled
    at times ``t`` [s]: (L[i] − L[i−2])/(t[i] − t[i−2]), a one-sample-lagged difference (the May
    2024 files' ``_2`` columns agree with it to 3–9 % RMS), the first two samples from the first
    difference. A model's speed is compared with the data's after the same processing: the
    instantaneous L̇ leads it by a sample (~20 ms), far above the noise at 0.2–0.4 m/s bursts.
    ``L`` is a NumPy array (time along its first axis) or a CasADi column."""
    t = np.asarray(t, float)
    if len(t) < 3:
        return np.gradient(np.asarray(L, float), t, axis=0) if len(t) > 1 else 0.0 * L
    if isinstance(L, np.ndarray):
        dt2 = (t[2:] - t[:-2]).reshape((-1,) + (1,) * (L.ndim - 1))
        d2 = (L[2:] - L[:-2]) / dt2
        d1 = (L[1] - L[0]) / (t[1] - t[0])
        return np.concatenate([np.stack([d1, d1]), d2])
    import casadi as ca

    d2 = (L[2:] - L[:-2]) / (t[2:] - t[:-2])
    d1 = (L[1] - L[0]) / (t[1] - t[0])
    return ca.vertcat(d1, d1, d2)


def readings(
    outputs: Mapping[str, Any],
    nu: Mapping[str, Any],
    P_atm: Any,
    t: np.ndarray | None = None,
) -> dict[str, Any]:
    """Sensor readings (``SIGNALS``) of model outputs (``P_sensor``, ``f_source``, ``L``,
    ``L_dot``) with nuisance values ``nu``. With the sample times ``t`` [s] the speed is what
    the lab's processing reads (:func:`processed_speed`), else the model's L̇."""
    L = outputs["L"]
    return {
        "pressure": pressure_reading(outputs["P_sensor"], P_atm, nu["P_offset"]),
        "flow": flow_reading(outputs["f_source"], nu["flow_gain"]),
        "length": length_reading(L, nu["L_offset"]),
        "speed": outputs["L_dot"] if t is None else processed_speed(L, t),
    }


def model_values(read: Mapping[str, Any], nu: Mapping[str, Any], P_atm: Any) -> dict[str, Any]:
    """The inverse of :func:`readings`: model outputs from sensor readings."""
    return {
        "P_sensor": read["pressure"] - nu["P_offset"] + P_atm,
        "f_source": read["flow"] / nu["flow_gain"],
        "L": read["length"] - nu["L_offset"],
        "L_dot": read["speed"],
    }


# ---- sensor dynamics (NumPy) -------------------------------------------------------------------
def lag_rate(y_sensed: Any, y_true: Any, tau_s: Any) -> Any:
    """First-order sensor lag, ẏ_s = (y − y_s)/τ."""
    return (y_true - y_sensed) / tau_s


def lagged(y: np.ndarray, dt_s: float, tau_s: float, y_before: float | None = None) -> np.ndarray:
    """``y`` (uniform step ``dt_s``) through the lag :func:`lag_rate`, integrated exactly for an
    input held over each step; the sensor starts settled at ``y_before`` (default ``y[0]``)."""
    y = np.asarray(y, float)
    if tau_s <= 0.0 or len(y) == 0:
        return y
    a = math.exp(-dt_s / tau_s)
    y0 = y[0] if y_before is None else y_before
    out, _ = lfilter([1.0 - a], [1.0, -a], y, zi=[a * y0])
    return out


def has_dynamics(nu: Mapping[str, float]) -> bool:
    """Whether any sensor delay or lag is switched on."""
    return any(nu.get(f"{s}_{k}_s", 0.0) > 0.0 for s in DYNAMIC_SIGNALS for k in ("delay", "lag"))


def sensed_at(
    t_data: np.ndarray,
    t_model: np.ndarray,
    outputs: Mapping[str, np.ndarray],
    nu: Mapping[str, float],
    P_atm: float,
) -> dict[str, np.ndarray]:
    """Readings at data times ``t_data`` of outputs on a uniform model grid ``t_model`` (from
    0), with each signal's lag and delay. Before the model starts the rig is at rest at
    atmospheric pressure with no flow, and the sensors read that."""
    dt = float(t_model[1] - t_model[0]) if len(t_model) > 1 else 1.0
    nu = nuisance_values(nu)
    on_grid = readings(outputs, nu, P_atm)
    rest_outputs = {"P_sensor": P_atm, "f_source": 0.0, "L": outputs["L"][0], "L_dot": 0.0}
    rest = readings(rest_outputs, nu, P_atm)
    out = {}
    for s, y in on_grid.items():
        tau = nu.get(f"{s}_lag_s", 0.0)
        delay = nu.get(f"{s}_delay_s", 0.0)
        y = lagged(np.asarray(y, float), dt, tau, float(rest[s]))
        out[s] = np.interp(t_data - nu["t_start"] - delay, t_model, y, left=float(rest[s]))
    return out


# ---- trajectories and data as tables ----------------------------------------------------------
def _outputs_of(traj: pd.DataFrame) -> dict[str, np.ndarray]:
    return {name: traj[name].to_numpy() for name in OUTPUTS.values()}


def measured(traj: pd.DataFrame, nuisance: Mapping[str, float], P_atm: float) -> pd.DataFrame:
    """Sensor readings of a trajectory, in the tidy trial columns (data time, SI units)."""
    nu = nuisance_values(nuisance)
    r = readings(_outputs_of(traj), nu, P_atm)
    return pd.DataFrame(
        {
            T: traj["t"].to_numpy() + nu["t_start"],
            P_GAUGE: r["pressure"],
            FLOW: r["flow"],
            L_REEL: r["length"],
        }
    )


def data_in_model_units(
    data: pd.DataFrame, nuisance: Mapping[str, float], P_atm: float
) -> pd.DataFrame:
    """A trial's data mapped back to model quantities: model time ``t`` [s], sensed absolute
    pressure ``P_sensor`` [Pa], source flow ``f_source`` [m³/s] and everted length ``L`` [m]."""
    from etid.constants import L_DOT_REEL

    nu = nuisance_values(nuisance)
    read = {
        "pressure": data[P_GAUGE].to_numpy(),
        "flow": data[FLOW].to_numpy(),
        "length": data[L_REEL].to_numpy(),
        "speed": data[L_DOT_REEL].to_numpy() if L_DOT_REEL in data else np.nan,
    }
    m = model_values(read, nu, P_atm)
    return pd.DataFrame(
        {
            "t": data[T].to_numpy() - nu["t_start"],
            "P_sensor": m["P_sensor"],
            "f_source": m["f_source"],
            "L": m["L"],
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
    read = readings(_outputs_of(traj), a, P_atm)
    m = model_values(read, b, P_atm)
    out = traj.copy()
    out["t"] = traj["t"] + a["t_start"] - b["t_start"]
    dP = m["P_sensor"] - traj["P_sensor"].to_numpy()
    for c in ("P_C1", "P_C2", "P_sensor", "P_breakaway", "P_stuck"):
        if c in out:
            out[c] = traj[c] + dP
    out["f_source"] = m["f_source"]
    out["L"] = m["L"]
    return out
