"""The "10x flow rate hack": the flow-sensor gain from a gas mass balance, without any fit.

The seed's author multiplies the May 2024 flow by ten; "how large the factor really is has
never been established". This module measures the gain

    g = logged flow / true source flow        (the registry's ``flow_gain``)

of each eversion trial from pressure and reel length alone. The gas downstream of the flow
sensor (supply line + housing + everted tube) holds ``N = P_abs·V/RT`` moles with

    V(t) = V_fixed + π R² · L_e(t),   P_abs = P_gauge + Patm,

so the true source flow integrates (eq. 15, isothermal, in the model's convention) to

    ∫ f dt = ΔN / moles_per_m3 + ∫ G·P_gauge dt = Δ(P_abs·V)/K + G ∫ P_gauge dt,

with ``K = RT·moles_per_m3`` and a leak ``G`` (m³/(s·Pa)) out of the vessel. The gain is the
ratio of the integrated logged flow to this over the whole analysis interval (the integrated
form: no derivative of noisy data; the flow sensor's delay and lag only move gas between
neighbouring windows), split into ``n_windows`` equal windows for a bootstrap (explicit seed)
and cross-checked by the regression slope of cumulative logged flow on cumulative
mass-balance flow.

Assumptions and how they enter (see :class:`Assumptions`)
    * ``V_fixed`` — the gas volume the source feeds besides the tube: ``Vhousing·(1 +
      Vsupply_fraction)`` = 1.386e-3 m³ (CAD housing + the evtmod supply line, which lies
      downstream of the flow sensor: its gas is stored too). The fixed-volume fills
      (:mod:`etid.source`) measure 1.22–1.42e-3 m³ for this total. ±5 % in the systematics.
    * ``Patm`` — unknown (the author used 99 974 and 101 320 Pa). Since
      ``Δ(P_abs V) = Δ(P_gauge V) + Patm·ΔV``, it cancels in the pressure term and scales only
      the tube-volume term: a 1 % change of Patm changes g by ~0.7 % (the tube term is most of
      ΔN). Both author values are evaluated.
    * ``radius`` — ΔN grows with R²: 12.5 mm (registry), between 12.13 mm (the 1.5 in flat
      width's circumference) and 12.7 mm (the 1 in tunnel bore).
    * ``length_origin`` — the tube volume grows from the tip's first position (``start``,
      as the model's L = L_reel − L_offset) or only beyond the housing exit (``exit``,
      L_reel > 0); the tip starts 4–66 mm inside.
    * ``leak_G`` — the July rig leaks (the fills: 1.2e-9 m³/(s·Pa); ~1.3 L/min at 15 kPa) and
      without it the July gains come out 1.3–1.8. ``"fit"`` estimates g and G jointly from
      the windows (two regressors); :func:`gain_table` pools G per campaign.
    * ``flow_lag_s`` — a first-order sensor lag τ delays the integrated flow by τ·f; the
      cumulative logged flow is corrected by +τ·(f(t) − f(0)).

Conventions. ``K = RT·moles_per_m3`` = 2456 × 44.623 = 1.096e5 Pa is the model's reference
pressure converting volumetric flow to moles; it equals 101 325 Pa × 295.4 K / 273.15 K, i.e.
the model's flow is *standard* flow at 0 °C and 1 atm. A sensor reporting standard flow at
101 325 Pa and room temperature (295.4 K) would read ``K/101325`` = 1.082 times the model's
flow for the same moles: its true gain in the model's convention is 1.082, not 1.
``GainEstimate.g_standard = g·101325/K`` is the gain in that physical convention.

>>> from etid.analysis.flowgain import K_OVER_STANDARD
>>> round(K_OVER_STANDARD, 3)
1.082
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.integrate import cumulative_trapezoid

from etid.analysis.fills import FILL_IDS, leak_conductance, source_off_index
from etid.constants import FLOW, KIND_EVERSION, L_REEL, P_GAUGE, T
from etid.data import Trial, load_manifest
from etid.errors import EtidError
from etid.model.registry import REGISTRY
from etid.trials import load_trial

__all__ = [
    "AUTHOR_PATM",
    "K_OVER_STANDARD",
    "Assumptions",
    "GainEstimate",
    "eversion_ids",
    "gain_table",
    "mass_balance_gain",
    "mass_balance_series",
]

P_STANDARD = 101325.0
"""Standard pressure of a standard-flow sensor, Pa."""
K_MODEL = REGISTRY["RT"].default * REGISTRY["moles_per_m3"].default
"""The model's reference pressure RT·moles_per_m3, Pa (≈ 1.096e5)."""
K_OVER_STANDARD = K_MODEL / P_STANDARD
"""Gain in the model's convention of a perfect standard-flow sensor (101 325 Pa, room T)."""
AUTHOR_PATM = (99974.0, 101320.0)
"""The author's two atmospheric pressures (14.5 psi; the model's Patm), Pa."""
RADIUS_RANGE_M = (0.0381 * 2 / (2 * math.pi), 0.0254 / 2)
"""Tube radius bracket: the 1.5 in flat width's circumference / 2π, and the 1 in tunnel bore."""
V_FIXED_REL = 0.05
"""Relative uncertainty of the fixed gas volume."""
FLOW_LAG_RANGE_S = (0.0, 0.15)
"""Flow-sensor lag bracket, s (the July fills: 0.11–0.26 s lag, 0.06–0.075 s delay)."""
DEFAULT_SEED = 20240523
MAY = "2024-05"
JULY = "2024-07-23"
LEAK_FIT = "fit"


def eversion_ids(campaign: str | None = None) -> tuple[str, ...]:
    """Manifest ids of the eversion trials, of one campaign (``2024-05``, ``2024-07-23``) or
    all (May first)."""
    man = load_manifest()
    camps = (campaign,) if campaign else (MAY, JULY)
    return tuple(
        tid for c in camps for tid, i in man.items() if i.campaign == c and i.kind == KIND_EVERSION
    )


@dataclass(frozen=True)
class Assumptions:
    """What the mass balance assumes (SI units); None takes the trial's rig value.

    Attributes:
        Patm: atmospheric pressure, Pa.
        V_fixed: gas volume fed by the source besides the tube, m³ (None: Vhousing·(1 +
            Vsupply_fraction)).
        radius: tube radius, m (None: ET_radius).
        length_origin: ``start`` (tube volume from the tip's first position) or ``exit``
            (only beyond the housing exit, L_reel > 0).
        leak_G: leak conductance in true-flow units, m³/(s·Pa) gauge, or ``"fit"``.
        flow_lag_s: first-order flow-sensor lag corrected for, s.
        t_end_s: end of the analysis interval, s (None: the last sample before the source
            was shut).
    """

    Patm: float = 101320.0
    V_fixed: float | None = None
    radius: float | None = None
    length_origin: str = "start"
    leak_G: float | str = 0.0
    flow_lag_s: float = 0.0
    t_end_s: float | None = None

    def __post_init__(self) -> None:
        if self.length_origin not in ("start", "exit"):
            raise EtidError(f"length_origin={self.length_origin!r}: expected 'start' or 'exit'")
        if isinstance(self.leak_G, str) and self.leak_G != LEAK_FIT:
            raise EtidError(f"leak_G={self.leak_G!r}: expected a number in m³/(s·Pa) or 'fit'")


def _rig(trial: Trial, name: str) -> float:
    return float(trial.rig.get(name, REGISTRY[name].default))


def mass_balance_series(trial: Trial, assumptions: Assumptions | None = None) -> pd.DataFrame:
    """Cumulative flows of a trial over its analysis interval (m³, the model's convention).

    Columns: ``t`` [s]; ``logged`` = ∫ logged flow dt (+ the lag correction);
    ``stored`` = Δ(P_abs·V)/K (gas stored); ``leaked`` = ∫ P_gauge dt [Pa·s] (multiply by G);
    ``V`` [m³]; ``P_abs`` [Pa].
    """
    a = assumptions or Assumptions()
    d = trial.data
    t, Pg, f, L = (d[c].to_numpy() for c in (T, P_GAUGE, FLOW, L_REEL))
    end = source_off_index(t, Pg, f)
    if a.t_end_s is not None:
        end = min(end, int(np.searchsorted(t, a.t_end_s, side="right")))
    if end < 10:
        raise EtidError(f"trial {trial.id}: fewer than 10 samples in the analysis interval")
    t, Pg, f, L = t[:end], Pg[:end], f[:end], L[:end]
    V_fixed = a.V_fixed
    if V_fixed is None:
        V_fixed = _rig(trial, "Vhousing") * (1.0 + _rig(trial, "Vsupply_fraction"))
    R = a.radius if a.radius is not None else _rig(trial, "ET_radius")
    Le = L - L[0] if a.length_origin == "start" else np.maximum(L, 0.0)
    V = V_fixed + math.pi * R * R * Le
    K = _rig(trial, "RT") * _rig(trial, "moles_per_m3")
    P_abs = Pg + a.Patm
    stored = (P_abs * V - P_abs[0] * V[0]) / K
    logged = cumulative_trapezoid(f, t, initial=0.0) + a.flow_lag_s * (f - f[0])
    leaked = cumulative_trapezoid(Pg, t, initial=0.0)
    return pd.DataFrame(
        {"t": t, "logged": logged, "stored": stored, "leaked": leaked, "V": V, "P_abs": P_abs}
    )


def _window_increments(
    s: pd.DataFrame, n_windows: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = s["t"].to_numpy()
    edges = np.linspace(t[0], t[-1], n_windows + 1)
    idx = np.unique(np.clip(np.searchsorted(t, edges), 0, len(t) - 1))
    idx[0], idx[-1] = 0, len(t) - 1
    take = lambda c: np.diff(s[c].to_numpy()[idx])  # noqa: E731
    return take("logged"), take("stored"), take("leaked"), t[idx]


def _joint(dy: np.ndarray, dx: np.ndarray, dz: np.ndarray) -> tuple[float, float]:
    """(g, G): Δlogged = g·(Δstored + G·Δleaked) by least squares over the windows."""
    A = np.c_[dx, dz]
    coef, *_ = np.linalg.lstsq(A, dy, rcond=None)
    g, h = float(coef[0]), float(coef[1])
    return g, (h / g if g != 0 else math.nan)


@dataclass(frozen=True)
class GainEstimate:
    """The flow-sensor gain of one trial from the mass balance.

    Attributes:
        trial_id, campaign: the trial.
        value: g = ∫ logged flow / ∫ true source flow over the analysis interval
            (dimensionless, the model's flow convention).
        stderr: bootstrap standard deviation over the windows (explicit seed).
        systematic_low, systematic_high: value minus/plus the quadrature sum of the one-sided
            shifts of :attr:`systematic`.
        systematic: {assumption: (g at its low end, g at its high end)}.
        g_standard: value·101325/K, the gain in a standard-flow (101 325 Pa) convention.
        factor: 1/value, the factor the logged flow must be multiplied by.
        g_regression: slope of cumulative logged on cumulative true flow (through 0).
        leak_G: leak used, m³/(s·Pa).
        g_joint, g_joint_se, leak_G_joint, leak_G_joint_se: g and G fitted together
            from the windows, with bootstrap errors.
        g_no_leak: value with G = 0.
        n_windows, t_interval: windows and analysis interval [s].
        assumptions: the :class:`Assumptions` (as a dict).
        notes: method notes.
        series: cumulative series (:func:`mass_balance_series` plus ``true`` = stored +
            G·leaked) for figures.
    """

    trial_id: str
    campaign: str
    value: float
    stderr: float
    systematic_low: float
    systematic_high: float
    systematic: dict[str, tuple[float, float]]
    g_standard: float
    factor: float
    g_regression: float
    leak_G: float
    g_joint: float
    g_joint_se: float
    leak_G_joint: float
    leak_G_joint_se: float
    g_no_leak: float
    n_windows: int
    t_interval: tuple[float, float]
    assumptions: dict[str, Any]
    notes: str
    series: pd.DataFrame = field(repr=False)

    def row(self) -> dict[str, Any]:
        """One flat table row (systematic shifts as ``sys_<name>_low/high``)."""
        out = {
            k: v
            for k, v in asdict(self).items()
            if k not in ("series", "systematic", "assumptions", "notes", "t_interval")
        }
        out["t_start_s"], out["t_end_s"] = self.t_interval
        for k, (lo, hi) in self.systematic.items():
            out[f"sys_{k}_low"], out[f"sys_{k}_high"] = lo, hi
        return out


def _span(values: Any) -> tuple[float, float]:
    v = sorted(float(x) for x in values)
    return v[0], v[-1]


def _ratio(s: pd.DataFrame, G: float) -> float:
    true = s["stored"].to_numpy() + G * s["leaked"].to_numpy()
    return float(s["logged"].iloc[-1] / true[-1])


def mass_balance_gain(
    trial: Trial | str,
    *,
    n_windows: int = 12,
    n_boot: int = 2000,
    seed: int = DEFAULT_SEED,
    systematics: bool = True,
    leak_range: tuple[float, float] | None = None,
    data_dir: str | Path | None = None,
    **assumptions: Any,
) -> GainEstimate:
    """The flow-sensor gain g of an eversion trial from its pressure and reel length.

    Args:
        trial: an eversion trial (or its id).
        n_windows: equal-duration windows of the analysis interval, for the bootstrap and
            the joint (g, G) fit.
        n_boot: bootstrap resamples of the windows (``numpy.random.default_rng(seed)``).
        seed: the bootstrap's seed.
        systematics: also evaluate the systematic range (Patm: both author values; V_fixed
            ±5 %; radius 12.13–12.7 mm; the other length origin; flow lag 0–0.15 s; the
            leak over ``leak_range``).
        leak_range: (low, high) leak conductance for the systematics, m³/(s·Pa) (default:
            none when the leak is 0, else ±50 %).
        data_dir: data folder when ``trial`` is an id.
        **assumptions: fields of :class:`Assumptions` (``Patm``, ``V_fixed``, ``radius``,
            ``length_origin``, ``leak_G``, ``flow_lag_s``, ``t_end_s``).

    Returns:
        A :class:`GainEstimate`.
    """
    if isinstance(trial, str):
        trial = load_trial(trial, data_dir)
    a = Assumptions(**assumptions)
    s = mass_balance_series(trial, a)
    dy, dx, dz, edges = _window_increments(s, n_windows)
    nw = len(dy)
    g_j, G_j = _joint(dy, dx, dz)
    G = G_j if a.leak_G == LEAK_FIT else float(a.leak_G)
    value = _ratio(s, G)

    rng = np.random.default_rng(seed)
    boot = np.empty(n_boot)
    boot_j = np.empty((n_boot, 2))
    for b in range(n_boot):
        k = rng.integers(0, nw, nw)
        boot[b] = dy[k].sum() / (dx[k] + G * dz[k]).sum()
        boot_j[b] = _joint(dy[k], dx[k], dz[k])
    g_j_se, G_j_se = (float(np.nanstd(boot_j[:, i], ddof=1)) for i in range(2))
    if a.leak_G == LEAK_FIT:
        value, stderr = g_j, g_j_se
    else:
        stderr = float(np.std(boot, ddof=1))

    true = s["stored"].to_numpy() + G * s["leaked"].to_numpy()
    logged = s["logged"].to_numpy()
    g_reg = float(np.dot(true, logged) / np.dot(true, true))

    sysd: dict[str, tuple[float, float]] = {}
    if systematics:
        G_fixed = G

        def again(**changes: Any) -> float:
            aa = replace(a, **{"leak_G": G_fixed, **changes})
            return _ratio(mass_balance_series(trial, aa), float(aa.leak_G))

        sysd["Patm"] = _span(again(Patm=p) for p in AUTHOR_PATM)
        V0 = a.V_fixed or _rig(trial, "Vhousing") * (1.0 + _rig(trial, "Vsupply_fraction"))
        sysd["V_fixed"] = _span(again(V_fixed=V0 * (1 + x)) for x in (-V_FIXED_REL, V_FIXED_REL))
        sysd["radius"] = _span(again(radius=x) for x in RADIUS_RANGE_M)
        g_other = again(length_origin="exit" if a.length_origin == "start" else "start")
        sysd["length_origin"] = (min(g_other, value), max(g_other, value))
        sysd["flow_lag"] = _span(again(flow_lag_s=x) for x in FLOW_LAG_RANGE_S)
        if leak_range is None and G_fixed > 0:
            leak_range = (0.5 * G_fixed, 1.5 * G_fixed)
        if leak_range is not None:
            sysd["leak"] = _span(again(leak_G=x) for x in leak_range)
    lo_sq = sum(max(0.0, value - min(v)) ** 2 for v in sysd.values())
    hi_sq = sum(max(0.0, max(v) - value) ** 2 for v in sysd.values())

    ser = s.copy()
    ser["true"] = true
    notes = (
        f"integrated mass balance over {s['t'].iloc[0]:.2f}–{s['t'].iloc[-1]:.2f} s, "
        f"{nw} windows, {n_boot} bootstrap resamples (seed {seed}); leak "
        + (f"fitted jointly: {G:.3g} m³/(s·Pa)" if a.leak_G == LEAK_FIT else f"{G:.3g} m³/(s·Pa)")
        + f"; model convention K = {_rig(trial, 'RT') * _rig(trial, 'moles_per_m3'):.4g} Pa"
    )
    return GainEstimate(
        trial_id=trial.id,
        campaign=trial.info.campaign,
        value=value,
        stderr=stderr,
        systematic_low=value - math.sqrt(lo_sq),
        systematic_high=value + math.sqrt(hi_sq),
        systematic=sysd,
        g_standard=value * P_STANDARD / (_rig(trial, "RT") * _rig(trial, "moles_per_m3")),
        factor=1.0 / value,
        g_regression=g_reg,
        leak_G=G,
        g_joint=g_j,
        g_joint_se=g_j_se,
        leak_G_joint=G_j,
        leak_G_joint_se=G_j_se,
        g_no_leak=_ratio(s, 0.0),
        n_windows=nw,
        t_interval=(float(edges[0]), float(edges[-1])),
        assumptions={**asdict(a), "leak_G": G},
        notes=notes,
        series=ser,
    )


def _pooled_leak(estimates: Sequence[GainEstimate]) -> tuple[float, float, float, float]:
    """Pool the jointly fitted leaks that are determined (relative bootstrap error < 50 %).

    Returns (inverse-variance mean, its error scaled by the Birge ratio √(χ²/dof) when the
    trials scatter more than their errors, mean − 2·error, mean + 2·error), m³/(s·Pa).
    """
    G = np.array([e.leak_G_joint for e in estimates])
    se = np.array([e.leak_G_joint_se for e in estimates])
    ok = np.isfinite(G) & np.isfinite(se) & (se > 0) & (se < 0.5 * np.abs(G))
    if not ok.any():
        return 0.0, math.nan, 0.0, 0.0
    w = 1.0 / se[ok] ** 2
    mean = float(np.sum(w * G[ok]) / np.sum(w))
    err = 1.0 / math.sqrt(float(np.sum(w)))
    dof = int(ok.sum()) - 1
    if dof > 0:
        chi2 = float(np.sum(w * (G[ok] - mean) ** 2))
        err *= math.sqrt(max(1.0, chi2 / dof))
    return mean, err, max(0.0, mean - 2.0 * err), mean + 2.0 * err


def gain_table(
    data_dir: str | Path | None = None,
    *,
    ids: Sequence[str] | None = None,
    leak: str | float = "pooled",
    **options: Any,
) -> pd.DataFrame:
    """The gain of every eversion trial (May 2024 and the July 2024 control), one row each.

    ``leak="pooled"`` (default): a first pass fits g and the leak G jointly per trial; the
    determined leaks (relative error < 50 %) are pooled per campaign (inverse-variance mean,
    error scaled by the Birge ratio) and each trial's gain is then the integrated ratio with G
    fixed at its campaign's pooled value, the systematics spanning pooled ± 2 errors (for
    July widened to include the fills' plateau leaks, an independent measurement of the same
    rig). ``leak`` may also be ``"zero"``, ``"fit"`` (per trial) or a number (m³/(s·Pa)).

    Columns: :meth:`GainEstimate.row` plus ``tube``, ``supply_psi`` (psi gauge). The table's
    ``attrs["summary"]`` holds per-campaign means ± sd of g and 1/g, the pooled leaks and the
    July fills' plateau leak (:func:`etid.source.leak_conductance`) for comparison.
    """
    trials = {tid: load_trial(tid, data_dir) for tid in (ids or eversion_ids())}
    first = {tid: mass_balance_gain(tr, systematics=False, **options) for tid, tr in trials.items()}
    pooled: dict[str, tuple[float, float, float, float]] = {}
    for camp in sorted({e.campaign for e in first.values()}):
        pooled[camp] = _pooled_leak([e for e in first.values() if e.campaign == camp])
    try:
        fills_leak = [leak_conductance(load_trial(f, data_dir)) for f in FILL_IDS]
    except EtidError:
        fills_leak = []
    if fills_leak and JULY in pooled:  # the fills measure the July rig's leak independently
        m, e, lo, hi = pooled[JULY]
        pooled[JULY] = (m, e, min(lo, *fills_leak), max(hi, *fills_leak))
    rows = []
    for tr in trials.values():
        camp = tr.info.campaign
        if leak == "pooled":
            G, _, G_lo, G_hi = pooled[camp]
            est = mass_balance_gain(tr, leak_G=G, leak_range=(G_lo, G_hi), **options)
        elif leak == "zero":
            est = mass_balance_gain(tr, leak_G=0.0, **options)
        elif leak == LEAK_FIT:
            est = mass_balance_gain(tr, leak_G=LEAK_FIT, **options)
        else:
            est = mass_balance_gain(tr, leak_G=float(leak), **options)
        row = est.row()
        row["tube"] = tr.info.tube
        row["supply_psi"] = tr.info.supply_psi
        rows.append(row)
    table = pd.DataFrame(rows)
    summary: dict[str, Any] = {"leak_mode": leak}
    for camp, grp in table.groupby("campaign"):
        summary[str(camp)] = {
            "n": len(grp),
            "g_mean": float(grp["value"].mean()),
            "g_sd": float(grp["value"].std(ddof=1)) if len(grp) > 1 else math.nan,
            "factor_mean": float((1.0 / grp["value"]).mean()),
            "factor_sd": float((1.0 / grp["value"]).std(ddof=1)) if len(grp) > 1 else math.nan,
            "g_no_leak_mean": float(grp["g_no_leak"].mean()),
            "g_standard_mean": float(grp["g_standard"].mean()),
            "leak_pooled": pooled[str(camp)][0],
            "leak_pooled_se": pooled[str(camp)][1],
            "leak_range": pooled[str(camp)][2:],
        }
    summary["fills_leak_plateau"] = fills_leak
    table.attrs["summary"] = summary
    return table
