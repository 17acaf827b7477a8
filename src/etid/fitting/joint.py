"""Joint fit across trials: physical parameters shared where physics says they are.

Sharing (``SHARING``): per tube, the tube's drag (Kdrag, K2drag), switching thresholds
(PBA_static, PHalt_dyn, threshold_taper) and length (Lmax); per rig, the source resistance
and its split (Rsource, ET_Res_ratio); per brake setting, the brake torque (Tau_coulomb).
Psource stays per trial — each trial logged its own regulator supply pressure — and so do the
nuisance parameters (flow gain, offsets, start time).

Method: block-coordinate descent on the summed exact-simulator cost of the trials (each
trial's own noise levels, offsets and gain profiled out as in the separate fits), started
from the medians of the separate fits; each block (one tube's parameters, the rig's, one brake
setting's, one trial's own) is minimised with Nelder–Mead (SciPy) over the trials it touches.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, ClassVar

import numpy as np
from scipy import optimize

from etid._io import code_version
from etid.fitting.problem import FitProblem, problem_from_result
from etid.fitting.result import FitResult, SavedResult, Scores

SHARING = {
    "tube": ("Kdrag", "K2drag", "PBA_static", "PHalt_dyn", "threshold_taper", "Lmax"),
    "rig": ("Rsource", "ET_Res_ratio"),
    "brake": ("Tau_coulomb",),
    "trial": ("Psource",),
}


def group_key(kind: str, trial: Any) -> str:
    info = trial.info
    if kind == "tube":
        return f"tube{info.tube}"
    if kind == "rig":
        return f"rig-{info.campaign}"
    if kind == "brake":
        return f"brake-{info.friction}"
    return trial.id


@dataclass
class JointResult(SavedResult):
    """Shared and per-trial values, and each trial's exact RMSE jointly and separately
    (saved as ``schema = "etid.joint"``)."""

    SCHEMA: ClassVar[str] = "etid.joint"
    SCHEMA_VERSION: ClassVar[int] = 1
    WHAT: ClassVar[str] = "etid joint fit"

    groups: dict[str, dict[str, float]]
    per_trial: dict[str, dict[str, float]]
    rmse_joint: dict[str, Scores]
    rmse_separate: dict[str, Scores]
    cost_joint: float
    cost_separate: float
    n_parameters_joint: int
    n_parameters_separate: int
    wall_time_s: float
    cycles: int
    version: dict[str, Any]
    created: str


class JointProblem:
    """Trials, their separate fits and the map from shared groups to trial parameters."""

    def __init__(self, fits: Sequence[FitResult], trials: Sequence[Any]) -> None:
        self.trials = list(trials)
        self.fits = {f.trial_id: f for f in fits}
        self.problems: dict[str, FitProblem] = {}
        self.values: dict[str, dict[str, float]] = {}
        for t in self.trials:
            f = self.fits[t.id]
            pr = problem_from_result(f, t)  # with the separate fit's noise levels
            self.problems[t.id] = pr
            self.values[t.id] = {**{n: f.parameters[n] for n in pr.free}, **f.nuisance}
        self.members: dict[str, list[str]] = {}
        names_of: dict[str, tuple[str, ...]] = {}
        for kind, names in SHARING.items():
            for t in self.trials:
                key = group_key(kind, t)
                self.members.setdefault(key, []).append(t.id)
                names_of[key] = names
        # start each group at the median of its trials' separate fits
        self.groups: dict[str, dict[str, float]] = {
            key: {n: float(np.median([self.values[t][n] for t in tids])) for n in names_of[key]}
            for key, tids in self.members.items()
        }
        for key in self.groups:
            self._apply(key)

    def _apply(self, key: str) -> None:
        for tid in self.members[key]:
            self.values[tid].update(self.groups[key])

    def trial_cost(self, tid: str) -> float:
        v = self.values[tid]
        if not self.problems[tid].thresholds_ordered(v):
            return 1e30
        cost, nu = self.problems[tid].evaluate(v)
        for k in ("P_offset", "flow_gain", "L_offset"):
            v[k] = nu[k]
        return cost

    def total_cost(self) -> float:
        return float(sum(self.trial_cost(t.id) for t in self.trials))

    def minimise_block(self, key: str, names: Sequence[str], maxfev: int) -> float:
        """Nelder–Mead over one block's parameters for the trials it touches."""
        tids = self.members[key]
        pr0 = self.problems[tids[0]]
        own = key in self.values  # a trial's own block: its values live on the trial
        current = self.values[key] if own else self.groups[key]
        names = list(names)
        zlo, zhi = pr0.z_bounds(names)
        z0 = np.clip([pr0.to_z(n, current[n]) for n in names], zlo, zhi)

        def cost(z: np.ndarray) -> float:
            vals = {n: float(pr0.from_z(n, z[i])) for i, n in enumerate(names)}
            if own:
                self.values[key].update(vals)
            else:
                self.groups[key].update(vals)
                self._apply(key)
            return float(sum(self.trial_cost(t) for t in tids))

        res = optimize.minimize(
            cost,
            z0,
            method="Nelder-Mead",
            bounds=list(zip(zlo, zhi, strict=True)),
            options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-6, "adaptive": True},
        )
        return float(cost(res.x))


def joint_fit(
    fits: Sequence[FitResult],
    trials: Sequence[Any],
    *,
    cycles: int = 3,
    maxfev: int = 500,
    progress: Callable[[str], None] = lambda _: None,
) -> JointResult:
    """Refit ``trials`` jointly from their separate ``fits`` (see the module docstring)."""
    t0 = time.perf_counter()
    jp = JointProblem(fits, trials)
    sep_cost = float(
        sum(
            jp.problems[t.id].evaluate(
                {
                    **{n: jp.fits[t.id].parameters[n] for n in jp.problems[t.id].free},
                    **jp.fits[t.id].nuisance,
                }
            )[0]
            for t in trials
        )
    )
    progress(f"separate fits: summed cost {sep_cost:.4g}; shared start {jp.total_cost():.4g}")
    for c in range(cycles):
        for kind, names in SHARING.items():
            keys = sorted({group_key(kind, t) for t in trials})
            for key in keys:
                block = list(names) + (["t_start"] if kind == "trial" else [])
                jp.minimise_block(key, block, maxfev)
        progress(f"cycle {c + 1}/{cycles}: summed cost {jp.total_cost():.4g}")
    total = jp.total_cost()
    rmse_joint, rmse_sep = {}, {}
    for t in trials:
        pr = jp.problems[t.id]
        rmse_joint[t.id] = pr.exact_scores(jp.values[t.id])
        rmse_sep[t.id] = jp.fits[t.id].rmse["exact"]
    n_sep = sum(len(jp.problems[t.id].decision_names) for t in trials)
    n_shared = sum(len(v) for k, v in jp.groups.items() if k not in {t.id for t in trials})
    n_local = sum(len(jp.problems[t.id].nuisance) + len(SHARING["trial"]) for t in trials)
    return JointResult(
        groups={k: dict(v) for k, v in jp.groups.items() if k not in {t.id for t in trials}},
        per_trial={t.id: dict(jp.values[t.id]) for t in trials},
        rmse_joint=rmse_joint,
        rmse_separate=rmse_sep,
        cost_joint=total,
        cost_separate=sep_cost,
        n_parameters_joint=n_shared + n_local,
        n_parameters_separate=n_sep,
        wall_time_s=time.perf_counter() - t0,
        cycles=cycles,
        version=code_version(),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )
