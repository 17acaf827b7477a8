"""The likelihood of a fit problem on the exact simulator, and its conditional minimiser.

χ²(θ) = Σ_s Σ_i ((ŷ_si(θ) − y_si)/σ_s)² is the sum of squares of
:meth:`FitProblem.residuals <etid.fitting.problem.FitProblem.residuals>` (``weighted=False``;
the noise model is in :mod:`etid.identify.noise`). The sensor offsets and the flow gain enter
one signal each, linearly, so they are profiled out in closed form
(:meth:`FitProblem.profile_nuisance`); the optimiser sees the free parameters and the start
time, in the problem's O(1) variables z.

The minimiser is SciPy's ``least_squares`` (trust-region reflective, with the bounds) on that
residual vector, with a central-difference Jacobian whose step adapts per variable
(:data:`JACOBIAN_KAPPA`), followed by Nelder–Mead: the exact simulator switches modes on a
fixed grid (0.05 ms by default in the identification, 0.25 ms in the fits), so its residuals
are piecewise smooth with small jumps, and its basins are
narrow (a few pascals of a threshold) and strongly correlated.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize

from etid.fitting.problem import FitProblem

JACOBIAN_FIRST_STEP_Z = 1e-3
"""First central-difference step of the inner optimiser's Jacobian in the O(1) variables z."""
JACOBIAN_KAPPA = 3.0
"""Later steps: κ/‖∂r/∂z_i‖, a change of the residual vector by κ noise levels: large enough
to step over the switching grid's jumps, small enough to stay in the basin (the
stop threshold moves the χ² by 10³ for 20 Pa on a start-stop trial)."""
GAP_PENALTY_SCALE_PA = 10.0
"""A break-away threshold 10 Pa inside the fit's minimum gap above the stop threshold costs as
much as one residual of one noise level (the fit refuses such points outright)."""
LINEAR_NUISANCE = ("P_offset", "L_offset", "flow_gain")
"""Nuisance parameters profiled in closed form (each is linear in one signal)."""


def forward_jacobian(
    fun, z0: np.ndarray, step: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """Jacobian of ``fun`` at ``z0`` by forward differences (backward at an upper bound):
    the inner optimiser's, half the cost of central ones (the local analysis uses those)."""
    f0 = fun(z0)
    cols = []
    for i in range(len(z0)):
        z = z0.copy()
        z[i] = z0[i] + step[i] if z0[i] + step[i] <= upper[i] else max(z0[i] - step[i], lower[i])
        dz = z[i] - z0[i]
        cols.append((fun(z) - f0) / dz if dz != 0 else np.zeros_like(f0))
    return np.column_stack(cols)


@dataclass(frozen=True)
class Minimum:
    """A (conditional) minimum: χ², the values (every decision variable, profiled nuisance
    filled in), SciPy's evaluation count and status, and whether PBA − PHalt keeps the fit's
    minimum gap."""

    chi2: float
    values: dict[str, float]
    nfev: int
    status: int
    ordered: bool


class Likelihood:
    """χ² of a fit problem on the exact simulator (see the module docstring).

    ``held``: decision variables that are not estimated but held at the values given (a
    profiled parameter; a linear nuisance parameter held is then not profiled out either)."""

    def __init__(self, problem: FitProblem, held: Sequence[str] = ()) -> None:
        self.held = tuple(held)
        p = copy.copy(problem)
        linear_held = [n for n in self.held if n in LINEAR_NUISANCE]
        if linear_held:  # a held offset or gain is not profiled out
            p.options = replace(
                problem.options, nuisance=tuple(n for n in problem.nuisance if n not in linear_held)
            )
        self.problem = p
        self.signals = problem.fitted_signals()
        self.n = len(problem.t)
        self.estimated = tuple(
            n for n in problem.decision_names if n not in self.held and n not in LINEAR_NUISANCE
        )
        """What the optimiser varies: free parameters and t_start (unless held)."""
        self.profiled_out = tuple(
            n for n in problem.nuisance if n in LINEAR_NUISANCE and n not in self.held
        )

    # ---- evaluation --------------------------------------------------------------------
    def residuals(self, values: Mapping[str, float]) -> np.ndarray:
        """Noise-normalised residuals, linear nuisance profiled out (unless held)."""
        r = self.problem.residuals(values, profile=True, weighted=False)
        return np.where(np.isfinite(r), r, 1e6)

    def gap_violation(self, values: Mapping[str, float]) -> float:
        """How far [Pa] PBA − PHalt is below the fit's minimum gap (0 when it keeps it): the
        fit's one constraint, added to the optimiser's residuals as a stiff penalty."""
        if not {"PBA_static", "PHalt_dyn"} & set(self.problem.decision_names):
            return 0.0
        base = self.problem.base
        pba = values.get("PBA_static", base["PBA_static"])
        ph = values.get("PHalt_dyn", base["PHalt_dyn"])
        return max(0.0, self.problem.options.min_threshold_gap_Pa - (pba - ph))

    def penalised(self, values: Mapping[str, float]) -> np.ndarray:
        """The residuals with the gap penalty appended (what the optimiser minimises)."""
        pen = self.gap_violation(values) / GAP_PENALTY_SCALE_PA
        return np.append(self.residuals(values), pen)

    def chi2(self, values: Mapping[str, float]) -> float:
        r = self.residuals(values)
        return float(r @ r)

    def complete(self, values: Mapping[str, float]) -> dict[str, float]:
        """The values with the profiled-out nuisance filled in."""
        return dict(self.problem.profiled(values)[1]) | {
            k: v for k, v in values.items() if k in self.held
        }

    # ---- variables -------------------------------------------------------------------
    def z_of(self, values: Mapping[str, float], names: Sequence[str]) -> np.ndarray:
        return np.array([self.problem.to_z(n, values[n]) for n in names], float)

    def values_of(self, z: np.ndarray, names: Sequence[str], base: Mapping[str, float]) -> dict:
        out = dict(base)
        for i, n in enumerate(names):
            out[n] = float(self.problem.from_z(n, z[i]))
        return out

    def z_bounds(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        if not names:
            return np.zeros(0), np.zeros(0)
        return self.problem.z_bounds(list(names))

    # ---- minimisation ----------------------------------------------------------------
    def minimise(
        self,
        values: Mapping[str, float],
        rounds: int = 1,
        trf_nfev: int = 30,
        nm_maxfev: int = 800,
        kappa: float = JACOBIAN_KAPPA,
    ) -> Minimum:
        """Minimise χ² over the estimated variables from ``values`` (held ones kept):
        ``rounds`` of least squares (trust-region reflective, central differences with
        per-variable steps :data:`JACOBIAN_KAPPA`/‖∂r/∂z_i‖, i.e. steps that change the
        residuals by about κ noise levels; ``x_scale='jac'``) followed by Nelder–Mead from its
        end with a simplex of the same per-variable size (the simulator's jumps stop least
        squares early), until a round gains less than 0.01."""
        names = self.estimated
        base = dict(values)
        lo, hi = self.z_bounds(names)
        span = hi - lo
        z = np.clip(self.z_of(base, names), lo, hi)
        h = np.full(len(z), JACOBIAN_FIRST_STEP_Z)

        def fun(zz: np.ndarray) -> np.ndarray:
            return self.penalised(self.values_of(zz, names, base))

        def cost(zz: np.ndarray) -> float:
            r = fun(zz)
            return float(r @ r)

        def jac(zz: np.ndarray) -> np.ndarray:
            J = forward_jacobian(fun, zz, h, lo, hi)
            norm = np.linalg.norm(J, axis=0)
            h[:] = np.clip(kappa / np.maximum(norm, 1e-300), 1e-7 * span, 0.03 * span)
            return J

        c = cost(z)
        nfev, status = 1, 0
        for _ in range(rounds if names else 0):
            c_round = c
            res = optimize.least_squares(
                fun,
                z,
                jac=jac,
                bounds=(lo, hi),
                method="trf",
                x_scale="jac",
                ftol=1e-10,
                xtol=1e-10,
                gtol=1e-10,
                max_nfev=trf_nfev,
            )
            nfev += int(res.nfev) + int(res.njev or 0) * len(names)
            status = int(res.status)
            c_trf = cost(res.x)
            if c_trf < c:
                z, c = np.clip(res.x, lo, hi), c_trf
            if nm_maxfev > 0:
                simplex = [z]
                for i in range(len(z)):
                    zi = z.copy()
                    zi[i] = zi[i] + h[i] if zi[i] + h[i] <= hi[i] else zi[i] - h[i]
                    simplex.append(zi)
                nm = optimize.minimize(
                    cost,
                    z,
                    method="Nelder-Mead",
                    bounds=list(zip(lo, hi, strict=True)),
                    options={
                        "maxfev": nm_maxfev,
                        "initial_simplex": np.array(simplex),
                        "xatol": 1e-9,
                        "fatol": 1e-3,
                        "adaptive": True,
                    },
                )
                nfev += int(nm.nfev)
                if nm.fun < c:
                    z, c = np.clip(nm.x, lo, hi), float(nm.fun)
            if c_round - c < 1e-2:
                break
        v = self.values_of(z, names, base)
        full = self.complete(v)
        return Minimum(self.chi2(v), full, nfev, status, self.ordered(full))

    def explore(self, values: Mapping[str, float], maxfev: int, fraction: float = 0.02) -> Minimum:
        """Nelder–Mead from ``values`` with a simplex of ``fraction`` of each bound range: a
        wider look than :meth:`minimise`, for a start far from the optimum."""
        names = self.estimated
        base = dict(values)
        lo, hi = self.z_bounds(names)
        z0 = np.clip(self.z_of(base, names), lo, hi)

        def cost(zz: np.ndarray) -> float:
            r = self.penalised(self.values_of(zz, names, base))
            return float(r @ r)

        simplex = [z0]
        for i in range(len(z0)):
            zi = z0.copy()
            d = fraction * (hi[i] - lo[i])
            zi[i] = zi[i] + d if zi[i] + d <= hi[i] else zi[i] - d
            simplex.append(zi)
        nm = optimize.minimize(
            cost,
            z0,
            method="Nelder-Mead",
            bounds=list(zip(lo, hi, strict=True)),
            options={"maxfev": maxfev, "initial_simplex": np.array(simplex), "adaptive": True},
        )
        z = nm.x if nm.fun < cost(z0) else z0
        v = self.values_of(np.clip(z, lo, hi), names, base)
        full = self.complete(v)
        return Minimum(self.chi2(v), full, int(nm.nfev), int(nm.status), self.ordered(full))

    def ordered(self, values: Mapping[str, float]) -> bool:
        """PBA − PHalt keeps the fit's minimum gap (within twice the penalty scale)."""
        return self.gap_violation(values) <= 2.0 * GAP_PENALTY_SCALE_PA

    def blocks(self, values: Mapping[str, float]) -> dict[str, np.ndarray]:
        """The residuals of each fitted signal."""
        r = self.residuals(values)
        return {s: r[i * self.n : (i + 1) * self.n] for i, s in enumerate(self.signals)}
