"""Multiple shooting over the trial's own sample grid, solved by IPOPT (CasADi).

Decision variables (all O(1)): the free parameters and the nuisance parameters (``z``) and the
scaled model state at every sample time. Continuity: RK4 substeps of the smooth model carry
each node to the next (one SX function, expanded, mapped over the intervals). The first node
follows from the seed's initial conditions at data time ``t_start`` (the model starts from
rest; the first interval lasts −t_start). The cost is the weighted least squares of the
problem (pressure, flow, reel length over their noise levels) plus a tiny pull towards the
start that holds parameters the data cannot pin down. A hard constraint keeps the break-away
threshold above the stop threshold (PBA − PHalt ≥ gap), which stops IPOPT from parking the
mode half-way between GROWING and STUCK.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from etid.constants import L_DOT_REEL, SPLIT_SUPPLY_LINE
from etid.data.bursts import growing_fraction
from etid.errors import EtidError
from etid.fitting.problem import SIGNALS, FitProblem
from etid.model import exact, physics, sensors
from etid.model.registry import MODEL_INDEX, MODEL_NAMES, REGISTRY
from etid.model.smooth import Smoothing, SmoothModel

OUTPUTS = tuple(sensors.OUTPUTS.values())
"""The smooth model's outputs the sensors read (``P_sensor``, ``f_source``, ``L``, ``L_dot``)."""
GAP_WIDTHS = 4.0
"""Minimum threshold gap in smoothing widths of the pressure switching surfaces."""
FEASIBLE_VIOLATION = 1e-2
"""Largest scaled continuity violation of an iterate that may stand for a stage's result
(1e-2 of a state's scale: 1 mm of length, 100 Pa of pressure)."""


@dataclass
class StageResult:
    values: dict[str, float]
    status: str
    success: bool
    iterations: int
    cost: float
    smooth_predictions: dict[str, np.ndarray]
    wall_time_s: float
    smoothing: float
    states: np.ndarray


MOLES_SCALE_PA = 1e4
"""Scale of the moles states: 10 kPa of gauge pressure in the compartment's reference volume."""
MIN_GAUGE_PA = -8e4
"""Lowest gauge pressure a node's moles may stand for (about 21 kPa absolute: far below
anything the rig reaches, well above vacuum); in which volume: :func:`_state_scaling`."""


def _compartment_volumes(problem: FitProblem, V_et: float) -> tuple[float, float]:
    """(V_C1, V_C2) [m³] with the tube's volume ``V_et`` (one compartment: all in C1)."""
    p = problem.base
    V1, V2 = physics.compartment_volumes(
        p["Vhousing"], V_et, p["Vsupply_fraction"], problem.model_options.split == SPLIT_SUPPLY_LINE
    )
    if problem.model_options.compartments == 1:
        return V1 + V2, 0.0
    return V1, V2


def _state_scaling(
    problem: FitProblem, model: SmoothModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(offset, scale, lower, upper bound of the scaled state) of each state: lengths in 0.1 m,
    speeds in 0.1 m/s, moles as gauge pressure in 10 kPa of a reference volume (the tube's
    part of it: 1 m of tube), volumes in 0.1 L.

    A compartment's moles are bounded below by :data:`MIN_GAUGE_PA` in its reference volume,
    or, where the compartment is the tube alone (two compartments, housing split), in the
    tube's volume at its initial length ``L0_m``: a few thousandths of the reference one,
    where a bound in the reference volume would hold the first nodes' moles at tens of
    atmospheres in the short tube (and IPOPT stopped at its first iterate, on NaNs)."""
    p = problem.base
    RT, P_atm = p["RT"], p["Patm"]
    V_et_ref = 0.25 * math.pi * p["ET_radius"] ** 2
    V_ref = _compartment_volumes(problem, V_et_ref)
    V_fixed = _compartment_volumes(problem, 0.0)
    ref = {
        "L": (0.0, 0.1, -0.5, 30.0),
        "L_dot": (0.0, 0.1, -2.0, 30.0),
        "V_et": (0.0, 1e-4, -1.0, 100.0),
        "g": (0.0, 1.0, -0.2, 1.2),
        "theta": (0.0, 10.0, -10.0, 1e3),
        "theta_dot": (0.0, 10.0, -10.0, 1e3),
    }
    for k, (V, V0) in enumerate(zip(V_ref, V_fixed, strict=True)):
        smallest = V if V0 > 0.0 else problem.model_options.L0_m * V_et_ref
        lo = ((P_atm + MIN_GAUGE_PA) * smallest / V - P_atm) / MOLES_SCALE_PA if V > 0 else 0.0
        ref[f"N{k + 1}"] = (P_atm * V / RT, MOLES_SCALE_PA * V / RT, lo, 15.0)
    cols = np.array([ref[n] for n in model.state_names]).T
    return cols[0], cols[1], cols[2], cols[3]


def initial_states(
    problem: FitProblem,
    model: SmoothModel,
    values: Mapping[str, float],
    from_measurements: bool = True,
) -> np.ndarray:
    """Node states (nx × N) for a start: the exact simulation of the start, with the measured
    states (reel length, sensed pressure) taken from the data."""
    p = problem.model_vector(values)
    t0 = float(values.get("t_start", 0.0))
    rows = problem.exact_rows(p, t0)
    RT = p[MODEL_INDEX["RT"]]
    two = problem.model_options.compartments == 2
    X = {
        "L": rows[:, exact.C_L],
        "L_dot": rows[:, exact.C_LDOT],
        "V_et": rows[:, exact.C_VET],
        "g": (rows[:, exact.C_MODE] < 2).astype(float),
        "theta": rows[:, exact.C_TH],
        "theta_dot": rows[:, exact.C_THDOT],
    }
    if two:
        X["N1"] = rows[:, exact.C_P1] * rows[:, exact.C_V1] / RT
        X["N2"] = rows[:, exact.C_P2] * rows[:, exact.C_V2] / RT
    else:
        X["N1"] = rows[:, exact.C_P1] * (rows[:, exact.C_V1] + rows[:, exact.C_V2]) / RT
    if from_measurements:
        # measured states from the data: length, speed and the growing mode read off the reel
        # speed, and the sensed compartment's moles from the pressure (multiple shooting's
        # advantage: nodes start on the data even where the start parameters do not burst)
        P_atm = p[MODEL_INDEX["Patm"]]
        data = problem.trial.window(problem.options.t_end_s).data
        L_meas = problem.y["length"] - values.get("L_offset", 0.0)
        X["L"] = np.maximum(L_meas, rows[0, exact.C_L])
        v = data[L_DOT_REEL].to_numpy(float)
        if np.all(np.isfinite(v)):
            X["L_dot"] = np.maximum(v, 0.0)
        X["g"] = growing_fraction(data)
        A0 = X["V_et"][0] / max(X["L"][0], 1e-9) if X["L"][0] > 0 else 0.0
        X["V_et"] = X["V_et"][0] + A0 * (X["L"] - X["L"][0])
        P_meas = problem.y["pressure"] - values.get("P_offset", 0.0) + P_atm
        sensed = "N2" if two and problem.model_options.split == SPLIT_SUPPLY_LINE else "N1"
        V = rows[:, exact.C_V2] if sensed == "N2" else rows[:, exact.C_V1]
        if not two:
            V = rows[:, exact.C_V1] + rows[:, exact.C_V2]
        X[sensed] = P_meas * V / RT
    return np.vstack([X[n] for n in model.state_names])


def continuity_jacobian(F: ca.Function, offset: np.ndarray, scale: np.ndarray) -> ca.Function:
    """(∂g/∂ξ, ∂g/∂q)(ξ, q, h) of one interval's scaled continuity defect g = F(x, q, h)/scale
    at the scaled state ξ, x = offset + scale·ξ (SX; ``F``: the RK4 steps of an interval, as
    :meth:`etid.model.smooth.SmoothModel.rk4_function` builds it). The next node's −ξ is
    the identity's, added by the caller."""
    nx, nq = F.size1_in(0), F.size1_in(1)
    xi, q, h = ca.SX.sym("xi", nx), ca.SX.sym("q", nq), ca.SX.sym("h")
    g = F(ca.DM(offset) + ca.DM(scale) * xi, q, h) / ca.DM(scale)
    jac = ca.jacobian(g, ca.vertcat(xi, q))  # one graph for both blocks: shared sweeps
    return ca.Function(
        "continuity_jacobian",
        [xi, q, h],
        [jac[:, :nx], jac[:, nx:]],
        ["xi", "q", "h"],
        ["dg_dxi", "dg_dq"],
    )


class IterateRecorder(ca.Callback):
    """IPOPT iteration callback that keeps every iterate (x, f, constraint violation), so that
    a stage can return its best feasible iterate when a sharp stage wanders off."""

    def __init__(self, nx: int, ng: int, npar: int, g_lo: np.ndarray, g_hi: np.ndarray) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, ng, npar
        self.g_lo, self.g_hi = g_lo, g_hi
        self.iterates: list[tuple[float, float, np.ndarray]] = []
        self.construct("iterates", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        size = {
            "f": 1,
            "x": self.nx,
            "lam_x": self.nx,
            "g": self.ng,
            "lam_g": self.ng,
            "p": self.npar,
            "lam_p": self.npar,
        }.get(n, 0)
        return ca.Sparsity.dense(size, 1) if size else ca.Sparsity(0, 0)

    def eval(self, arg: list) -> list:
        x = np.array(arg[0]).ravel().copy()
        f = float(arg[1])
        g = np.array(arg[2]).ravel()
        viol = float(np.max(np.maximum(self.g_lo - g, g - self.g_hi), initial=0.0))
        self.iterates.append((f, viol, x))
        return [0]

    def best(self, max_violation: float) -> tuple[float, float, np.ndarray] | None:
        ok = [it for it in self.iterates if it[1] <= max_violation]
        return min(ok, key=lambda it: it[0]) if ok else None


class ShootingNLP:
    """The NLP of one continuation stage (built once per stage, solved from several starts)."""

    def __init__(
        self,
        problem: FitProblem,
        stage: Smoothing,
        max_step_s: float,
        max_iter: int = 60,
        hessian: str = "gauss-newton",
    ) -> None:
        t_build = time.perf_counter()
        self.problem = problem
        self.stage = stage
        model = SmoothModel(problem.model_options)
        self.model = model
        t = problem.t
        N = len(t)
        h = np.diff(t)
        n_sub = max(1, math.ceil(h.max() / max_step_s))
        lo_t = problem.bounds("t_start")[0] if "t_start" in problem.nuisance else 0.0
        n_sub0 = max(1, math.ceil((t[0] - lo_t) / max_step_s))

        names = problem.decision_names
        nz = len(names)
        z = ca.MX.sym("z", nz)
        Xi = ca.MX.sym("X", model.nx, N)
        off, sc, self.x_lo, self.x_hi = _state_scaling(problem, model)
        self.x_off, self.x_sc = off, sc
        X = ca.repmat(ca.DM(off), 1, N) + ca.repmat(ca.DM(sc), 1, N) * Xi

        # the dynamics see only the free model parameters q; known values are constants
        free_model = [n for n in names if n in MODEL_INDEX]
        q_sx = ca.SX.sym("q", len(free_model))
        base = problem.base.model_vector()
        p_sx = [
            q_sx[free_model.index(n)] if n in free_model else base[i]
            for i, n in enumerate(MODEL_NAMES)
        ]
        p_of_q = ca.Function("p_of_q", [q_sx], [ca.vertcat(*p_sx)])
        F = model.rk4_function(stage, n_sub, "F", p_of_q)
        F0 = model.rk4_function(stage, n_sub0, "F0", p_of_q)
        Y = model.output_function(stage, OUTPUTS, p_of_q)

        val = {n: problem.from_z(n, z[i]) for i, n in enumerate(names)}
        q = ca.vertcat(*[val[n] for n in free_model])
        p = p_of_q(q)
        t_start = val.get("t_start", 0.0)

        x_init = model.initial_state(p)
        x0 = F0(x_init, q, t[0] - t_start)
        Fmap = F.map(N - 1, "thread", 2)
        Xnext = Fmap(X[:, :-1], ca.repmat(q, 1, N - 1), ca.DM(h).T)
        g_cont = (Xnext - X[:, 1:]) / ca.repmat(ca.DM(sc), 1, N - 1)
        g_first = (x0 - X[:, 0]) / ca.DM(sc)

        Ymap = Y.map(N, "thread", 2)
        Yk = Ymap(X, ca.repmat(q, 1, N))
        P_atm = p[MODEL_INDEX["Patm"]]
        nu = {k: val.get(k, REGISTRY[k].default) for k in ("P_offset", "flow_gain", "L_offset")}
        if any(n.endswith(("_lag_s", "_delay_s")) for n in problem.nuisance):
            raise EtidError(
                "multiple shooting has no sensor lag or delay yet: expected them 0 "
                "(fit them on the exact simulator)"
            )
        outputs = {name: Yk[i, :].T for i, name in enumerate(OUTPUTS)}
        pred = sensors.readings(outputs, nu, P_atm, problem.t)
        w = problem.weights
        res = []
        for sgl in SIGNALS:
            if w.get(sgl, 0.0) == 0.0:
                continue
            wt = math.sqrt(w[sgl] / N) / problem.sigma[sgl]
            res.append(wt * (pred[sgl] - ca.DM(problem.y[sgl])))
        z_ref = ca.MX.sym("z_ref", nz)
        res.append(math.sqrt(problem.options.prior_weight) * (z - z_ref))
        e = ca.vertcat(*res)
        J = ca.sumsqr(e)

        g_list = [ca.vec(g_first), ca.vec(g_cont)]
        g_lo = [np.zeros(model.nx), np.zeros(model.nx * (N - 1))]
        g_hi = [np.zeros(model.nx), np.zeros(model.nx * (N - 1))]
        # the gap must exceed a few smoothing widths, or the smooth mode can sit half-way
        # between GROWING and STUCK (both sigmoids partly on)
        gap = max(
            problem.options.min_threshold_gap_Pa,
            GAP_WIDTHS * stage.smoothing * physics.SCALE_PRESSURE_PA,
        )
        if "PBA_static" in val or "PHalt_dyn" in val:
            PBA = p[MODEL_INDEX["PBA_static"]]
            PH = p[MODEL_INDEX["PHalt_dyn"]]
            g_list.append((PBA - PH) / 1e4)
            g_lo.append(np.array([gap / 1e4]))
            g_hi.append(np.array([np.inf]))

        w_all = ca.vertcat(z, ca.vec(Xi))
        g_all = ca.vertcat(*g_list)
        nlp = {"x": w_all, "f": J, "g": g_all, "p": z_ref}
        # the continuity constraints' Jacobian assembled from each interval's own (one SX
        # Jacobian, mapped), instead of CasADi's forward sweeps through the map (one per colour
        # of the columns, 2·nx + nz per interval): on tube1_t2's first stage 19 ms a call
        # instead of 56 (benchmarks/probe_shooting_jacobian.py)
        Gx, Gq = continuity_jacobian(F, off, sc).map(N - 1, "thread", 2)(
            Xi[:, :-1], ca.repmat(q, 1, N - 1), ca.DM(h).T
        )
        n_cont = model.nx * (N - 1)
        jac_cont = ca.horzcat(
            ca.mtimes(ca.vertcat(*ca.horzsplit(Gq, q.shape[0])), ca.jacobian(q, z)),
            ca.diagcat(*ca.horzsplit(Gx, model.nx)),
            ca.MX(n_cont, model.nx),
        ) - ca.horzcat(ca.DM(n_cont, nz + model.nx), ca.DM.eye(n_cont))
        jac_g = ca.vertcat(
            ca.jacobian(ca.vec(g_first), w_all),
            jac_cont,
            *[ca.jacobian(gi, w_all) for gi in g_list[2:]],
        )
        self.jac_g = ca.Function(
            "nlp_jac_g", [w_all, z_ref], [g_all, jac_g], ["x", "p"], ["g", "jac_g_x"]
        )
        # Gauss–Newton Hessian of the Lagrangian, 2·JᵀJ of the residuals (CasADi's sysid.py):
        # the continuity constraints' curvature is dropped, exact for a perfect fit.
        Je = ca.jacobian(e, w_all)
        sigma = ca.MX.sym("sigma")
        lam_g = ca.MX.sym("lam_g", nlp["g"].shape[0])
        hess = ca.Function(
            "nlp_hess_l",
            [w_all, z_ref, sigma, lam_g],
            [sigma * ca.triu(2 * ca.mtimes(Je.T, Je))],
            ["x", "p", "lam_f", "lam_g"],
            ["hess_gamma_x_x"],
        )
        opts = {
            "print_time": 0,
            "ipopt.print_level": int(problem.options.ipopt_print_level),
            "ipopt.max_iter": int(max_iter),
            "ipopt.sb": "yes",
            # a step into NaN (a compartment emptied) is IPOPT's to back off from, and it does:
            # CasADi's line per failed evaluation only when IPOPT's own output is asked for
            "show_eval_warnings": int(problem.options.ipopt_print_level) > 0,
            **{f"ipopt.{k}": v for k, v in problem.options.ipopt},
        }
        if hessian == "gauss-newton":
            opts["hess_lag"] = hess
        opts["jac_g"] = self.jac_g
        self.g_lo = np.concatenate(g_lo)
        self.g_hi = np.concatenate(g_hi)
        self.recorder = IterateRecorder(w_all.shape[0], self.g_lo.size, nz, self.g_lo, self.g_hi)
        opts["iteration_callback"] = self.recorder
        self.solver = ca.nlpsol("ms", "ipopt", nlp, opts)
        zlo, zhi = problem.z_bounds(names)
        self.w_lo = np.concatenate([zlo, np.tile(self.x_lo, N)])
        self.w_hi = np.concatenate([zhi, np.tile(self.x_hi, N)])
        self.pred_fn = ca.Function("pred", [w_all], [pred[k] for k in SIGNALS])
        self.names = names
        self.N = N
        self.build_time_s = time.perf_counter() - t_build

    def solve(
        self, values: Mapping[str, float], states: np.ndarray, z_ref: np.ndarray | None = None
    ) -> StageResult:
        """Solve from start ``values`` (physical units) and node ``states`` (nx × N)."""
        pr = self.problem
        z0 = np.array([pr.to_z(n, values[n]) for n in self.names], float)
        zlo, zhi = self.w_lo[: len(z0)], self.w_hi[: len(z0)]
        z0 = np.clip(z0, zlo, zhi)
        Xi0 = (states - self.x_off[:, None]) / self.x_sc[:, None]
        Xi0 = np.clip(Xi0, self.x_lo[:, None], self.x_hi[:, None])
        w0 = np.concatenate([z0, Xi0.T.ravel()])  # vec() is column-major: node after node
        zr = z0 if z_ref is None else z_ref
        t0 = time.perf_counter()
        self.recorder.iterates.clear()
        sol = self.solver(x0=w0, lbx=self.w_lo, ubx=self.w_hi, lbg=self.g_lo, ubg=self.g_hi, p=zr)
        wall = time.perf_counter() - t0
        st = self.solver.stats()
        w = np.array(sol["x"]).ravel()
        f_final = float(sol["f"])
        best = self.recorder.best(FEASIBLE_VIOLATION)
        if not st.get("success", False) and best is not None and best[0] < f_final:
            f_final, w = best[0], best[2]  # the stage wandered off: keep its best iterate
        zs = w[: len(z0)]
        vals = {n: float(pr.from_z(n, zs[i])) for i, n in enumerate(self.names)}
        Xi = w[len(z0) :].reshape(self.N, self.model.nx).T
        Xs = self.x_off[:, None] + self.x_sc[:, None] * Xi
        preds = {k: np.array(v).ravel() for k, v in zip(SIGNALS, self.pred_fn(w), strict=True)}
        return StageResult(
            values=vals,
            status=str(st.get("return_status", "unknown")),
            success=bool(st.get("success", False)),
            iterations=int(st.get("iter_count", -1)),
            cost=f_final,
            smooth_predictions=preds,
            wall_time_s=wall,
            smoothing=self.stage.smoothing,
            states=Xs,
        )
