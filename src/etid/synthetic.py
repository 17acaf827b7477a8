"""Lab-like synthetic eversion trials: a known truth, written in the lab's CSV format.

A trial is made in three steps:

1. **Simulate** the exact simulator (:mod:`etid.model.exact`) with the truth's parameters and
   model options at a step ``dt_sim_s`` (default 5·10⁻⁵ s) five times finer than the fits'
   2.5·10⁻⁴ s, so that a fit never sees its own discretisation (no inverse crime).
2. **Sense** as the rig does (measured on the May 2024 files, ``eversion-2024-05/``):

   - sample times: the logger alternates short and long intervals (about 16 and 24 ms,
     lag-1 autocorrelation of the intervals −0.75 to −0.99), now and then a middle one;
   - nuisance values as in :mod:`etid.model.sensors` (with its delays and first-order lags
     when given): the model starts from rest at data time
     ``t_start`` ≤ 0 (the registry's convention: the valve opened ``−t_start`` before the first
     sample), measured gauge pressure = P_sensor − Patm + ``P_offset``, logged flow =
     ``flow_gain`` × source flow, reel length = L + ``L_offset`` (negative: the tip sits
     inside the housing at t = 0);
   - noise: a stationary AR(1) process of correlation time ``corr_time_s`` on each signal,
     smoothed by a centred moving average of ``smooth_samples`` samples (the lab's files are
     processed), scaled so that the smoothed process has the standard deviation given;
   - the reel encoder: the reel length is turned into the encoder angle by the lab's spool
     relation, reel_lin_mm = L₀ + 6.627·θ − 7.647·10⁻³·θ² (fitted on all nine May files to
     0.04 mm), the angle is quantised to ``encoder_step_rad`` (the May files' angles lie on a
     grid of 2π/12000 rad: half of the 2π/6000 counts, both parities equally often) and the
     length is recomputed from the quantised angle;
   - the flow is quantised to the logger's 0.00348772 L/min (the May files' flow steps);
   - the processed derivative columns: ``_2`` = (y[i] − y[i−2])/(t[i] − t[i−2]) (the May
     files' ``_2`` columns agree with it to 3–9 % RMS for the reel and the pressure), ``_3`` =
     exponential smoothing (factor 0.5) of the centred gradient of ``_2`` (15–25 %).
3. **Write** the CSV (every column of the lab's files), a rig TOML (``[known]``: the known
   values used) and a truth JSON (parameters, model options, nuisance values, noise, seed).

The files go through ``etid check FILE.csv`` and ``etid fit --data FILE.csv --rig FILE.toml``
like a user's recording.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w
from scipy.signal import lfilter

from etid._io import atomic_write_bytes
from etid.constants import M3_S_PER_LPM, PA_PER_PSI, RAW_NUMERIC_COLUMNS, ROLE_KNOWN
from etid.errors import EtidError
from etid.model import exact
from etid.model.options import ModelOptions
from etid.model.registry import MODEL_INDEX, REGISTRY
from etid.model.sensors import has_dynamics, nuisance_values, processed_speed, sensed_at
from etid.parameter_sets import ParameterSet
from etid.simulate import n_steps_for

DT_SIM_S = 5e-5
"""Simulation step of the synthetic data [s] (the fits use 2.5e-4 s)."""
SPOOL_MM_PER_RAD = 6.627
SPOOL_MM_PER_RAD2 = -7.647e-3
"""The lab's reel length from the encoder angle: L = L₀ + a·θ + b·θ² [mm, rad], fitted on
the nine May 2024 files (residuals ≤ 0.04 mm)."""
ENCODER_STEP_RAD = 2 * math.pi / 12000
"""Grid of the May files' reel_radians_1 (half-counts of a 6000-count encoder)."""
FLOW_QUANTUM_LPM = 0.00348772321428571
"""Smallest step of the May files' flow_lpm_1 [L/min as logged]."""
DERIV_SMOOTHING = 0.5
"""Exponential smoothing factor of the second-derivative (``_3``) columns."""


@dataclass(frozen=True)
class NoiseSpec:
    """Sensor noise of a synthetic trial (standard deviations of the smoothed process).

    Defaults are of the order of the May files' high-frequency content (residual of a
    7-sample Savitzky–Golay smoother: pressure 0.01–0.06 kPa, logged flow 0.002–0.004 L/min
    (mostly quantisation), reel length 0.05–0.23 mm), raised where the smoother's residual
    underestimates a correlated process.
    """

    pressure_Pa: float = 50.0
    flow_lpm: float = 0.004
    """Logged flow [L/min as logged, i.e. after the flow gain]."""
    length_mm: float = 0.4
    tof_mm: float = 3.0
    """Time-of-flight tip distance (not fitted); 10× more before 1 s, as in the lab's files."""
    corr_time_s: float = 0.05
    """Correlation time of the AR(1) process [s]."""
    smooth_samples: int = 3
    """Width of the centred moving average applied after the AR(1) process."""
    encoder_step_rad: float = ENCODER_STEP_RAD
    flow_quantum_lpm: float = FLOW_QUANTUM_LPM

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SyntheticSpec:
    """Everything that defines a synthetic trial (with the seed, it is reproducible)."""

    params: ParameterSet
    options: ModelOptions
    duration_s: float = 6.0
    seed: int = 0
    nuisance: Mapping[str, float] = field(default_factory=dict)
    """flow_gain, P_offset [Pa], L_offset [m], t_start [s, ≤ 0]; registry defaults otherwise."""
    noise: NoiseSpec = NoiseSpec()
    friction: str = "lo"
    inertia: str = "hi"
    dt_sim_s: float = DT_SIM_S
    tof_offset_mm: float = 60.0


def sample_times(duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """The logger's uneven ~50 Hz sample times from 0 to ``duration_s`` [s]: alternating
    ~16/24 ms intervals, a middle interval at 10 % of the samples, 0.5 ms jitter."""
    n = int(duration_s / 0.02) + 10
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    if rng.random() < 0.5:
        sign = -sign
    dt = 0.020 + 0.004 * sign
    mid = rng.random(n) < 0.10
    dt[mid] = rng.uniform(0.017, 0.023, int(mid.sum()))
    # after a middle interval the alternation may restart with either phase
    dt = np.clip(dt + rng.normal(0.0, 5e-4, n), 0.011, 0.031)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return t[t <= duration_s + 1e-12]


def correlated_noise(
    t: np.ndarray, sigma: float, corr_time_s: float, smooth: int, rng: np.random.Generator
) -> np.ndarray:
    """Stationary AR(1) noise on the (uneven) sample times, φᵢ = exp(−Δtᵢ/τ), smoothed by a
    centred moving average of ``smooth`` samples and scaled to standard deviation ``sigma``."""
    n = len(t)
    pad = 3 * smooth + 50
    dt = np.diff(t, prepend=t[0] - 0.02)
    dt = np.concatenate([np.full(pad, 0.02), dt, np.full(pad, 0.02)])
    phi = np.exp(-dt / corr_time_s) if corr_time_s > 0 else np.zeros_like(dt)
    e = rng.standard_normal(len(dt))
    x = np.empty_like(e)
    x[0] = e[0]
    for i in range(1, len(e)):
        x[i] = phi[i] * x[i - 1] + math.sqrt(1.0 - phi[i] ** 2) * e[i]
    if smooth > 1:
        x = np.convolve(x, np.ones(smooth) / smooth, mode="same")
    # unit variance of the smoothed stationary process (AR(1) at the mean step, then the MA)
    rho = math.exp(-0.02 / corr_time_s) if corr_time_s > 0 else 0.0
    k = np.arange(-(smooth - 1), smooth)
    var = np.sum((smooth - np.abs(k)) * rho ** np.abs(k)) / smooth**2 if smooth > 1 else 1.0
    return sigma * x[pad : pad + n] / math.sqrt(var)


def lab_derivative(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The lab's processed first derivative (``_2`` columns): (y[i] − y[i−2])/(t[i] − t[i−2])
    (:func:`etid.model.sensors.processed_speed`)."""
    return processed_speed(y, t)


def lab_second_derivative(y2: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The lab's processed second derivative (``_3`` columns): exponential smoothing of the
    centred gradient of the ``_2`` column."""
    g = np.gradient(y2, t)
    a = DERIV_SMOOTHING
    return lfilter([1 - a], [1, -a], g)


def spool_length_mm(theta: np.ndarray, L0_mm: float) -> np.ndarray:
    """The lab's reel length [mm] from the encoder angle [rad]."""
    return L0_mm + SPOOL_MM_PER_RAD * theta + SPOOL_MM_PER_RAD2 * theta**2


def spool_angle(L_mm: np.ndarray, L0_mm: float) -> np.ndarray:
    """Inverse of :func:`spool_length_mm` on its rising branch (θ < a/(−2b) ≈ 433 rad)."""
    a, b = SPOOL_MM_PER_RAD, SPOOL_MM_PER_RAD2
    c = L0_mm - np.asarray(L_mm, float)
    disc = np.maximum(a * a - 4 * b * c, 0.0)
    return (-a + np.sqrt(disc)) / (2 * b)


def simulate_truth(spec: SyntheticSpec, t_data: np.ndarray) -> np.ndarray:
    """Exact-simulator rows at the data times (model time t − t_start), at ``dt_sim_s``."""
    nu = nuisance_values(spec.nuisance)
    if nu["t_start"] > 0:
        raise EtidError(
            f"nuisance t_start = {nu['t_start']!r} s: expected ≤ 0 (the model starts from rest "
            "at data time t_start, before the first sample)"
        )
    dt = spec.dt_sim_s
    t_model = t_data - nu["t_start"]
    n = n_steps_for(float(t_model[-1]) + 2 * dt, dt)
    rec = np.clip(np.rint(t_model / dt).astype(np.int64), 0, n - 1)
    return exact.run(spec.params.model_vector(), spec.options, dt, n, rec)


def _sensed_with_dynamics(
    spec: SyntheticSpec, t: np.ndarray, nu: Mapping[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    """(gauge pressure with its offset [Pa], source flow [m³/s]) as the sensors read them
    with their delays and first-order lags (:func:`etid.model.sensors.sensed_at`, the same
    measurement model the fits use), from the truth on a uniform grid of ``dt_sim_s``."""
    dt = spec.dt_sim_s
    n = n_steps_for(float(t[-1] - nu["t_start"]) + 2 * dt, dt)
    rec = np.arange(n, dtype=np.int64)
    rows = exact.run(spec.params.model_vector(), spec.options, dt, n, rec)
    P_atm = spec.params["Patm"]
    read = sensed_at(t, rec * dt, exact.outputs(rows), {**nu, "flow_gain": 1.0}, P_atm)
    return read["pressure"], read["flow"]


def make_recording(spec: SyntheticSpec) -> pd.DataFrame:
    """The synthetic recording in the lab's CSV columns and units (see the module docstring)."""
    rng = np.random.default_rng(spec.seed)
    noise = spec.noise
    t = sample_times(spec.duration_s, rng)
    rows = simulate_truth(spec, t)
    if not np.all(np.isfinite(rows[:, exact.C_PSENS])):
        raise EtidError("synthetic trial: the simulation is not finite (check the parameters)")
    nu = nuisance_values(spec.nuisance)
    P_atm = spec.params["Patm"]

    def noise_of(sigma: float) -> np.ndarray:
        return correlated_noise(t, sigma, noise.corr_time_s, noise.smooth_samples, rng)

    P_clean, f_clean = rows[:, exact.C_PSENS] - P_atm + nu["P_offset"], rows[:, exact.C_FS]
    if has_dynamics(nu):
        P_clean, f_clean = _sensed_with_dynamics(spec, t, nu)
    P_gauge = P_clean + noise_of(noise.pressure_Pa)
    press_psi = P_gauge / PA_PER_PSI

    flow = nu["flow_gain"] * f_clean / M3_S_PER_LPM + noise_of(noise.flow_lpm)
    if noise.flow_quantum_lpm > 0:
        flow = np.round(flow / noise.flow_quantum_lpm) * noise.flow_quantum_lpm

    L_mm = (rows[:, exact.C_L] + nu["L_offset"]) * 1e3
    L_noisy = L_mm + noise_of(noise.length_mm)
    L0_mm = float(L_noisy[0])  # the encoder reads 0 at the first sample
    theta = spool_angle(L_noisy, L0_mm)
    if noise.encoder_step_rad > 0:
        theta = np.round(theta / noise.encoder_step_rad) * noise.encoder_step_rad
    reel_mm = spool_length_mm(theta, L0_mm)

    tof_sigma = noise.tof_mm * (1.0 + 9.0 * (t < 1.0))
    tof = L_mm + spec.tof_offset_mm + tof_sigma * rng.standard_normal(len(t))

    out: dict[str, Any] = {"time_sec": t}
    for stem, y in (
        ("tof_pos_mm", tof),
        ("reel_radians", theta),
        ("reel_lin_mm", reel_mm),
        ("press_psi", press_psi),
        ("flow_lpm", flow),
    ):
        y2 = lab_derivative(y, t)
        out[f"{stem}_1"] = y
        out[f"{stem}_2"] = y2
        out[f"{stem}_3"] = lab_second_derivative(y2, t)
    out["supply_psi"] = np.full(len(t), (spec.params["Psource"] - P_atm) / PA_PER_PSI)
    df = pd.DataFrame(out)
    df = df[[c for c in RAW_NUMERIC_COLUMNS]]
    df["fric_level"] = spec.friction
    df["inertia_level"] = spec.inertia
    df["hash"] = trial_hash(spec)
    return df


def trial_hash(spec: SyntheticSpec) -> str:
    """An 8-character id of the spec (hex of its truth JSON's digest)."""
    text = json.dumps(truth_record(spec), sort_keys=True, default=float)
    return "s" + hashlib.sha256(text.encode()).hexdigest()[:7]


def truth_record(spec: SyntheticSpec) -> dict[str, Any]:
    """What the truth JSON holds: every model parameter, the options, nuisance values, the
    noise, seed, duration and simulation step."""
    return {
        "parameters": {n: float(spec.params[n]) for n in MODEL_INDEX},
        "model_options": spec.options.to_dict(),
        "nuisance": {k: float(v) for k, v in nuisance_values(spec.nuisance).items()},
        "noise": spec.noise.to_dict(),
        "seed": int(spec.seed),
        "duration_s": float(spec.duration_s),
        "dt_sim_s": float(spec.dt_sim_s),
        "friction": spec.friction,
        "inertia": spec.inertia,
        "generator": "etid.synthetic",
    }


def rig_values(params: ParameterSet) -> dict[str, float]:
    """The known values a rig file for the trial holds (every known parameter of the set)."""
    return {n: float(params[n]) for n in MODEL_INDEX if REGISTRY[n].role == ROLE_KNOWN}


@dataclass(frozen=True)
class SyntheticFiles:
    csv: Path
    rig: Path
    truth: Path


def write_trial(spec: SyntheticSpec, stem: str | Path) -> SyntheticFiles:
    """Write ``<stem>.csv`` (the lab's format), ``<stem>.toml`` (rig, ``[known]``) and
    ``<stem>.truth.json``; returns their paths."""
    stem = Path(stem)
    df = make_recording(spec)
    csv_path = stem.with_name(stem.name + ".csv")
    rig_path = stem.with_name(stem.name + ".toml")
    truth_path = stem.with_name(stem.name + ".truth.json")
    atomic_write_bytes(csv_path, df.to_csv(index=False, float_format="%.15g").encode())
    rig = {
        "name": f"synthetic {stem.name}",
        "description": "known values used by etid.synthetic for this trial",
        "known": rig_values(spec.params),
    }
    atomic_write_bytes(rig_path, tomli_w.dumps(rig).encode())
    truth = truth_record(spec)
    truth["files"] = {"csv": csv_path.name, "rig": rig_path.name}
    atomic_write_bytes(truth_path, (json.dumps(truth, indent=2, sort_keys=True) + "\n").encode())
    return SyntheticFiles(csv_path, rig_path, truth_path)


def read_truth(path: str | Path) -> tuple[ParameterSet, ModelOptions, dict[str, float]]:
    """(parameter set, model options, nuisance values) of a truth JSON."""
    d = json.loads(Path(path).read_text())
    ps = ParameterSet(dict(d["parameters"]), name=f"truth {Path(path).stem}")
    mo = ModelOptions.from_dict(d["model_options"])
    nu = nuisance_values(d["nuisance"])
    return ps, mo, nu


def truth_values(path: str | Path) -> dict[str, float]:
    """Model and nuisance values of a truth JSON as one flat mapping (for a fit problem)."""
    ps, _, nu = read_truth(path)
    return {**{n: float(ps[n]) for n in MODEL_INDEX}, **nu}
