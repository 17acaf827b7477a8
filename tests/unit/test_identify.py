"""The identification machinery on problems whose answer is known (etid.identify).

A toy problem stands in for a fit problem: two registry parameters (Kdrag, K2drag) in a
linear model y = Kdrag·x + K2drag·x² (identifiable; its profile interval is θ̂ ± 1.96·se
exactly), or entering only as a product y = Kdrag·K2drag·x (structurally non-identifiable:
the profile is flat and the path keeps the product).
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from etid.errors import EtidError
from etid.fitting.problem import FitProblem
from etid.identify import across, noise
from etid.identify import profile as prof
from etid.identify.local import local_analysis
from etid.identify.result import IdentifyOptions, IdentifyResult


class ToyProblem:
    """The parts of a FitProblem the identification uses, for a closed-form model."""

    free = ("Kdrag", "K2drag")
    nuisance = ()
    decision_names = free
    to_z = staticmethod(FitProblem.to_z)
    from_z = staticmethod(FitProblem.from_z)

    def __init__(self, kind: str, sigma: float = 0.05, n: int = 200, seed: int = 1) -> None:
        self.kind = kind
        self.t = np.linspace(0.0, 1.0, n)
        self.truth = {"Kdrag": 1.2, "K2drag": 0.8}
        rng = np.random.default_rng(seed)
        self.sigma = {"pressure": sigma}
        self.y = self.model(self.truth) + sigma * rng.standard_normal(n)
        self.options = SimpleNamespace(nuisance=(), min_threshold_gap_Pa=300.0)
        self.base = {}

    def model(self, v):
        x = self.t
        if self.kind == "product":
            return v["Kdrag"] * v["K2drag"] * x
        return v["Kdrag"] * x + v["K2drag"] * x**2

    def bounds(self, name: str) -> tuple[float, float]:
        return {"Kdrag": (0.5, 2.0), "K2drag": (0.25, 4.0)}[name]

    def z_bounds(self, names=None):
        names = names or self.decision_names
        return (
            np.array([self.to_z(n, self.bounds(n)[0]) for n in names]),
            np.array([self.to_z(n, self.bounds(n)[1]) for n in names]),
        )

    def fitted_signals(self):
        return ("pressure",)

    def residuals(self, values, profile=False, weighted=True):
        return (self.model(values) - self.y) / self.sigma["pressure"]

    def profiled(self, values):
        r = self.residuals(values)
        return float(r @ r), dict(values)

    def thresholds_ordered(self, values, gap=None):
        return True


def _optimum(problem: ToyProblem) -> tuple[dict[str, float], float]:
    from etid.identify.likelihood import Likelihood

    lik = Likelihood(problem)
    m = lik.minimise(dict(problem.truth), rounds=3)
    return m.values, m.chi2


@pytest.mark.parametrize("sigma", [0.05, 1e-4])
def test_linear_profile_interval_is_the_analytic_one(sigma: float) -> None:
    """Also for a parameter known to far less than the smallest step as a fraction of its
    bounds (σ = 1e-4: a standard error of 0.02 % of the range, like a pressure threshold's
    few pascals in 55 kPa): the steps follow the standard error, not the range."""
    problem = ToyProblem("linear", sigma=sigma)
    values, chi2 = _optimum(problem)
    x = problem.t
    A = np.column_stack([x, x**2]) / problem.sigma["pressure"]
    theta, *_ = np.linalg.lstsq(A, problem.y / problem.sigma["pressure"], rcond=None)
    se = np.sqrt(np.diag(np.linalg.inv(A.T @ A)))
    assert values["Kdrag"] == pytest.approx(theta[0], abs=0.02 * se[0])
    thr = noise.Thresholds(k=2, tau=1.0)
    rec = prof.profile(problem, "Kdrag", values, chi2, thr, se_z=se[0] / 2.0)
    prof.analyse(rec, thr, chi2)
    lo, hi = rec.ci["pointwise"]
    half = math.sqrt(thr.pointwise) * se[0]
    assert lo == pytest.approx(theta[0] - half, abs=0.05 * se[0])
    assert hi == pytest.approx(theta[0] + half, abs=0.05 * se[0])
    assert rec.verdict == prof.IDENTIFIABLE
    assert not rec.jagged
    inside = [v for v in rec.values if lo < v < hi]
    assert len(inside) >= 3  # the interval is read off points around it, not one step away
    # the simultaneous interval (2 parameters) is wider by sqrt(chi2_2 / chi2_1)
    slo, shi = rec.ci["simultaneous"]
    assert (shi - slo) / (hi - lo) == pytest.approx(
        math.sqrt(thr.simultaneous / thr.pointwise), rel=0.05
    )
    # and the local analysis agrees with the closed form
    loc = local_analysis(problem, values, tau=1.0)
    assert loc.stderr["Kdrag"] == pytest.approx(se[0], rel=0.02)
    assert loc.correlation[0][1] == pytest.approx(
        np.linalg.inv(A.T @ A)[0, 1] / (se[0] * se[1]), abs=0.02
    )


def test_product_is_flat_and_its_path_keeps_the_product() -> None:
    problem = ToyProblem("product")
    values, chi2 = _optimum(problem)
    thr = noise.Thresholds(k=2, tau=1.0)
    rec = prof.profile(problem, "Kdrag", values, chi2, thr)
    prof.analyse(rec, thr, chi2)
    assert rec.values[0] == pytest.approx(0.5) and rec.values[-1] == pytest.approx(2.0)
    assert rec.verdict == prof.STRUCTURAL
    assert rec.ci["pointwise"] == [None, None]
    product = np.asarray(rec.values) * np.asarray(rec.paths["K2drag"])
    assert np.ptp(product) < 0.01 * product.mean()
    loc = local_analysis(problem, values, tau=1.0)
    sloppiest = loc.sloppy[0]
    assert set(sloppiest.components) == {"Kdrag", "K2drag"}
    assert sloppiest.stderr_range > 1.0  # free within the bounds


def _record(x, d, bounds=(0.0, 10.0)) -> prof.ProfileRecord:
    return prof.ProfileRecord(
        name="Kdrag",
        values=list(map(float, x)),
        chi2=list(map(float, d)),
        paths={},
        value_opt=float(x[int(np.argmin(d))]),
        chi2_opt=float(min(d)),
        bounds=list(bounds),
    )


@pytest.mark.parametrize(
    ("x", "d", "verdict", "open_sides"),
    [
        ([1, 2, 3, 4, 5], [9, 3, 0, 3, 9], prof.IDENTIFIABLE, []),
        ([0, 2, 3, 4, 5], [1, 0.5, 0, 3, 9], prof.PRACTICAL, ["lower"]),
        ([0, 3, 5, 10], [0.1, 0.0, 0.2, 0.1], prof.STRUCTURAL, ["lower", "upper"]),
        ([0, 3, 5, 10], [2.0, 0.0, 0.2, 1.0], prof.PRACTICAL, ["lower", "upper"]),
    ],
)
def test_verdicts(x, d, verdict, open_sides) -> None:
    rec = prof.analyse(_record(x, d), noise.Thresholds(k=1, tau=1.0), 0.0)
    assert rec.verdict == verdict
    assert rec.open_sides == open_sides


def test_interval_interpolates_the_crossing_and_flags_a_jagged_profile() -> None:
    thr = noise.Thresholds(k=1, tau=1.0)
    c = thr.pointwise
    rec = prof.analyse(_record([1, 2, 3, 4, 5], [4 * c, c / 2, 0, c / 2, 4 * c]), thr, 0.0)
    lo, hi = rec.ci["pointwise"]
    f = (1 - math.sqrt(0.5)) / (2 - math.sqrt(0.5))  # linear in √Δχ² between the two points
    assert lo == pytest.approx(2 - f) and hi == pytest.approx(4 + f)
    assert not rec.jagged
    # a parabola sampled coarsely: the ends are exact however far the points around them lie
    x = np.array([0.0, 2.6, 3.0, 3.2, 6.0])
    par = prof.analyse(_record(x, ((x - 3.0) / 0.25) ** 2), thr, 0.0)
    half = 0.25 * math.sqrt(c)
    assert par.ci["pointwise"] == pytest.approx([3.0 - half, 3.0 + half])
    jag = prof.analyse(_record([1, 2, 3, 4, 5, 6], [9, 3, 0, 2, 1, 9]), thr, 0.0)
    assert jag.jagged and jag.max_drop == pytest.approx(1.0)
    # the corrected interval widens with τ
    wide = prof.analyse(_record([1, 2, 3, 4, 5], [40, 10, 0, 10, 40]), noise.Thresholds(1, 4.0), 0)
    assert wide.ci["pointwise"][1] > wide.ci["pointwise_naive"][1]


def test_effective_sample_size_of_ar1_noise() -> None:
    rng = np.random.default_rng(7)
    n, phi = 20000, 0.8
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0]
    for i in range(1, n):
        x[i] = phi * x[i - 1] + math.sqrt(1 - phi**2) * e[i]
    tau = noise.autocorrelation_time(x)
    assert tau == pytest.approx((1 + phi) / (1 - phi), rel=0.15)
    assert noise.autocorrelation_time(rng.standard_normal(n)) == pytest.approx(1.0, abs=0.15)
    nc = noise.correction({"pressure": x, "flow": rng.standard_normal(n)})
    assert 1.0 < nc.tau_pooled < tau
    assert nc.n_effective["pressure"] == pytest.approx(n / nc.tau["pressure"])
    thr = noise.Thresholds(k=3, tau=nc.tau_pooled)
    assert thr.pointwise_naive == pytest.approx(3.841, abs=1e-3)
    assert thr.simultaneous_naive == pytest.approx(7.815, abs=1e-3)
    assert thr.pointwise == pytest.approx(nc.tau_pooled * thr.pointwise_naive)


def _toy_result(tmp_path) -> IdentifyResult:
    problem = ToyProblem("linear")
    values, chi2 = _optimum(problem)
    thr = noise.Thresholds(k=2, tau=1.0)
    recs = {}
    for n in problem.free:
        recs[n] = prof.analyse(prof.profile(problem, n, values, chi2, thr), thr, chi2)
    recs["K2drag"].ci["pointwise"][1] = None  # an open end
    loc = local_analysis(problem, values, tau=1.0)
    return IdentifyResult(
        trial_id="toy",
        fit_file=None,
        fit_sha256="0" * 64,
        data_sha256="1" * 64,
        options=IdentifyOptions().to_dict(),
        profile_digest=IdentifyOptions().profile_digest(),
        likelihood="toy",
        signals=["pressure"],
        sigma=dict(problem.sigma),
        n_data=len(problem.t),
        estimated=list(problem.free),
        bounds={n: list(problem.bounds(n)) for n in problem.free},
        fit_values=dict(values),
        chi2_fit=chi2,
        optimum=dict(values),
        chi2_opt=chi2,
        chi2_ref=chi2,
        best=dict(values),
        noise=noise.correction({"pressure": problem.residuals(values)}).to_dict(),
        thresholds=thr.to_dict(),
        local=loc,
        profiles=recs,
    )


def test_json_summary_has_exactly_the_issue_schema(tmp_path) -> None:
    res = _toy_result(tmp_path)
    d = json.loads(json.dumps(res.machine_summary(1.5), allow_nan=False))
    assert set(d) == {"trial", "parameters", "correlation", "wall_s"}
    assert d["trial"] == "toy" and d["wall_s"] == 1.5
    for row in d["parameters"]:
        assert set(row) == {"name", "value", "ci95", "verdict", "bounds"}
        assert row["verdict"] in prof.VERDICTS
        assert len(row["ci95"]) == 2 and len(row["bounds"]) == 2
    k2 = next(r for r in d["parameters"] if r["name"] == "K2drag")
    assert k2["ci95"][1] is None
    assert set(d["correlation"]) == {"Kdrag", "K2drag"}
    assert d["correlation"]["Kdrag"]["Kdrag"] == pytest.approx(1.0)


def test_identify_result_round_trip_and_checksum(tmp_path) -> None:
    res = _toy_result(tmp_path)
    path = res.save(tmp_path / "toy.identify.json")
    back = IdentifyResult.load(path)
    assert back.to_dict() == res.to_dict()
    assert back.profiles["Kdrag"].ci == res.profiles["Kdrag"].ci
    assert back.local.sloppy[0].text == res.local.sloppy[0].text
    d = json.loads(path.read_text())
    d["chi2_ref"] = 0.0
    path.write_text(json.dumps(d))
    with pytest.raises(EtidError, match="checksum"):
        IdentifyResult.load(path)


def test_options_digest_ignores_which_parameters() -> None:
    a = IdentifyOptions(params=("Kdrag",))
    assert a.profile_digest() == IdentifyOptions().profile_digest()
    assert IdentifyOptions(max_points=3).profile_digest() != a.profile_digest()
    assert IdentifyOptions.from_dict(a.to_dict()) == a


def test_cochran_q_separates_agreeing_and_disagreeing_trials() -> None:
    x = np.array([1.0, 1.02, 0.99])
    agree = across.cochran(x, x - 0.1, x + 0.1)
    assert agree["p"] > 0.5 and agree["I2"] == 0.0
    y = np.array([1.0, 2.0, 3.0])
    disagree = across.cochran(y, y - 0.1, y + 0.1)
    assert disagree["p"] < 1e-6 and disagree["I2"] > 0.9


def test_pair_profile_of_the_linear_model_is_its_quadratic_form() -> None:
    from etid.identify.run import pair_profile

    problem = ToyProblem("linear")
    values, chi2 = _optimum(problem)
    thr = noise.Thresholds(k=2, tau=1.0)
    recs = [
        prof.analyse(prof.profile(problem, n, values, chi2, thr), thr, chi2) for n in problem.free
    ]
    pr = pair_profile(problem, ("Kdrag", "K2drag"), values, *recs, IdentifyOptions(), 0.0)
    x = problem.t
    A = np.column_stack([x, x**2]) / problem.sigma["pressure"]
    X, Y = np.meshgrid(pr.x, pr.y)
    d = np.stack([X - values["Kdrag"], Y - values["K2drag"]], axis=-1)
    expected = chi2 + np.einsum("...i,ij,...j->...", d, A.T @ A, d)
    assert np.asarray(pr.chi2) == pytest.approx(expected, rel=1e-6, abs=1e-6)


def test_sensitivities_of_the_exact_simulator_agree_with_the_smooth_model() -> None:
    """On the demo truth the exact simulator's central differences and the smooth model's
    CasADi derivatives point the same way in data space."""
    from etid.fitting.options import FitOptions
    from etid.fitting.problem import make_problem
    from etid.identify.local import smooth_check
    from etid.parameter_sets import parameter_set
    from etid.trials import load_trial

    problem = make_problem(load_trial("demo"), FitOptions(t_end_s=2.0))
    ps = parameter_set("demo")
    values = {n: ps[n] for n in problem.free} | {n: ps.values[n] for n in problem.nuisance}
    check = smooth_check(problem, values, smoothing=0.3)
    assert set(check.cosine) == set(problem.free)
    for name in ("Psource", "Rsource", "PBA_static", "Lmax"):
        if np.isfinite(check.cosine[name]):
            assert check.cosine[name] > 0.9, name
    assert check.norm_ratio["Psource"] == pytest.approx(1.0, rel=0.2)


def test_profiles_on_a_dask_cluster_are_saved_as_they_finish(tmp_path) -> None:
    """The same profiles from a Dask cluster as in-process (worker processes, the default
    engine, take ~20 s to start here: the benchmark and the real runs exercise them)."""
    from etid.identify.run import _profile_task, _run_profiles

    res = _toy_result(tmp_path)
    problem = ToyProblem("linear")
    thr = noise.Thresholds(k=2, tau=1.0)
    popts = IdentifyOptions(nm_maxfev=100).profile_options()
    tasks = [(problem, n, res.optimum, res.chi2_opt, thr, None, popts) for n in problem.free]
    expected = {t[1]: _profile_task(*t) for t in tasks}
    res.profiles = {}
    out = tmp_path / "toy.identify.json"
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False) as cluster:
        _run_profiles(tasks, res, thr, out, None, cluster.scheduler_address, False, 2)
    assert set(res.profiles) == set(problem.free)
    for n, rec in expected.items():
        assert res.profiles[n].values == pytest.approx(rec.values)
    assert set(IdentifyResult.load(out).profiles) == set(problem.free)


@pytest.mark.parametrize(
    ("argv", "expected"),
    [(["--help"], "95 % intervals"), (["identify", "--help"], "--sensitivity")],
)
def test_help_lists_identify(argv, expected, capsys) -> None:
    from etid.cli import main

    assert main(argv) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "identify" in out and expected in out


def test_the_likelihood_counts_the_measured_signals_only(tmp_path) -> None:
    """The reel speed is the length's derivative: the fit may weigh it (on a start-stop
    trial it does), the likelihood the intervals come from does not count it again; the
    fit's problem is left as it was, and an identification saved with another likelihood is
    not reused."""
    from etid.fitting.options import FitOptions
    from etid.fitting.problem import make_problem
    from etid.identify.likelihood import Likelihood
    from etid.identify.run import LIKELIHOOD, _previous, likelihood_problem
    from etid.trials import load_trial

    problem = make_problem(load_trial("demo"), FitOptions())
    assert "speed" in problem.fitted_signals()
    lp = likelihood_problem(problem, IdentifyOptions(dt_exact_s=1e-4))
    assert lp.fitted_signals() == ("pressure", "flow", "length")
    assert Likelihood(lp).signals == ("pressure", "flow", "length")
    assert lp.options.dt_exact_s == 1e-4 and problem.options.dt_exact_s != 1e-4
    assert "speed" in problem.fitted_signals() and lp.sigma is problem.sigma

    res = _toy_result(tmp_path)
    out = tmp_path / "toy.identify.json"
    res.likelihood = LIKELIHOOD
    res.save(out)
    assert _previous(out, res.fit_sha256, res.profile_digest) is not None
    res.likelihood = "Gaussian, every fitted signal counted"
    res.save(out)
    assert _previous(out, res.fit_sha256, res.profile_digest) is None
