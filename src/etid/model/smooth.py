"""Smooth model: the same physics in CasADi, with smoothed switching, for gradient-based fits.

The hybrid model's switching surfaces are smoothed with one *sharpness* (widths are the
physics module's ``SCALE_*`` constants times ``smoothing``; continuation lowers it):

- GROWING/STUCK hysteresis becomes a continuous mode state g ∈ [0, 1] (1 = growing),
  ``τ_g·ġ = s((P − P₂)/w)·(1 − g) − s((P₁ − P)/w)·g`` with a smooth step s. Between the
  thresholds both steps vanish and g holds its value: the hysteresis survives (a memoryless
  sigmoid would lose it).
- ``max(0, x)`` → x·σ(x/w) (exactly 0 at 0, x far above, 0⁻ far below);
  ``max(a, b)`` → b + (a − b)·σ((a − b)/w); steps → a C² quintic smoothstep over [−w, w],
  exactly 0 or 1 outside it (a logistic's tails would make the hysteresis leak: with
  ``τ_g`` of milliseconds even σ = 1 % switches the mode within a burst).
- TAUT/SLACK is blended by σ of the crumple excess (only when the reel is not frozen).
- L̇ ≥ 0 (the exact simulator's clamp) becomes L̈ ← σ(L̇/w)·L̈ + (1 − σ(L̇/w))·max(0, L̈).

States: L, L̇, N₁, (N₂), V_et, g, and θ, θ̇ when the reel is integrated (seed preset).
All forces, flows, volumes and thresholds are those of :mod:`etid.model.physics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from etid.model import physics
from etid.model.backend import bind
from etid.model.options import ModelOptions
from etid.model.registry import MODEL_NAMES


def _sigmoid(x):
    return 0.5 * (1.0 + ca.tanh(0.5 * x))


def _smoothstep(u):
    """C² step on [−1, 1] (quintic smoothstep): exactly 0 below −1 and 1 above 1, so a
    hysteresis band wider than the width holds the mode exactly (no leaky sigmoid tails)."""
    v = ca.fmin(ca.fmax(0.5 * (u + 1.0), 0.0), 1.0)
    return v * v * v * (v * (6.0 * v - 15.0) + 10.0)


def smooth_primitives(smoothing: float) -> dict:
    """Smooth versions of the physics module's switching primitives."""
    k = float(smoothing)

    def ramp(x, scale):
        return x * _sigmoid(x / (k * scale))

    def step(x, scale):
        return _smoothstep(x / (k * scale))

    def smax(a, b, scale):
        return b + ramp(a - b, scale)

    def interp(x, xs, ys):
        f = ca.interpolant("R_table", "linear", [np.asarray(xs, float)], np.asarray(ys, float))
        return f(x)

    return {
        "ramp": ramp,
        "step": step,
        "smax": smax,
        "interp": interp,
        "exp": ca.exp,
        "sin": ca.sin,
    }


@dataclass(frozen=True)
class Smoothing:
    """Sharpness of one continuation stage."""

    smoothing: float = 1.0
    """Width multiplier of every switching surface (1: pressure 100 Pa, force 0.05 N ...)."""
    mode_time_constant_s: float = 2e-3
    """τ_g of the mode state."""


class SmoothModel:
    """The CasADi right-hand side and sensor outputs of the model for given options.

    >>> from etid.model.options import preset
    >>> m = SmoothModel(preset("evtmod"))
    >>> m.state_names
    ('L', 'L_dot', 'N1', 'N2', 'V_et', 'g')
    """

    def __init__(self, options: ModelOptions) -> None:
        self.options = options
        two = options.compartments == 2
        names = ["L", "L_dot", "N1"] + (["N2"] if two else []) + ["V_et", "g"]
        if not options.reel_frozen_when_stuck:
            names += ["theta", "theta_dot"]
        if options.supply_dynamics:
            names += ["t"]  # model time, for a supply pressure that varies
        self.state_names = tuple(names)
        self.nx = len(names)
        self.np = len(MODEL_NAMES)

    def index(self, name: str) -> int:
        return self.state_names.index(name)

    # -- the physics, bound to smooth primitives ----------------------------------------------
    def _algebra(self, x, p, ph) -> dict:
        o = self.options
        enc = o.encoded()
        L_tab, R_tab = o.radius_arrays()
        s = {n: x[i] for i, n in enumerate(self.state_names)}
        L, L_dot, g = s["L"], s["L_dot"], s["g"]
        reel = not o.reel_frozen_when_stuck
        theta = s["theta"] if reel else 0.0 * L
        theta_dot = s["theta_dot"] if reel else 0.0 * L
        N2 = s["N2"] if o.compartments == 2 else 0.0 * L
        t = s["t"] if o.supply_dynamics else 0.0
        a = ph.algebra(t, L, L_dot, theta, theta_dot, s["N1"], N2, s["V_et"], p, enc, L_tab, R_tab)
        up = ph.step(a.x_switch - a.x_breakaway, a.switch_scale)
        down = ph.step(a.x_stuck - a.x_switch, a.switch_scale)
        if reel:
            slack = ph.step(a.crumple_excess - o.slack_threshold_m, physics.SCALE_LENGTH_M)
            a_grow = (1.0 - slack) * a.a_taut + slack * a.a_slack
            Lc = a.Lc
        else:
            slack = 0.0
            a_grow = a.a_taut
            Lc = 0.0 * L
        L_ddot = g * a_grow + (1.0 - g) * a.a_stuck
        moving = ph.step(L_dot, physics.SCALE_SPEED_M_S)  # the L̇ ≥ 0 clamp
        L_ddot = moving * L_ddot + (1.0 - moving) * ph.ramp(L_ddot, 1.0)
        out = a._asdict()
        out.update(up=up, down=down, L_ddot=L_ddot, slack=slack, Lc=Lc)
        out["P1"], out["P2"], out["V1"], out["V2"] = a.P_C1, a.P_C2, a.V_C1, a.V_C2
        return out

    def rhs(self, x, p, stage: Smoothing):
        """ẋ for states x and model parameters p (``MODEL_NAMES`` order)."""
        ph = bind(smooth_primitives(stage.smoothing))
        o = self.options
        alg = self._algebra(x, p, ph)
        s = {n: x[i] for i, n in enumerate(self.state_names)}
        g = s["g"]
        g_dot = (alg["up"] * (1.0 - g) - alg["down"] * g) / stage.mode_time_constant_s
        rates = {
            "L": s["L_dot"],
            "L_dot": alg["L_ddot"],
            "V_et": ph.tube_volume_rate(alg["A"], s["L_dot"]),
            "g": g_dot,
            "N1": alg["N1_dot"],
            "N2": alg["N2_dot"],
            "t": 1.0 + 0.0 * g,
        }
        if not o.reel_frozen_when_stuck:
            locked = g * (1.0 - alg["slack"])
            rates["theta"] = s["theta_dot"]
            taut_acc = o.payout_ratio * alg["L_ddot"] / p[physics.PARAM.rReel]
            rates["theta_dot"] = locked * taut_acc + (1.0 - locked) * alg["theta_ddot_brake"]
        return ca.vertcat(*[rates[n] for n in self.state_names])

    def outputs(self, x, p, stage: Smoothing) -> dict:
        """Algebraic quantities (pressures, flows, forces, thresholds) at state x."""
        return self._algebra(x, p, bind(smooth_primitives(stage.smoothing)))

    # -- initial state ------------------------------------------------------------------------
    def initial_state(self, p):
        """The seed's initial conditions (section 2.1) for parameters p (NumPy or CasADi)."""
        o = self.options
        L_tab, R_tab = o.radius_arrays()
        L, L_dot, theta, theta_dot, N1, N2, V_et = physics.initial_state(
            p, o.encoded(), L_tab, R_tab
        )
        vals = {
            "L": L,
            "L_dot": L_dot,
            "V_et": V_et,
            "g": 0.0,
            "theta": theta,
            "theta_dot": theta_dot,
            "N1": N1,
            "N2": N2,
            "t": 0.0,
        }
        return ca.vertcat(*[vals[n] for n in self.state_names])

    # -- integrators --------------------------------------------------------------------------
    def rk4_function(
        self, stage: Smoothing, n_sub: int, name: str = "F", p_of_q: ca.Function | None = None
    ) -> ca.Function:
        """F(x, q, h) → x after ``n_sub`` RK4 steps of h/n_sub (SX).

        ``p_of_q`` maps a reduced parameter vector q (e.g. only the free parameters) to the
        full model vector; without it q is the full vector (``MODEL_NAMES`` order).
        """
        x = ca.SX.sym("x", self.nx)
        nq = self.np if p_of_q is None else p_of_q.size1_in(0)
        q = ca.SX.sym("q", nq)
        p = q if p_of_q is None else p_of_q(q)
        h = ca.SX.sym("h")
        xdot = self.rhs(x, p, stage)
        f = ca.Function("f", [x, q], [xdot])
        dt = h / n_sub
        xk = x
        for _ in range(n_sub):
            k1 = f(xk, q)
            k2 = f(xk + 0.5 * dt * k1, q)
            k3 = f(xk + 0.5 * dt * k2, q)
            k4 = f(xk + dt * k3, q)
            xk = xk + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(name, [x, q, h], [xk], ["x", "q", "h"], ["xf"])

    def output_function(
        self, stage: Smoothing, names: tuple[str, ...], p_of_q: ca.Function | None = None
    ) -> ca.Function:
        """y(x, q): states or algebraic quantities ``names`` at state x."""
        x = ca.SX.sym("x", self.nx)
        nq = self.np if p_of_q is None else p_of_q.size1_in(0)
        q = ca.SX.sym("q", nq)
        p = q if p_of_q is None else p_of_q(q)
        alg = self.outputs(x, p, stage)
        cols = [x[self.index(n)] if n in self.state_names else alg[n] for n in names]
        return ca.Function("y", [x, q], [ca.vertcat(*cols)], ["x", "q"], ["y"])

    @cached_property
    def _sim_cache(self) -> dict:
        return {}

    def simulate(
        self,
        p: np.ndarray,
        t: np.ndarray,
        stage: Smoothing,
        max_step: float = 1e-3,
        outputs: tuple[str, ...] = ("P_sensor", "f_source", "L"),
    ) -> np.ndarray:
        """Integrate from the initial state with RK4 (steps ≤ max_step) and return the
        outputs at times ``t`` (s, starting at 0), shape (len(t), len(outputs))."""
        t = np.asarray(t, float)
        key = (stage, outputs)
        if key not in self._sim_cache:
            self._sim_cache[key] = (
                self.rk4_function(stage, 1),
                self.output_function(stage, outputs),
            )
        F1, Y = self._sim_cache[key]
        x = np.array(self.initial_state(p)).ravel()
        res = np.zeros((len(t), len(outputs)))
        t_now = 0.0
        for i, ti in enumerate(t):
            while t_now < ti - 1e-12:
                h = min(max_step, ti - t_now)
                x = np.array(F1(x, p, h)).ravel()
                t_now += h
            res[i] = np.array(Y(x, p)).ravel()
        return res
