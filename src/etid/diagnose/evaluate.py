"""The exact simulator's predictions of a trial's readings for many parameter vectors at once.

Rows come from :func:`etid.model.exact.run_batch` on a uniform grid (every ``grid_every``
steps of ``dt_s``, from the model's start), and the measurement model
(:func:`etid.model.sensors.sensed_at`: start time, delays and first-order lags) samples them
at the data's times. The offsets and the flow gain enter the readings linearly and are
profiled out in closed form on the fitted samples. The data, the base parameters (rig values)
and the O(1) scaling of the decision variables are those of a
:class:`~etid.fitting.problem.FitProblem`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from etid.diagnose.spec import ModelSpec
from etid.fitting.problem import FitProblem
from etid.model import exact, sensors
from etid.model.registry import MODEL_INDEX, NUISANCE_NAMES, REGISTRY
from etid.simulate import n_steps_for

SIGNALS = ("pressure", "flow", "length")
"""The signals the diagnosis fits and decomposes."""
DT_S = 2.5e-4
GRID_EVERY = 4
ORDERED = (("PHalt_dyn", "PBA_static", 300.0), ("F_halt0", "F_break0", 0.05))
"""(stop, break-away, minimum gap): threshold pairs kept ordered."""
BATCH = 48
"""Parameter vectors per parallel simulator call (bounds the memory of the rows)."""


def to_z(name: str, value: float) -> float:
    p = REGISTRY[name]
    if p.scale == "log":
        return float(np.log(max(value, 1e-300) / p.magnitude))
    return float((value - p.offset) / p.magnitude)


def from_z(name: str, z: float) -> float:
    return float(FitProblem.from_z(name, z))


@dataclass
class Predictions:
    """Readings at the data's times: ``y[signal]`` (m × n), with the profiled nuisance values
    per vector ``nuisance`` (list of dicts), and the model rows on the grid (optional)."""

    y: dict[str, np.ndarray]
    nuisance: list[dict[str, float]]
    modes: np.ndarray | None = None
    rows: np.ndarray | None = None
    t_model: np.ndarray | None = None


class Evaluator:
    """Predictions and residuals of one trial under one :class:`ModelSpec`.

    ``fit_mask``: the samples that are fitted (the rest are held out); ``explicit``: every
    free parameter is a decision variable (none profiled out), for a Jacobian."""

    def __init__(
        self, problem: FitProblem, spec: ModelSpec, fit_mask: np.ndarray, explicit: bool = False
    ) -> None:
        self.problem = problem
        self.spec = spec
        self.t = problem.t
        self.y = {s: problem.y[s] for s in SIGNALS}
        self.fit_mask = np.asarray(fit_mask, bool)
        base = problem.base.model_vector().copy()
        for k, v in spec.fixed.items():
            if k in MODEL_INDEX:
                base[MODEL_INDEX[k]] = v
        self.base_vector = base
        self.P_atm = float(base[MODEL_INDEX["Patm"]])
        self.names = spec.free if explicit else spec.decision
        lo, hi = zip(*(spec.bound(n) for n in self.names), strict=True) if self.names else ((), ())
        self.z_lo = np.array([self._zb(n, v) for n, v in zip(self.names, lo, strict=True)])
        self.z_hi = np.array([self._zb(n, v) for n, v in zip(self.names, hi, strict=True)])
        self.t_start_lo = spec.bound("t_start")[0] if "t_start" in spec.free else None

    @staticmethod
    def _zb(name: str, v: float) -> float:
        if REGISTRY[name].scale == "log" and v <= 0:
            return -30.0
        return to_z(name, v)

    # ---- values <-> decision vectors ---------------------------------------------------------
    def values(self, z: np.ndarray) -> dict[str, float]:
        """Physical values of a decision vector; the stop threshold is kept at least
        ``MIN_GAP`` below the break-away threshold (the hysteresis of eqs. 19, 20)."""
        v = {n: from_z(n, float(z[i])) for i, n in enumerate(self.names)}
        for lo_name, hi_name, gap in ORDERED:
            if lo_name in v or hi_name in v:
                hi_v = v.get(hi_name, self.base_vector[MODEL_INDEX[hi_name]])
                lo_v = v.get(lo_name, self.base_vector[MODEL_INDEX[lo_name]])
                if lo_v > hi_v - gap:
                    v[lo_name] = hi_v - gap
        return v

    def held_value(self, name: str) -> float:
        """The value the model holds for ``name`` when it is not a decision variable (the
        spec's fixed value, else the rig's, else the registry default)."""
        if name in MODEL_INDEX:
            return float(self.base_vector[MODEL_INDEX[name]])
        return float(self.nuisance({})[name])

    def z_of(self, values: Mapping[str, float]) -> np.ndarray:
        z = np.array([to_z(n, values[n]) for n in self.names], float)
        return np.clip(z, self.z_lo, self.z_hi)

    def model_vector(self, values: Mapping[str, float]) -> np.ndarray:
        p = self.base_vector.copy()
        for k, v in values.items():
            if k in MODEL_INDEX:
                p[MODEL_INDEX[k]] = v
        return p

    def nuisance(self, values: Mapping[str, float]) -> dict[str, float]:
        nu = {k: v for k, v in self.spec.fixed.items() if k in NUISANCE_NAMES}
        nu.update({k: v for k, v in values.items() if k in NUISANCE_NAMES})
        return sensors.nuisance_values(nu)

    # ---- the simulator ---------------------------------------------------------------------
    def _grid(self, t_starts: np.ndarray) -> tuple[int, np.ndarray]:
        t_first = float(min(t_starts.min(), 0.0))
        n = n_steps_for(float(self.t[-1] - t_first) + 4 * DT_S * GRID_EVERY, DT_S)
        return n, np.arange(0, n, GRID_EVERY, dtype=np.int64)

    def predict_values(
        self, values_list: Sequence[Mapping[str, float]], keep_rows: bool = False
    ) -> Predictions:
        """Readings for full value dicts (decision and profiled names; missing profiled
        ones are profiled out, given ones are kept)."""
        m = len(values_list)
        n_data = len(self.t)
        ys = {s: np.zeros((m, n_data)) for s in SIGNALS}
        nus: list[dict[str, float]] = []
        modes = np.zeros((m, n_data), np.int8)
        kept_rows = []
        P = np.stack([self.model_vector(v) for v in values_list])
        nu_all = [self.nuisance(v) for v in values_list]
        t_starts = np.array([nu["t_start"] for nu in nu_all])
        n_steps, rec = self._grid(t_starts)
        t_model = rec * DT_S
        for a in range(0, m, BATCH):
            rows = exact.run_batch(P[a : a + BATCH], self.spec.options, DT_S, n_steps, rec)
            for j in range(rows.shape[0]):
                i = a + j
                nu = dict(nu_all[i])
                for k in ("P_offset", "L_offset"):
                    nu[k] = 0.0
                nu["flow_gain"] = 1.0
                out = exact.outputs(rows[j])
                read = sensors.sensed_at(self.t, t_model, out, nu, self.P_atm)
                prof = self._profile(read, values_list[i], nu_all[i])
                ys["pressure"][i] = read["pressure"] + prof["P_offset"]
                ys["flow"][i] = read["flow"] * prof["flow_gain"]
                ys["length"][i] = read["length"] + prof["L_offset"]
                nus.append({**nu_all[i], **prof})
                idx = np.clip(
                    np.rint((self.t - nu["t_start"]) / (DT_S * GRID_EVERY)).astype(int),
                    0,
                    len(t_model) - 1,
                )
                modes[i] = rows[j][idx, exact.C_MODE].astype(np.int8)
                if keep_rows:
                    kept_rows.append(rows[j].copy())
        return Predictions(
            ys,
            nus,
            modes,
            np.stack(kept_rows) if keep_rows else None,
            t_model if keep_rows else None,
        )

    def _profile(
        self, read: Mapping[str, np.ndarray], values: Mapping[str, float], nu: Mapping[str, float]
    ) -> dict[str, float]:
        """Closed-form least squares of the profiled nuisance on the fitted samples."""
        w = self.fit_mask
        out = {k: float(nu[k]) for k in ("P_offset", "L_offset", "flow_gain")}
        for k in self.spec.profiled:
            if k in values:
                continue
            lo, hi = self.spec.bound(k)
            if k == "P_offset":
                v = np.mean(self.y["pressure"][w] - read["pressure"][w])
            elif k == "L_offset":
                v = np.mean(self.y["length"][w] - read["length"][w])
            else:
                f = read["flow"][w]
                with np.errstate(over="ignore", invalid="ignore"):  # a run that blew up
                    ff = float(np.dot(f, f))
                    v = float(np.dot(f, self.y["flow"][w]) / ff) if ff > 0 else 1.0
            out[k] = float(np.clip(v, lo, hi)) if np.isfinite(v) else float(nu[k])
        return out

    def predict(self, Z: np.ndarray, keep_rows: bool = False) -> Predictions:
        """Readings for decision vectors (rows of ``Z``)."""
        Z = np.atleast_2d(Z)
        return self.predict_values([self.values(z) for z in Z], keep_rows)

    # ---- residuals and likelihood ---------------------------------------------------------
    def residuals(self, pred: Predictions, i: int = 0) -> dict[str, np.ndarray]:
        """Model − data per signal (all samples) of prediction ``i``."""
        return {s: pred.y[s][i] - self.y[s] for s in SIGNALS}

    def full_values(self, z: np.ndarray, pred: Predictions, i: int = 0) -> dict[str, float]:
        """Decision values with the profiled nuisance of prediction ``i``."""
        v = self.values(z)
        v.update({k: pred.nuisance[i][k] for k in self.spec.profiled})
        return v
