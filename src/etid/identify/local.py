"""Local analysis at the optimum: Fisher information, standard errors, correlations, and the
sloppy and stiff directions named in parameter terms.

The sensitivities are central differences of the exact simulator's noise-normalised
residuals (every decision variable, offsets and gain included, in the O(1) variables z) at
per-variable steps that change the residuals by a few noise levels, and at a tenth of them;
their disagreement (per variable, relative
to the column's norm) measures how far the hybrid model's switching makes the local picture
step-dependent. Fisher information F = JᵀJ (the noise model of :mod:`etid.identify.noise`);
covariance F⁻¹ (naive) and τ̄·F⁻¹ (corrected); physical units through dvalue/dz.

Directions: the eigenvectors of F in *range units* u = (z − z_lo)/(z_hi − z_lo) (one unit =
the whole bound range of a parameter), so that components are comparable across parameters.
A direction's corrected standard error 1/√(λ/τ̄) in range units says how far the data let the
combination move: ≪ 1 fixed, ≳ 1 free within the bounds.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from etid.fitting.covariance import central_jacobian
from etid.fitting.problem import FitProblem
from etid.identify.likelihood import JACOBIAN_KAPPA
from etid.model.registry import REGISTRY

STEP_Z = 1e-3
"""First central-difference step of the sensitivities in z; then per variable the step that
changes the residuals by about κ noise levels (:data:`etid.identify.likelihood.JACOBIAN_KAPPA`);
the check uses a tenth of it."""
NULL_EIGEN = 1e-10
"""Eigenvalues of F below this fraction of the largest are zero: no information at all."""
COMPONENT_MIN = 0.2
"""Components below this fraction of a direction's largest are left out of its name."""


@dataclass
class Direction:
    """An eigen-direction of the Fisher information (range units): its components by name
    (largest ±1), its corrected standard error in range units, and the words."""

    components: dict[str, float]
    stderr_range: float
    text: str


@dataclass
class SmoothCheck:
    """Exact-simulator sensitivities against the smooth model's CasADi derivatives, per free
    parameter: the cosine of the two residual-sensitivity columns (1: same direction in data
    space) and the ratio of their norms (smooth / exact), at ``smoothing``."""

    smoothing: float
    cosine: dict[str, float]
    norm_ratio: dict[str, float]
    wall_time_s: float


@dataclass
class LocalRecord:
    """The local analysis (see the module docstring): ``names`` of the decision variables,
    ``values`` at the optimum, ``stderr`` corrected and ``stderr_naive`` [physical units],
    ``covariance`` (corrected, physical units), ``correlation``, the Fisher eigenvalues (range
    units, ascending), ``sloppy`` and ``stiff`` directions, ``rank`` of F, and the step check:
    ``step_disagreement`` per variable."""

    names: list[str]
    values: dict[str, float]
    stderr: dict[str, float]
    stderr_naive: dict[str, float]
    covariance: list[list[float]]
    correlation: list[list[float]]
    eigenvalues: list[float]
    sloppy: list[Direction] = field(default_factory=list)
    stiff: list[Direction] = field(default_factory=list)
    rank: int = 0
    step_disagreement: dict[str, float] = field(default_factory=dict)
    se_z: dict[str, float] = field(default_factory=dict)
    """Corrected standard errors in z (the profiles' first steps)."""
    smooth: SmoothCheck | None = None
    """The sensitivities checked against the smooth model's CasADi derivatives."""

    def most_correlated_pair(self, among: list[str] | None = None) -> tuple[str, str, float]:
        """The pair with the largest |correlation| (restricted to ``among``)."""
        C = np.asarray(self.correlation)
        idx = [i for i, n in enumerate(self.names) if among is None or n in among]
        best = (self.names[idx[0]], self.names[idx[-1]], 0.0)
        for a in idx:
            for b in idx:
                if a < b and np.isfinite(C[a, b]) and abs(C[a, b]) > abs(best[2]):
                    best = (self.names[a], self.names[b], float(C[a, b]))
        return best


def _name_direction(v: np.ndarray, names: list[str], se: float) -> Direction:
    v = v / v[np.argmax(np.abs(v))]
    order = np.argsort(-np.abs(v))
    comps = {names[i]: float(v[i]) for i in order if abs(v[i]) >= COMPONENT_MIN}
    combo = ""
    for i, (n, c) in enumerate(comps.items()):
        mag = "" if abs(abs(c) - 1.0) < 0.05 else f"{abs(c):.2g}·"
        sign = ("−" if c < 0 else "") if i == 0 else (" − " if c < 0 else " + ")
        combo += f"{sign}{mag}{n}"
    if not np.isfinite(se):
        return Direction(comps, float(se), f"{combo} has no effect at all (zero information)")
    state = "fixed" if se < 0.05 else ("weakly fixed" if se < 0.5 else "free within the bounds")
    return Direction(comps, float(se), f"{combo} is {state} (±{se:.2g} of the bound ranges)")


def _undetermined(F: np.ndarray) -> np.ndarray:
    """Variables with weight in the null space of F (no information at all): a mask."""
    lam, vec = np.linalg.eigh(F)
    null = lam <= NULL_EIGEN * max(float(lam.max()), 0.0)
    if not null.any():
        return np.zeros(len(F), bool)
    return np.sum(vec[:, null] ** 2, axis=1) > 0.01


def local_analysis(
    problem: FitProblem, values: Mapping[str, float], tau: float, step: float = STEP_Z
) -> LocalRecord:
    """The local analysis at ``values`` (every decision variable) with the pooled correction
    ``tau``."""
    names = list(problem.decision_names)
    zlo, zhi = problem.z_bounds(names)
    zlo = np.where(np.isfinite(zlo), zlo, -30.0)
    z0 = np.array([problem.to_z(n, values[n]) for n in names], float)
    fixed = {k: v for k, v in values.items() if k not in names}

    def fun(z: np.ndarray) -> np.ndarray:
        v = {**fixed, **{n: float(problem.from_z(n, z[i])) for i, n in enumerate(names)}}
        return problem.residuals(v, weighted=False)

    span = zhi - zlo
    h = np.full(len(z0), step)
    for _ in range(3):  # steps that change the residuals by about κ noise levels
        J = central_jacobian(fun, z0, h, zlo, zhi)
        norm = np.linalg.norm(J, axis=0)
        h = np.clip(JACOBIAN_KAPPA / np.maximum(norm, 1e-300), 1e-7 * span, 0.03 * span)
    J = central_jacobian(fun, z0, h, zlo, zhi)
    J_fine = central_jacobian(fun, z0, h / 10, zlo, zhi)
    norms = np.linalg.norm(J, axis=0)
    disagreement = np.linalg.norm(J - J_fine, axis=0) / np.where(norms > 0, norms, 1.0)
    F = J.T @ J
    rank = int(np.linalg.matrix_rank(F))
    undetermined = _undetermined(F)
    keep = ~undetermined
    cov_z = np.full_like(F, np.nan)
    if keep.any():
        cov_z[np.ix_(keep, keep)] = np.linalg.pinv(F[np.ix_(keep, keep)])
    cov_z[undetermined, undetermined] = np.inf
    dvdz = np.array(
        [values[n] if REGISTRY[n].scale == "log" else REGISTRY[n].magnitude for n in names]
    )
    with np.errstate(invalid="ignore"):
        cov_naive = cov_z * np.outer(dvdz, dvdz)
    cov = tau * cov_naive
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se_naive = np.sqrt(np.clip(np.diag(cov_naive), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr[undetermined, :] = np.nan
    corr[:, undetermined] = np.nan
    # directions in range units
    D = zhi - zlo
    Fu = F * np.outer(D, D)
    lam, vec = np.linalg.eigh(Fu)
    lam = np.clip(lam, 0.0, None)
    with np.errstate(divide="ignore"):
        se_dir = np.where(lam > NULL_EIGEN * lam.max(), np.sqrt(tau / lam), np.inf)
    sloppy = [_name_direction(vec[:, i], names, se_dir[i]) for i in range(min(3, len(names)))]
    stiff = [
        _name_direction(vec[:, i], names, se_dir[i])
        for i in range(len(names) - 1, max(len(names) - 3, -1), -1)
    ]
    se_z = np.sqrt(np.clip(np.diag(tau * cov_z), 0.0, None))
    se_z = np.where(np.isfinite(se_z), se_z, np.nan)
    return LocalRecord(
        names=names,
        values={n: float(values[n]) for n in names},
        stderr=dict(zip(names, se.tolist(), strict=True)),
        stderr_naive=dict(zip(names, se_naive.tolist(), strict=True)),
        covariance=cov.tolist(),
        correlation=np.where(np.isfinite(corr), corr, np.nan).tolist(),
        eigenvalues=lam.tolist(),
        sloppy=sloppy,
        stiff=stiff,
        rank=rank,
        step_disagreement=dict(zip(names, disagreement.tolist(), strict=True)),
        se_z=dict(zip(names, se_z.tolist(), strict=True)),
    )


def smooth_check(
    problem: FitProblem,
    values: Mapping[str, float],
    smoothing: float = 0.3,
    mode_time_constant_s: float = 1.5e-3,
    max_step_s: float = 1e-3,
) -> SmoothCheck:
    """The check of :class:`SmoothCheck`: the smooth model (:mod:`etid.model.smooth`) is
    integrated by RK4 (steps ≤ ``max_step_s``) to the data's sample times inside one CasADi
    graph, and its sensor readings differentiated with respect to the free parameters by
    algorithmic differentiation; the exact simulator's columns are central differences (the
    local analysis's steps)."""
    import time

    import casadi as ca

    from etid.model.registry import MODEL_INDEX
    from etid.model.smooth import Smoothing, SmoothModel

    t0 = time.perf_counter()
    free = [n for n in problem.free if n in MODEL_INDEX]
    model = SmoothModel(problem.model_options)
    stage = Smoothing(smoothing, mode_time_constant_s)
    p_num = problem.model_vector(values)
    q = ca.MX.sym("q", len(free))
    p = ca.MX(ca.DM(p_num))
    for i, n in enumerate(free):
        p[MODEL_INDEX[n]] = q[i]
    F = model.rk4_function(stage, 1)
    Y = model.output_function(stage, ("P_sensor", "f_source", "L", "L_dot"))
    t_model = problem.t - float(values.get("t_start", 0.0))
    x = model.initial_state(p)
    t_now, outs = 0.0, []
    for ti in t_model:
        while t_now < ti - 1e-12:
            h = min(max_step_s, ti - t_now)
            x = F(x, p, h)
            t_now += h
        outs.append(Y(x, p))
    out = ca.horzcat(*outs).T  # samples × 4
    jac = ca.Function("J", [q], [ca.jacobian(ca.vec(out), q)])
    q0 = np.array([values[n] for n in free], float)
    Js = np.array(jac(q0))  # (4·N) × k, column-major blocks: P_sensor, f_source, L, L_dot
    n = len(problem.t)
    nu = {k: float(values.get(k, 0.0)) for k in ("flow_gain",)}
    gain = nu["flow_gain"] if "flow_gain" in values else 1.0
    blocks = {"pressure": (0, 1.0), "flow": (1, gain), "length": (2, 1.0), "speed": (3, 1.0)}
    rows = []
    for s in problem.fitted_signals():
        j, g = blocks[s]
        rows.append(Js[j * n : (j + 1) * n] * g / problem.sigma[s])
    J_smooth = np.vstack(rows)
    # dvalue/dz of each free parameter, to compare with the exact columns in z
    dvdz = np.array(
        [values[m] if REGISTRY[m].scale == "log" else REGISTRY[m].magnitude for m in free]
    )
    J_smooth = J_smooth * dvdz
    names = list(problem.decision_names)
    zlo, zhi = problem.z_bounds(names)
    z0 = np.array([problem.to_z(m, values[m]) for m in names], float)
    fixed = {k: v for k, v in values.items() if k not in names}

    def fun(z: np.ndarray) -> np.ndarray:
        v = {**fixed, **{m: float(problem.from_z(m, z[i])) for i, m in enumerate(names)}}
        return problem.residuals(v, weighted=False)

    span = zhi - zlo
    h = np.full(len(z0), STEP_Z)
    for _ in range(3):
        J = central_jacobian(fun, z0, h, zlo, zhi)
        h = np.clip(
            JACOBIAN_KAPPA / np.maximum(np.linalg.norm(J, axis=0), 1e-300), 1e-7 * span, 0.03 * span
        )
    J_exact = central_jacobian(fun, z0, h, zlo, zhi)[:, [names.index(m) for m in free]]
    cos, ratio = {}, {}
    for i, m in enumerate(free):
        a, b = J_exact[:, i], J_smooth[:, i]
        na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
        cos[m] = float(a @ b / (na * nb)) if na > 0 and nb > 0 else float("nan")
        ratio[m] = nb / na if na > 0 else float("nan")
    return SmoothCheck(smoothing, cos, ratio, time.perf_counter() - t0)
