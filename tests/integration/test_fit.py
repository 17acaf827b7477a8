"""Fitting: synthetic recovery, validation on the exact simulator, saved fits, batches."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid.cli import main
from etid.fitting.batch import fit_and_save, fit_many, is_current
from etid.fitting.fit import fit
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem, problem_from_result
from etid.fitting.result import FitResult
from etid.parameter_sets import parameter_set
from etid.report.figures.fit import fit_figure
from etid.trials import load_trial

TRUTH = parameter_set("demo")
RECOVER = ("Psource", "Rsource", "Kdrag", "PBA_static", "PHalt_dyn")
FREE_OTHERS = ("ET_Res_ratio", "K2drag", "threshold_taper", "Tau_coulomb", "Lmax")


@pytest.fixture(scope="module")
def demo_fit(tmp_path_factory: pytest.TempPathFactory) -> tuple[FitResult, Path]:
    """A fit of the synthetic demo trial (truth known), 3.5 s window: two bursts."""
    out = tmp_path_factory.mktemp("fits")
    trial = load_trial("demo")
    others = {n: TRUTH[n] for n in TRUTH.values if n not in RECOVER and n in FREE_OTHERS}
    opts = FitOptions.quick(free=RECOVER, fixed=tuple(others.items()), t_end_s=3.5, seed=1)
    res, path, skipped = fit_and_save(trial, opts, out_dir=out, figure=fit_figure)
    assert not skipped
    return res, path


def test_a_fit_in_worker_processes_is_the_fit_made_here(
    demo_fit: tuple[FitResult, Path],
) -> None:
    """``jobs=2``: the multiple-shooting starts are solved in two worker processes; the result
    is the one the fixture made in this process, to the last digit."""
    res, _ = demo_fit
    opts = FitOptions.from_dict(res.fit_options)
    pooled = fit(make_problem(load_trial("demo"), opts), jobs=2)
    assert pooled.parameters == res.parameters
    assert pooled.nuisance == res.nuisance
    assert [s.exact_cost for s in pooled.solver.starts] == [s.exact_cost for s in res.solver.starts]
    assert pooled.rmse["exact"] == res.rmse["exact"]


def test_synthetic_recovery(demo_fit: tuple[FitResult, Path]) -> None:
    """The truth comes back from a fit that does not start at it."""
    res, _ = demo_fit
    for name in ("Psource", "Rsource", "PBA_static", "PHalt_dyn"):
        assert res.parameters[name] == pytest.approx(TRUTH[name], rel=0.01), name
    # the viscous drag acts little in 3.5 s: fits at the noise floor land 5–9 % off (measured
    # for seeds 1 and full or quick options); a weakly identified parameter, not a failure
    assert res.parameters["Kdrag"] == pytest.approx(TRUTH["Kdrag"], rel=0.15)
    assert res.nuisance["flow_gain"] == pytest.approx(TRUTH["flow_gain"], rel=0.02)
    assert res.nuisance["L_offset"] == pytest.approx(TRUTH["L_offset"], abs=2e-3)
    # errors at the noise level of the demo's sensors (60 Pa, 0.1 L/min, 0.5 mm)
    assert res.rmse["exact"].pressure_kPa < 0.1
    assert res.rmse["exact"].flow_Lmin < 0.15
    assert res.rmse["exact"].length_mm < 1.5


def test_saved_fit_reproduces_its_errors(demo_fit: tuple[FitResult, Path]) -> None:
    """The saved parameters, re-simulated with the exact simulator, give the saved RMSE."""
    res, path = demo_fit
    again = FitResult.load(path)
    assert again.to_dict() == res.to_dict()
    problem = make_problem(load_trial("demo"), FitOptions.from_dict(again.fit_options))
    scores = problem.exact_scores({**again.parameters, **again.nuisance})
    for key, value in scores.as_dict().items():
        assert value == pytest.approx(getattr(again.rmse["exact"], key), rel=1e-9, nan_ok=True)
    assert again.data_sha256 == load_trial("demo").sha256
    assert again.version["etid_version"]
    assert again.solver.status and again.solver.stages
    assert path.with_suffix(".png").stat().st_size > 10_000


def test_residual_vector_is_the_cost(demo_fit: tuple[FitResult, Path]) -> None:
    """The weighted residual vector's sum of squares is the fit's cost; the problem rebuilt
    from the saved fit (noise levels frozen) gives the saved cost and statistics."""
    res, _ = demo_fit
    problem = problem_from_result(res, load_trial("demo"))
    r = problem.residuals(res.values)
    assert r.shape == (len(problem.t) * len(problem.fitted_signals()),)
    assert float(r @ r) == pytest.approx(res.cost.exact, rel=1e-12)
    assert float(r @ r) == pytest.approx(problem.evaluate(res.values, profile=False)[0])
    stats = problem.statistics(res.values)
    assert stats["n_data"] == res.n_data == r.size
    assert stats["chi2"] == pytest.approx(res.chi2)
    # σ are at least the residual RMS of an earlier iterate (or a floor), and the fit went on
    # improving: χ² stays below the number of samples
    assert 0 < res.chi2 < res.n_data
    assert res.bic > res.aic  # ln n > 2 for any trial longer than 7 samples


def test_fit_has_a_covariance(demo_fit: tuple[FitResult, Path]) -> None:
    """The covariance of the decision values is symmetric positive definite, and the truth
    of the well-identified source pressure lies within a few standard errors."""
    res, _ = demo_fit
    cov = np.array(res.covariance)
    names = res.covariance_names
    assert names == [*res.free, "flow_gain", "P_offset", "L_offset", "t_start"]
    assert np.allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    i = names.index("Psource")
    assert abs(res.parameters["Psource"] - TRUTH["Psource"]) < 5 * np.sqrt(cov[i, i])


def test_fit_is_skipped_when_current(demo_fit: tuple[FitResult, Path]) -> None:
    res, path = demo_fit
    opts = FitOptions.from_dict(res.fit_options)
    assert is_current(path, res.data_sha256, opts)
    assert not is_current(path, "0" * 64, opts)
    assert not is_current(path, res.data_sha256, FitOptions.quick(free=RECOVER, seed=2))
    again, _, skipped = fit_and_save(load_trial("demo"), opts, out_dir=path.parent)
    assert skipped and again.created == res.created


def test_simulate_from_saved_fit(demo_fit: tuple[FitResult, Path], tmp_path: Path) -> None:
    """`etid simulate --fit` writes what the sensors would read, at the file's sample times."""
    _, path = demo_fit
    out = tmp_path / "traj.csv"
    assert main(["simulate", "--fit", str(path), "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert list(df.columns) == ["t", "P_meas_psi", "flow_meas_lpm", "L_meas_mm"]
    data = load_trial("demo").window(3.5).data
    n = len(data)
    assert np.allclose(df["t"].to_numpy()[:n], data["t_s"].to_numpy())
    # scored against the raw data, the sensor predictions give the saved RMSE
    res = FitResult.load(path)
    rms_L = np.sqrt(np.mean((df["L_meas_mm"][:n] - 1e3 * data["L_reel_m"]) ** 2))
    assert rms_L == pytest.approx(res.rmse["exact"].length_mm, rel=0.02)


def test_bad_fit_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"schema": "something else"}))
    assert main(["simulate", "--fit", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("etid: error:")


@pytest.mark.slow
def test_batch_on_a_local_dask_cluster(tmp_path: Path) -> None:
    """The same batch runs on a Dask cluster; a second run resumes (skips what is done)."""
    distributed = pytest.importorskip("distributed")
    opts = FitOptions.quick(
        free=("Psource", "PBA_static"),
        t_end_s=2.0,
        n_screen=32,
        n_starts=1,
        polish_maxfev=60,
        stages=((3.0, 5e-3, 1e-2, 15),),
    )
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        first = fit_many(
            ["demo"], opts, out_dir=tmp_path, scheduler=cluster.scheduler_address, progress=False
        )
        second = fit_many(
            ["demo"], opts, out_dir=tmp_path, scheduler=cluster.scheduler_address, progress=False
        )
    assert list(first["status"]) == ["fitted"]
    assert list(second["status"]) == ["skipped"]
    assert (tmp_path / "demo.json").is_file()


def test_fit_rejects_bad_options() -> None:
    from etid.errors import EtidError

    with pytest.raises(EtidError, match="free parameter 'flow_gain'"):
        FitOptions(free=("flow_gain",))
    with pytest.raises(EtidError, match="bounds"):
        FitOptions(bounds="huge")


def test_one_compartment_fit_runs() -> None:
    """--model one: the same pipeline on the one-compartment model (a quick look)."""
    trial = load_trial("demo").window(2.0)
    opts = FitOptions.quick(
        compartments=1,
        free=("Psource", "Rsource"),
        t_end_s=2.0,
        n_screen=32,
        n_starts=1,
        polish_maxfev=50,
        stages=((3.0, 5e-3, 1e-2, 15),),
    )
    res = fit(make_problem(trial, opts))
    assert res.model_options["compartments"] == 1
    assert np.isfinite(res.rmse["exact"].pressure_kPa)


def test_reports_read_saved_fits(demo_fit: tuple[FitResult, Path]) -> None:
    """`etid report fits` and `etid report bursts` read what `etid fit` saved."""
    from etid.report import tables as report

    res, path = demo_fit
    table = report.fits_frame(path.parent)
    assert list(table["trial"]) == ["demo"]
    assert table["P_kPa"].iloc[0] == pytest.approx(res.rmse["exact"].pressure_kPa)
    assert "hand_P_kPa" not in table  # no hand-tuned set for the synthetic trial
    bursts = report.burst_table(path.parent)
    # the demo's 3.5 s window holds two growth bursts; the fit reproduces both
    assert int(bursts["data_complete_bursts"].iloc[0]) == 2
    assert int(bursts["fit_bursts"].iloc[0]) == 2


def test_noise_report_against_the_demo_sensors(demo_fit: tuple[FitResult, Path]) -> None:
    """`etid report noise` finds at least the demo's white sensor noise (60 Pa, 0.1 L/min,
    0.5 mm) as the data's point-to-point noise — more where the signal moves between jittered
    samples — beside the fit's saved RMSE; the fit is at that noise level."""
    from etid.report import tables as report

    res, path = demo_fit
    row = report.noise_table(path.parent).iloc[0]
    white = {"pressure_kPa": 0.060, "flow_Lmin": 0.10, "length_mm": 0.5}
    saved = res.rmse["exact"].as_dict()
    for (s, sigma), short in zip(white.items(), ("P", "flow", "L"), strict=True):
        assert 0.85 * sigma < row[f"noise_{s}"] < 1.5 * sigma, s
        assert row[f"rmse_{s}"] == pytest.approx(saved[s], rel=1e-9), s
        assert row[f"{short}_x_noise"] == pytest.approx(row[f"rmse_{s}"] / row[f"noise_{s}"])
        assert 0.6 < row[f"{short}_x_noise"] < 1.3, s


@pytest.mark.data
def test_fit_refuses_a_fixed_volume_fill(
    data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["fit", "--trial", "jul23_fill_lo", "--data-dir", str(data_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "etid report fills" in err[0]
