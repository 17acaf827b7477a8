"""Identify the air source and the vessel from the fixed-volume fills (July 2024).

The three fills ``jul23_fill_lo``, ``jul23_fill_md`` and ``jul23_fill_hi`` filled the closed
pressure vessel (stopper in place, no eversion: the reel length stays at −52.41 mm) from the
regulator at three settings. They isolate the source's pressure–flow behaviour from any tube
dynamics, so they are where the Thevenin source of the seed's eq. 14 — ``Psource`` and
``Rsource`` — and the gas volume ``Vhousing`` can be *measured* rather than tuned.

Model (all physics from :mod:`etid.model.physics`, run by etid's exact simulator)
    ``structure="closed_vessel"`` (default): one compartment, the whole gas volume downstream
    of the flow sensor (``Vhousing`` here is that total: supply line + housing), tube held
    (``PBA_static`` unreachable, ``L0_m = 0``). ``structure="supply_line"``: the evtmod
    two-compartment split (supply line ``Vsupply_fraction·Vhousing`` fed through
    ``ET_Res_ratio·Rsource``, housing through the rest), with the tube held the same way.

    **Leak.** The data show a leak (below): the vessel is fed at a steady flow on the pressure
    plateau and decays once the source is shut. A linear leak ``G·(P − Patm)`` out of the
    compartment the source feeds is represented *exactly* with the unchanged simulator by its
    Norton equivalent: the compartment sees a source ``Psource' = (Psource/R₁ + Patm·G)·R₁'``
    behind ``R₁' = 1/(1/R₁ + G)``, while the flow through the sensor is still
    ``physics.source_flow(Psource, P_C1, R₁)`` evaluated on the simulated pressure. (In the
    ``supply_line`` structure the leak sits in the supply line, an approximation.)

    **Sensors.** Pressure as logged (``P_offset`` optional, see below). The logged flow is the
    source flow through a pure delay ``flow_delay_s`` and a first-order lag ``flow_lag_s``
    (flow gain fixed at 1: the July logging is taken as corrected). Both are sensor nuisance
    parameters of the one measurement model, :mod:`etid.model.sensors`.

The evidence for the masks, the leak and the flow sensor's delay and lag (saturation at
19.98 L/min, zero-floor readings kept, the plateau leak, the 0.06–0.075 s delay, the source's
non-linearity) is in ``docs/notes/fills.md``.

``P_offset`` and ``Psource`` enter a closed-vessel fill only as their sum (the plateau level),
so the offset is fixed at 0 by default (``fit_offset=True`` frees it and shows the
degeneracy); ``Psource`` is reported as the gauge pressure the July sensor reads.

Standard errors are s²(JᵀJ)⁻¹ at the optimum with per-channel weights re-estimated from the
residuals (so s² ≈ 1); ``stderr_ar1`` inflates them by √((1 + ρ)/(1 − ρ)) for the lag-1
autocorrelation ρ of the residuals — the residuals are dominated by model mismatch, and even
these are lower bounds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from etid.constants import FLOW, KIND_FIXED_VOLUME, M3_S_PER_LPM, P_GAUGE, PRESET_EVTMOD, T
from etid.data import Trial
from etid.errors import EtidError
from etid.fitting.covariance import covariance
from etid.fitting.result import SavedResult
from etid.model import physics, sensors
from etid.model.options import ModelOptions, preset
from etid.model.registry import REGISTRY
from etid.parameter_sets import ParameterSet
from etid.simulate import simulate
from etid.trials import load_trial

__all__ = [
    "FILL_IDS",
    "FillFit",
    "FillMasks",
    "classification_table",
    "consistency",
    "fill_masks",
    "fit_fill",
    "fit_fills",
    "leak_conductance",
    "load_line",
    "rise_time",
    "source_off_index",
]

FILL_IDS = ("jul23_fill_lo", "jul23_fill_md", "jul23_fill_hi")
"""The three fixed-volume fills, low to high regulator setting."""

STRUCTURE_CLOSED = "closed_vessel"
STRUCTURE_SUPPLY_LINE = "supply_line"
STRUCTURES = (STRUCTURE_CLOSED, STRUCTURE_SUPPLY_LINE)

SATURATION_LPM = 19.9
"""Logged flow at or above this (L/min) is clipped (full scale 19.98 L/min)."""
SMOOTHING_HALF_WIDTH = 3
"""Half width (samples) of the logger's 7-sample mean: neighbours of clipped samples are
partly clipped too."""
FLOOR_LPM = 0.006
"""Logged flow at or below this (L/min, 2 counts of the 7-sample mean) sits at the sensor's
zero."""
DROPOUT_NEIGHBOUR_LPM = 0.1
"""A zero reading whose two neighbours both exceed this (L/min) would be a dropout."""
SHUTOFF_MIN_SAMPLES = 15
"""A source shut-off: at least this many consecutive zero readings ..."""
SHUTOFF_MIN_DROP = 0.01
"""... while the gauge pressure falls by more than this fraction of its level ..."""
SHUTOFF_MIN_DROP_PA = 200.0
"""... and by more than this (Pa, five times the plateau's noise)."""
HELD_BREAKAWAY_PA = REGISTRY["PBA_static"].domain.upper
"""Break-away threshold that is never reached (10 bar absolute, the top of its domain): the
tube never moves."""
HELD_STOP_PA = REGISTRY["PHalt_dyn"].domain.lower
"""Stop threshold of the held tube (the bottom of its domain; never used, it never grows)."""
PLATEAU_S = 2.0
"""Length (s) of the end of the fit window taken as the pressure plateau."""
DT = 2.5e-4
"""Simulator step (s)."""
RECORD_EVERY = 4
"""Simulator rows kept (every 4th step: 1 ms), interpolated to the sample times."""

# decision variables: name -> (scale for the optimiser, lower, upper)
_BOX: dict[str, tuple[float, float, float]] = {
    "Psource_gauge": (1.0e3, 0.0, 8.0e4),
    "Rsource": (1.0e6, REGISTRY["Rsource"].domain.lower, 1.0e9),
    "Vhousing": (1.0e-4, *REGISTRY["Vhousing"].wide_bounds),  # type: ignore[misc]
    "ET_Res_ratio": (0.1, *REGISTRY["ET_Res_ratio"].wide_bounds),  # type: ignore[misc]
    "G_leak": (1.0e-10, 0.0, 1.0e-7),
    "flow_delay_s": (0.01, 0.0, 0.3),
    "flow_lag_s": (0.01, 0.0, 1.0),
    "t_start": (0.01, *REGISTRY["t_start"].bounds),  # type: ignore[misc]
    "P_offset": (100.0, *REGISTRY["P_offset"].bounds),  # type: ignore[misc]
}
UNITS = {
    "Psource_gauge": "Pa gauge",
    "Psource": "Pa",
    "Rsource": "Pa·s/m³",
    "Vhousing": "m³",
    "V_total": "m³",
    "ET_Res_ratio": "1",
    "G_leak": "m³/(s·Pa)",
    "flow_delay_s": "s",
    "flow_lag_s": "s",
    "t_start": "s",
    "P_offset": "Pa",
    "tau_fill_s": "s",
}


# ---- masks -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class FillMasks:
    """Which samples of a fill enter the fit (boolean arrays over all samples).

    Attributes:
        window: samples before the source was shut (``source_off_index``).
        saturated: flow samples at the sensor's full scale or next to one (excluded).
        floor: flow samples at the sensor's zero (kept: censored readings, not dropouts).
        dropouts: isolated zero readings between readings > 0.1 L/min (excluded; none in
            the July files).
        shutoff_time_s: data time of the shut-off, s (None: never shut).
    """

    window: np.ndarray
    saturated: np.ndarray
    floor: np.ndarray
    dropouts: np.ndarray
    shutoff_time_s: float | None

    @property
    def pressure(self) -> np.ndarray:
        """Pressure samples used."""
        return self.window.copy()

    @property
    def flow(self) -> np.ndarray:
        """Flow samples used."""
        return self.window & ~self.saturated & ~self.dropouts

    def counts(self) -> dict[str, int]:
        """Sample counts of each mask (inside the window for saturated/floor/dropouts)."""
        w = self.window
        return {
            "n_samples": len(w),
            "n_window": int(w.sum()),
            "n_after_shutoff": int((~w).sum()),
            "n_saturated": int((self.saturated & w).sum()),
            "n_floor_kept": int((self.floor & w).sum()),
            "n_dropouts": int((self.dropouts & w).sum()),
            "n_P": int(self.pressure.sum()),
            "n_flow": int(self.flow.sum()),
        }


def source_off_index(
    t: np.ndarray, P_gauge: np.ndarray, flow: np.ndarray, floor_lpm: float = FLOOR_LPM
) -> int:
    """Index of the first sample after the source was shut, else ``len(t)``.

    Shut-off: at least ``SHUTOFF_MIN_SAMPLES`` consecutive readings at the sensor's zero
    (≤ ``floor_lpm`` L/min) over which the gauge pressure falls by more than
    ``SHUTOFF_MIN_DROP`` of its level and ``SHUTOFF_MIN_DROP_PA`` (a zero-flow trough of a
    running source keeps the pressure). Units: s, Pa gauge, m³/s.
    """
    n = len(t)
    low = np.asarray(flow) <= floor_lpm * M3_S_PER_LPM
    k = SHUTOFF_MIN_SAMPLES
    for i in range(n - k + 1):
        if low[i : i + k].all():
            p0, p1 = float(P_gauge[i]), float(P_gauge[i + k - 1])
            if p0 > 0 and (p0 - p1) > max(SHUTOFF_MIN_DROP * p0, SHUTOFF_MIN_DROP_PA):
                return i
    return n


def fill_masks(
    trial: Trial,
    *,
    saturation_lpm: float = SATURATION_LPM,
    half_width: int = SMOOTHING_HALF_WIDTH,
) -> FillMasks:
    """The masks of a fill (see :class:`FillMasks` and the module docstring for the evidence).

    Args:
        trial: a fixed-volume fill (or any trial in the lab's format).
        saturation_lpm: flow at or above this (L/min) is clipped.
        half_width: neighbours (samples) of a clipped sample that are masked too.
    """
    d = trial.data
    t, P, f = d[T].to_numpy(), d[P_GAUGE].to_numpy(), d[FLOW].to_numpy()
    n = len(t)
    end = source_off_index(t, P, f)
    window = np.arange(n) < end
    sat = f >= saturation_lpm * M3_S_PER_LPM
    if half_width > 0 and sat.any():
        sat = np.convolve(sat.astype(float), np.ones(2 * half_width + 1), "same") > 0.5
    floor = f <= FLOOR_LPM * M3_S_PER_LPM
    nb = DROPOUT_NEIGHBOUR_LPM * M3_S_PER_LPM
    prev = np.r_[np.inf, f[:-1]]
    nxt = np.r_[f[1:], np.inf]
    dropouts = floor & (prev > nb) & (nxt > nb)
    return FillMasks(
        window=window,
        saturated=sat,
        floor=floor,
        dropouts=dropouts,
        shutoff_time_s=float(t[end]) if end < n else None,
    )


# ---- model-free views of the data ----------------------------------------------------------
def _plateau(trial: Trial, masks: FillMasks | None = None) -> tuple[float, float]:
    """Mean gauge pressure (Pa) and logged flow (m³/s) over the last ``PLATEAU_S`` of the
    window."""
    masks = masks or fill_masks(trial)
    d = trial.data
    t = d[T].to_numpy()
    w = masks.window
    t_end = float(t[w][-1])
    sel = w & (t >= t_end - PLATEAU_S)
    return float(d[P_GAUGE].to_numpy()[sel].mean()), float(d[FLOW].to_numpy()[sel].mean())


def leak_conductance(trial: Trial) -> float:
    """Leak of a fill seen directly: plateau flow / plateau gauge pressure [m³/(s·Pa)].

    On the plateau the vessel's gas content is steady, so the logged flow is what leaks out
    (in the model's reference-volume convention, flow gain 1).
    """
    P, f = _plateau(trial)
    return f / P


def rise_time(trial: Trial, lo: float = 0.3, hi: float = 0.9) -> float:
    """Time (s) for the gauge pressure to go from ``lo`` to ``hi`` of its plateau.

    A linear source and vessel (any Thevenin source, any linear sensor) give the same value at
    every regulator setting; the default 30–90 % avoids the first samples (the fill starts
    before the logging, at 17 % of the plateau in the low fill).
    """
    d = trial.data
    t, P = d[T].to_numpy(), d[P_GAUGE].to_numpy()
    P_pl, _ = _plateau(trial)
    times = []
    for frac in (lo, hi):
        i = int(np.argmax(P >= frac * P_pl))
        if i == 0:
            raise EtidError(f"trial {trial.id}: pressure starts above {frac:.0%} of its plateau")
        w = (frac * P_pl - P[i - 1]) / (P[i] - P[i - 1])
        times.append(t[i - 1] + w * (t[i] - t[i - 1]))
    return float(times[1] - times[0])


def load_line(trial: Trial, *, delay_s: float = 0.0) -> tuple[float, float, float]:
    """The static load line seen directly in the data: P_gauge = intercept + slope·flow.

    Least-squares line of gauge pressure on logged flow over the quasi-static part of a fill:
    the samples inside the fit window after the flow maximum (and after the last clipped
    sample), where the pressure approaches its plateau and the flow decays to the leak level.
    ``delay_s`` (s) first shifts the flow back by a sensor delay.

    Returns:
        (intercept [Pa gauge] ≈ Psource, slope [Pa·s/m³] ≈ −Rsource, r²). The sensor's lag
        makes the flow read high while it decays, so the slope underestimates Rsource.
    """
    masks = fill_masks(trial)
    d = trial.data
    t, P, f = d[T].to_numpy(), d[P_GAUGE].to_numpy(), d[FLOW].to_numpy()
    if delay_s:
        f = np.interp(t + delay_s, t, f)
    use = masks.window & ~masks.saturated & ~masks.dropouts
    i_peak = int(np.argmax(np.where(masks.window, f, -np.inf)))
    after = np.arange(len(t)) > i_peak
    if masks.saturated.any():
        after &= np.arange(len(t)) > int(np.flatnonzero(masks.saturated & masks.window).max())
    sel = use & after
    if sel.sum() < 3:
        raise EtidError(f"trial {trial.id}: fewer than 3 quasi-static samples for a load line")
    slope, intercept = np.polyfit(f[sel], P[sel], 1)
    pred = intercept + slope * f[sel]
    ss_res = float(np.sum((P[sel] - pred) ** 2))
    ss_tot = float(np.sum((P[sel] - P[sel].mean()) ** 2))
    return float(intercept), float(slope), 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan


# ---- the forward model -----------------------------------------------------------------------
def _options(structure: str) -> ModelOptions:
    if structure == STRUCTURE_CLOSED:
        return preset(PRESET_EVTMOD).replace(
            compartments=1,
            split="housing",
            L0_m=0.0,
            initial_moles_exclude_supply_line=False,
        )
    if structure == STRUCTURE_SUPPLY_LINE:
        return preset(PRESET_EVTMOD).replace(L0_m=0.0)
    raise EtidError(f"structure {structure!r}: expected one of {', '.join(STRUCTURES)}")


def _known(trial: Trial) -> dict[str, float]:
    """Known parameters: registry defaults overridden by the trial's rig."""
    vals = {n: REGISTRY[n].default for n in REGISTRY.model_names}
    vals.update({k: v for k, v in trial.rig.items() if k in vals})
    return vals


def _simulate_fill(
    v: Mapping[str, float], known: Mapping[str, float], structure: str, t_end: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Model time (s), sensed pressure (Pa abs) and source flow through the sensor (m³/s)."""
    P_atm = known["Patm"]
    Ps = P_atm + v["Psource_gauge"]
    Rs, G = v["Rsource"], v["G_leak"]
    if structure == STRUCTURE_CLOSED:
        R1 = Rs
        R1e = 1.0 / (1.0 / R1 + G)
        sim = {"Rsource": R1e}
    else:
        R1 = v["ET_Res_ratio"] * Rs
        R2 = Rs - R1
        R1e = 1.0 / (1.0 / R1 + G)
        sim = {"Rsource": R1e + R2, "ET_Res_ratio": R1e / (R1e + R2)}
    Ps_eq = (Ps / R1 + P_atm * G) * R1e  # Norton equivalent of source + leak
    values = {
        **known,
        **sim,
        "Psource": Ps_eq,
        "Vhousing": v["Vhousing"],
        "PBA_static": HELD_BREAKAWAY_PA,
        "PHalt_dyn": HELD_STOP_PA,
    }
    traj = simulate(
        ParameterSet(values, name="fill"),
        t_end=max(t_end, 10 * DT),
        dt=DT,
        options=_options(structure),
        record_every=RECORD_EVERY,
    )
    tm = traj["t"].to_numpy()
    P_sensor = traj["P_sensor"].to_numpy()
    f_sensor = physics.source_flow(Ps, traj["P_C1"].to_numpy(), R1)
    return tm, P_sensor, f_sensor


def _sensed(
    v: Mapping[str, float],
    known: Mapping[str, float],
    structure: str,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted logged gauge pressure (Pa) and logged flow (m³/s) at data times ``t``
    (the measurement model of :mod:`etid.model.sensors`, flow gain 1)."""
    t0 = v["t_start"]
    tm, P_sensor, f = _simulate_fill(v, known, structure, float(t[-1]) - t0 + 0.01)
    nu = {
        "t_start": t0,
        "P_offset": v["P_offset"],
        "flow_gain": 1.0,
        "flow_delay_s": v["flow_delay_s"],
        "flow_lag_s": v["flow_lag_s"] if v["flow_lag_s"] > 1e-5 else 0.0,
    }
    outputs = {"P_sensor": P_sensor, "f_source": f, "L": np.zeros_like(tm), "L_dot": 0.0 * tm}
    read = sensors.sensed_at(t, tm, outputs, nu, known["Patm"])
    return read["pressure"], read["flow"]


# ---- the fit ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class FillFit(SavedResult):
    """Least-squares identification of one fill (saved as ``schema = "etid.fill"``).

    Attributes:
        trial_id: the fill.
        structure: ``closed_vessel`` or ``supply_line``.
        free: names of the fitted parameters, in order.
        values: every parameter of the fill model (fitted and fixed): ``Psource_gauge`` [Pa
            gauge, as the July sensor reads], ``Psource`` [Pa abs, model Patm], ``Rsource``
            [Pa·s/m³], ``Vhousing`` [m³] (closed vessel: the total gas volume downstream of the
            flow sensor), ``V_total`` [m³], ``ET_Res_ratio``, ``G_leak`` [m³/(s·Pa)],
            ``flow_delay_s``, ``flow_lag_s``, ``t_start`` [s], ``P_offset`` [Pa] and
            ``tau_fill_s`` = V_total·Rsource/(RT·moles_per_m3) [s].
        stderr: Jacobian standard errors of the free parameters (same units).
        stderr_ar1: the same inflated for the residuals' lag-1 autocorrelation.
        correlation: correlation matrix of the free parameters.
        rmse: residual RMS of the used samples: ``P_gauge_Pa`` [Pa], ``flow_m3_s`` [m³/s].
        sigma: channel weights of the final pass (Pa, m³/s).
        n_used: samples used per channel (``P_gauge_Pa``, ``flow_m3_s``).
        masks: the :class:`FillMasks`; ``mask_counts`` their counts.
        success, message, nfev: from ``scipy.optimize.least_squares``.
        t, P_model, flow_model: data times and the fitted model's logged pressure (Pa
            gauge) and flow (m³/s), for figures.
    """

    SCHEMA: ClassVar[str] = "etid.fill"
    SCHEMA_VERSION: ClassVar[int] = 1
    WHAT: ClassVar[str] = "etid fixed-volume fill fit"

    trial_id: str
    structure: str
    free: tuple[str, ...]
    values: dict[str, float]
    stderr: dict[str, float]
    stderr_ar1: dict[str, float]
    correlation: pd.DataFrame
    rmse: dict[str, float]
    sigma: dict[str, float]
    n_used: dict[str, int]
    masks: FillMasks
    mask_counts: dict[str, int]
    success: bool
    message: str
    nfev: int
    t: np.ndarray = field(repr=False)
    P_model: np.ndarray = field(repr=False)
    flow_model: np.ndarray = field(repr=False)

    def row(self) -> dict[str, Any]:
        """One flat table row: values, ``<name>_se`` and ``<name>_se_ar1``, fit quality."""
        out: dict[str, Any] = {"trial": self.trial_id, "structure": self.structure}
        for k, v in self.values.items():
            out[k] = v
            if k in self.stderr:
                out[f"{k}_se"] = self.stderr[k]
                out[f"{k}_se_ar1"] = self.stderr_ar1[k]
        out["rmse_P_Pa"] = self.rmse[P_GAUGE]
        out["rmse_flow_lpm"] = self.rmse[FLOW] / M3_S_PER_LPM
        out["n_P"] = self.n_used[P_GAUGE]
        out["n_flow"] = self.n_used[FLOW]
        out.update(self.mask_counts)
        out["shutoff_time_s"] = self.masks.shutoff_time_s
        out["success"] = self.success
        return out


def fit_fill(
    trial: Trial | str,
    *,
    structure: str = STRUCTURE_CLOSED,
    fit_ratio: bool = False,
    leak: bool = True,
    flow_sensor: bool = True,
    fit_offset: bool = False,
    fixed: Mapping[str, float] | None = None,
    start: Mapping[str, float] | None = None,
    sigma_P_Pa: float = 50.0,
    sigma_flow_lpm: float = 0.2,
    reweight: bool = True,
    data_dir: str | Path | None = None,
) -> FillFit:
    """Fit Psource, Rsource and the vessel volume to one fixed-volume fill (least squares).

    Residuals of logged gauge pressure and logged flow (flow gain 1), each divided by its
    channel's noise level, on the masked samples (:func:`fill_masks`), minimised by
    ``scipy.optimize.least_squares`` (trust-region reflective, finite-difference Jacobian)
    from two starts. With ``reweight`` the channel weights are re-estimated from the first
    optimum's residual RMS and the fit repeated, so s² ≈ 1.

    Args:
        trial: a fill (:class:`~etid.trials.Trial` or a trial id such as ``jul23_fill_md``).
        structure: ``closed_vessel`` (one compartment) or ``supply_line`` (evtmod split).
        fit_ratio: also fit ``ET_Res_ratio`` (``supply_line`` only; else fixed at the
            registry default 0.3).
        leak: fit the leak conductance ``G_leak`` [m³/(s·Pa)] (else 0).
        flow_sensor: fit the flow sensor's delay and lag [s] (else both 0).
        fit_offset: also fit the pressure offset ``P_offset`` [Pa] (degenerate with
            Psource in a closed vessel).
        fixed: values to hold (any name of :attr:`FillFit.values`' fit variables).
        start: starting values (defaults: plateau + 200 Pa, 1e7 Pa·s/m³, 1.1 × CAD volume,
            the plateau leak, 0.03 s, 0.1 s, −0.02 s).
        sigma_P_Pa, sigma_flow_lpm: initial channel noise levels (Pa, L/min).
        reweight: re-estimate the channel weights and refit.
        data_dir: data folder when ``trial`` is an id.

    Returns:
        A :class:`FillFit`.
    """
    if isinstance(trial, str):
        trial = load_trial(trial, data_dir)
    if structure not in STRUCTURES:
        raise EtidError(f"structure {structure!r}: expected one of {', '.join(STRUCTURES)}")
    if fit_ratio and structure != STRUCTURE_SUPPLY_LINE:
        raise EtidError("fit_ratio: ET_Res_ratio exists only in the supply_line structure")
    masks = fill_masks(trial)
    d = trial.data
    t, P, f = d[T].to_numpy(), d[P_GAUGE].to_numpy(), d[FLOW].to_numpy()
    w = masks.window
    t_fit, P_fit, f_fit = t[w], P[w], f[w]
    mP, mF = masks.pressure[w], masks.flow[w]
    known = _known(trial)
    K = known["RT"] * known["moles_per_m3"]
    P_pl, f_pl = _plateau(trial, masks)
    vol_factor = 1.0 + known["Vsupply_fraction"] if structure == STRUCTURE_CLOSED else 1.0

    base = {
        "Psource_gauge": P_pl + 200.0,
        "Rsource": 1.0e7,
        "Vhousing": known["Vhousing"] * vol_factor,
        "ET_Res_ratio": REGISTRY["ET_Res_ratio"].default,
        "G_leak": max(f_pl / P_pl, 0.0) if leak else 0.0,
        "flow_delay_s": 0.03 if flow_sensor else 0.0,
        "flow_lag_s": 0.1 if flow_sensor else 0.0,
        "t_start": -0.02,
        "P_offset": 0.0,
    }
    free = ["Psource_gauge", "Rsource", "Vhousing"]
    if fit_ratio:
        free.append("ET_Res_ratio")
    if leak:
        free.append("G_leak")
    if flow_sensor:
        free += ["flow_delay_s", "flow_lag_s"]
    free.append("t_start")
    if fit_offset:
        free.append("P_offset")
    fixed = dict(fixed or {})
    bad = sorted(set(fixed) - set(base))
    if bad:
        raise EtidError(f"fixed: unknown fill parameter {bad[0]!r}: expected one of {list(base)}")
    base.update(fixed)
    free = [n for n in free if n not in fixed]
    scale = np.array([_BOX[n][0] for n in free])
    lo = np.array([_BOX[n][1] for n in free])
    hi = np.array([_BOX[n][2] for n in free])

    def unpack(x: np.ndarray) -> dict[str, float]:
        v = dict(base)
        v.update({n: float(xi) for n, xi in zip(free, x, strict=True)})
        return v

    def residuals(z: np.ndarray, sP: float, sF: float) -> np.ndarray:
        Pp, fp = _sensed(unpack(z * scale), known, structure, t_fit)
        return np.concatenate([(Pp - P_fit)[mP] / sP, (fp - f_fit)[mF] / sF])

    starts = [dict(base)]
    if "Rsource" in free:
        starts.append({**base, "Rsource": 3.0e7})
    if start:
        starts = [{**s, **start} for s in starts]
    sP, sF = sigma_P_Pa, sigma_flow_lpm * M3_S_PER_LPM
    best = None
    for s in starts:
        x0 = np.clip(np.array([s[n] for n in free]), lo, hi)
        r = least_squares(
            residuals, x0 / scale, bounds=(lo / scale, hi / scale), args=(sP, sF), diff_step=1e-4
        )
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None
    if reweight:
        res = best.fun
        nP = int(mP.sum())
        sP = sP * float(np.sqrt(np.mean(res[:nP] ** 2)))
        sF = sF * float(np.sqrt(np.mean(res[nP:] ** 2)))
        best = least_squares(
            residuals, best.x, bounds=(lo / scale, hi / scale), args=(sP, sF), diff_step=1e-4
        )
    x = best.x * scale
    v = unpack(x)
    Pp, fp = _sensed(v, known, structure, t)

    # standard errors from the Jacobian at the optimum, with the residual-correlation correction
    nP = int(mP.sum())
    cov = covariance(best.jac, best.fun, free, blocks=[nP, len(best.fun) - nP], scale=scale)
    se = cov.stderr
    corr = cov.correlation
    infl = math.sqrt(cov.inflation)
    se = np.sqrt(np.clip(np.diag(cov.uncorrected), 0.0, None))

    values = dict(v)
    values["Psource"] = known["Patm"] + v["Psource_gauge"]
    values["V_total"] = v["Vhousing"] * (
        1.0 + known["Vsupply_fraction"] if structure == STRUCTURE_SUPPLY_LINE else 1.0
    )
    values["tau_fill_s"] = values["V_total"] * v["Rsource"] / K
    stderr = {n: float(s) for n, s in zip(free, se, strict=True)}
    resP = (Pp - P)[masks.pressure]
    resF = (fp - f)[masks.flow]
    return FillFit(
        trial_id=trial.id,
        structure=structure,
        free=tuple(free),
        values=values,
        stderr=stderr,
        stderr_ar1={n: s * infl for n, s in stderr.items()},
        correlation=pd.DataFrame(corr, index=free, columns=free),
        rmse={P_GAUGE: float(np.sqrt(np.mean(resP**2))), FLOW: float(np.sqrt(np.mean(resF**2)))},
        sigma={P_GAUGE: sP, FLOW: sF},
        n_used={P_GAUGE: int(masks.pressure.sum()), FLOW: int(masks.flow.sum())},
        masks=masks,
        mask_counts=masks.counts(),
        success=bool(best.success),
        message=str(best.message),
        nfev=int(best.nfev),
        t=t,
        P_model=Pp,
        flow_model=fp,
    )


def fit_fills(
    data_dir: str | Path | None = None,
    *,
    ids: Sequence[str] = FILL_IDS,
    return_fits: bool = False,
    **fit_options: Any,
) -> pd.DataFrame | tuple[pd.DataFrame, list[FillFit]]:
    """Fit every fill (:func:`fit_fill` with ``fit_options``) and tabulate.

    One row per fill: the :meth:`FillFit.row` columns plus ``supply_psi`` (the file's
    regulator value, psi gauge), the data's own load line (``loadline_intercept_Pa``,
    ``loadline_slope_Pa_s_m3``, ``loadline_r2``), the model-free plateau leak
    ``G_leak_plateau`` [m³/(s·Pa)] and the 30–90 % pressure rise time ``rise_30_90_s``.
    ``table.attrs["consistency"]`` holds :func:`consistency` of the table.

    With ``return_fits`` also the :class:`FillFit` objects (for :func:`fills_figure`).
    """
    rows, fits = [], []
    for tid in ids:
        trial = load_trial(tid, data_dir)
        if trial.info.kind != KIND_FIXED_VOLUME:
            raise EtidError(f"trial {tid}: kind {trial.info.kind!r} (expected a fixed-volume fill)")
        ff = fit_fill(trial, **fit_options)
        row = ff.row()
        row["supply_psi"] = trial.info.supply_psi
        a, b, r2 = load_line(trial)
        row.update(loadline_intercept_Pa=a, loadline_slope_Pa_s_m3=b, loadline_r2=r2)
        row["G_leak_plateau"] = leak_conductance(trial)
        row["rise_30_90_s"] = rise_time(trial)
        rows.append(row)
        fits.append(ff)
    table = pd.DataFrame(rows)
    table.attrs["consistency"] = consistency(table)
    return (table, fits) if return_fits else table


def _spread(values: np.ndarray, se: np.ndarray) -> dict[str, float]:
    w = 1.0 / se**2
    mean = float(np.sum(w * values) / np.sum(w))
    chi2 = float(np.sum(w * (values - mean) ** 2))
    return {
        "weighted_mean": mean,
        "chi2": chi2,
        "dof": len(values) - 1,
        "max_over_min": float(values.max() / values.min()),
        "max_z": float(np.max(np.abs(values - mean) / se)),
    }


def consistency(table: pd.DataFrame, factor: float = 1.25) -> dict[str, Any]:
    """Do the fills share Rsource and the volume (same rig) while Psource differs?

    For Rsource, V_total and G_leak: the inverse-variance weighted mean over the fills, χ² of
    the fills about it (with the AR(1)-inflated errors), the largest |z| and max/min; a
    quantity is *determined* when every fill's error is below half its value, and *shared*
    when determined and χ²/dof ≤ 4 or max/min ≤ ``factor``. Psource must *differ*: its
    smallest gap between settings in units of the combined error.
    """
    out: dict[str, Any] = {}
    for name in ("Rsource", "V_total", "G_leak"):
        se_col = f"{name}_se_ar1" if f"{name}_se_ar1" in table else None
        if name == "V_total" and se_col is None and "Vhousing_se_ar1" in table:
            se_col = "Vhousing_se_ar1"
            scale = table["V_total"] / table["Vhousing"]
        else:
            scale = 1.0
        if se_col is None or name not in table:
            continue
        vals = table[name].to_numpy(float)
        se = (table[se_col] * scale).to_numpy(float)
        s = _spread(vals, se)
        s["determined"] = bool(np.all(se < 0.5 * np.abs(vals)))
        s["shared"] = s["determined"] and bool(
            s["chi2"] / max(s["dof"], 1) <= 4.0 or s["max_over_min"] <= factor
        )
        out[name] = s
    ps = table["Psource_gauge"].to_numpy(float)
    pse = table["Psource_gauge_se_ar1"].to_numpy(float)
    order = np.argsort(ps)
    gaps = [
        (ps[order[i + 1]] - ps[order[i]]) / math.hypot(pse[order[i + 1]], pse[order[i]])
        for i in range(len(ps) - 1)
    ]
    out["Psource_gauge"] = {"min_gap_sigma": float(min(gaps)) if gaps else math.nan}
    out["Psource_differs"] = bool(gaps and min(gaps) > 3.0)
    R = out.get("Rsource", {})
    V = out.get("V_total", {})
    if not (R.get("determined") and V.get("determined")):
        out["statement"] = (
            "Rsource or the volume is not determined by these fits (relative errors above "
            "50 %): no consistency statement is possible with this configuration."
        )
        return out
    gap = out["Psource_gauge"]["min_gap_sigma"]
    out["statement"] = (
        f"Psource differs between the settings (smallest gap {gap:.0f} σ). "
        f"V_total is {'shared' if V.get('shared') else 'NOT shared'} "
        f"(max/min {V.get('max_over_min', math.nan):.2f}, χ²/dof "
        f"{V.get('chi2', math.nan) / max(V.get('dof', 1), 1):.1f}); Rsource is "
        f"{'shared' if R.get('shared') else 'NOT shared'} (max/min "
        f"{R.get('max_over_min', math.nan):.2f}, χ²/dof "
        f"{R.get('chi2', math.nan) / max(R.get('dof', 1), 1):.1f}): "
        + (
            "one linear Thevenin source describes all three settings."
            if R.get("shared")
            else "the effective source resistance depends on the regulator setting — the "
            "source is not one linear Thevenin source over 5–40 kPa."
        )
    )
    return out


def classification_table(table: pd.DataFrame | None = None) -> pd.DataFrame:
    """How the fills separate measured from free parameters (one row per parameter).

    Columns: parameter, unit, registry_role (before), fills_value (mean over the fills, or
    per setting), fills_spread, cad_or_prior (registry default / Table 1 range),
    classification (after the fills) and note. ``table`` is a :func:`fit_fills` table
    (fitted when None).
    """
    if table is None:
        table = fit_fills()
    assert isinstance(table, pd.DataFrame)
    f_sup = REGISTRY["Vsupply_fraction"].default
    V = table["V_total"].to_numpy(float)
    R = table["Rsource"].to_numpy(float)
    G = table["G_leak"].to_numpy(float) if "G_leak" in table else np.zeros(len(table))
    ps = ", ".join(f"{p / 1e3:.2f}" for p in table["Psource_gauge"])
    cons = table.attrs.get("consistency") or consistency(table)
    r_shared = cons.get("Rsource", {}).get("shared", False)
    rows = [
        dict(
            parameter="Vhousing",
            unit="m³",
            registry_role=REGISTRY["Vhousing"].role,
            fills_value=float(V.mean() / (1 + f_sup)),
            fills_spread=float(V.std(ddof=1) / (1 + f_sup)) if len(V) > 1 else math.nan,
            cad_or_prior=REGISTRY["Vhousing"].default,
            classification="measured (rig)",
            note=f"V_total/(1 + {f_sup:g}) of the closed-vessel fits (total gas volume "
            f"{V.mean():.3e} m³ downstream of the flow sensor = housing + supply line); "
            "compare with the CAD value; isothermal model, flow gain 1",
        ),
        dict(
            parameter="Rsource",
            unit="Pa·s/m³",
            registry_role=REGISTRY["Rsource"].role,
            fills_value=float(np.exp(np.mean(np.log(R)))),
            fills_spread=float(R.max() / R.min()),
            cad_or_prior=str(REGISTRY["Rsource"].bounds),
            classification="measured (rig)" if r_shared else "measured per setting (effective)",
            note="geometric mean; spread = max/min over the settings. "
            + (
                "Shared by the settings: a rig property."
                if r_shared
                else "Grows with the setting: an effective, operating-point dependent value; "
                "the eversion fits' Table 1 range is 5–10× larger"
            ),
        ),
        dict(
            parameter="Psource",
            unit="Pa gauge",
            registry_role=REGISTRY["Psource"].role,
            fills_value=math.nan,
            fills_spread=math.nan,
            cad_or_prior=str(REGISTRY["Psource"].bounds),
            classification="measured per regulator setting",
            note=f"plateau + Rsource·leak: {ps} kPa gauge at the three settings; free per "
            "eversion trial unless its setting was one of these",
        ),
        dict(
            parameter="G_leak",
            unit="m³/(s·Pa)",
            registry_role="(not in the model)",
            fills_value=float(G.mean()),
            fills_spread=float(G.std(ddof=1)) if len(G) > 1 else math.nan,
            cad_or_prior=0.0,
            classification="measured (rig, July 2024)",
            note="leak ∝ gauge pressure; needed in any July mass balance (etid.flowgain)",
        ),
        dict(
            parameter="ET_Res_ratio",
            unit="1",
            registry_role=REGISTRY["ET_Res_ratio"].role,
            fills_value=math.nan,
            fills_spread=math.nan,
            cad_or_prior=str(REGISTRY["ET_Res_ratio"].bounds),
            classification="not identifiable from fills",
            note="the supply line (0.1·Vhousing) only adds a millisecond time constant: "
            "stays free (or fixed) for eversion",
        ),
        dict(
            parameter="flow sensor delay / lag",
            unit="s",
            registry_role="(not in the model)",
            fills_value=float(table["flow_delay_s"].mean()) if "flow_delay_s" in table else 0,
            fills_spread=float(table["flow_lag_s"].mean()) if "flow_lag_s" in table else 0,
            cad_or_prior=math.nan,
            classification="nuisance (sensor)",
            note="value = mean delay, spread column = mean first-order lag; the plateau "
            "oscillation gives a delay of 0.06–0.075 s",
        ),
    ]
    return pd.DataFrame(rows)
