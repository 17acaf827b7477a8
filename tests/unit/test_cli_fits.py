"""Saved fits are never mistaken for others or lost (etid fit, etid report, etid simulate
--fit): fits of other kinds go to their own folder, a fit of another kind is never replaced
silently, the resume check covers data, options, code and every output, a hand-edited or
broken fit is refitted with a warning or skipped by reports, reports refuse to mix kinds.

The fit itself is replaced by a stand-in that returns a saved result re-labelled for the
options asked (the plumbing is under test here, not the optimiser: tests/integration/test_fit.py
runs real fits)."""

from __future__ import annotations

import dataclasses
import json
from datetime import UTC, datetime
from pathlib import Path

import pytest

from etid._io import code_version
from etid.cli import main
from etid.constants import ENV_DATA_DIR
from etid.fitting import batch
from etid.fitting.options import FitOptions
from etid.fitting.problem import model_options_for
from etid.fitting.result import FitResult
from etid.paths import PROJECT_ROOT
from etid.trials import load_trial

TEMPLATE = PROJECT_ROOT / "fits" / "tube1_t2.json"


def stand_in(trial, options: FitOptions) -> FitResult:
    """A saved fit made to look like a fit of ``trial`` with ``options``, now."""
    base = FitResult.load(TEMPLATE)
    return dataclasses.replace(
        base,
        trial_id=trial.id,
        data_sha256=trial.sha256,
        data_file=None,
        fit_options=options.to_dict(),
        model_options=model_options_for(options).to_dict(),
        preset=options.preset,
        version=code_version(),
        created=datetime.now(UTC).isoformat(timespec="microseconds"),
    )


@pytest.fixture
def fake_fit(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """``etid.fitting.fit.fit`` and the fit figure replaced: returns the trial ids fitted."""
    if not TEMPLATE.is_file():
        pytest.skip(f"{TEMPLATE} not in the checkout")
    fitted: list[str] = []

    def fit(problem, progress=None, data_dir=None, jobs=1):
        fitted.append(problem.trial.id)
        return stand_in(problem.trial, problem.options)

    def figure(res, trial, stem, data_dir=None):
        path = Path(stem).with_suffix(".png")
        path.write_bytes(b"\x89PNG\r\n\x1a\n")
        return [path]

    monkeypatch.setattr("etid.fitting.fit.fit", fit)
    monkeypatch.setattr("etid.report.figures.fit.fit_figure", figure)
    return fitted


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_error(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("etid: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ---- where fits go ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("flags", "folder"),
    [
        ((), ""),
        (("--model", "one"), "one"),
        (("--bounds", "wide"), "wide"),
        (("--fast",), "fast"),
        (("--preset", "seed", "--model", "one"), "one-seed"),
        (("--split", "housing"), "housing"),
        (("--model", "one", "--bounds", "wide", "--fast"), "one-wide-fast"),
    ],
)
def test_each_kind_of_fit_goes_to_its_own_folder(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    fake_fit: list[str],
    flags: tuple[str, ...],
    folder: str,
) -> None:
    code, _, err = run(capsys, "fit", "--trial", "demo", "--out-dir", str(tmp_path), *flags)
    assert code == 0, err
    where = tmp_path / folder if folder else tmp_path
    saved = FitResult.load(where / "demo.json")
    assert (where / "demo.png").is_file()
    assert FitOptions.from_dict(saved.fit_options).variant() == folder
    assert [p.name for p in tmp_path.glob("*.json")] == (["demo.json"] if not folder else [])


def test_a_fit_of_another_kind_is_never_replaced_silently(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fake_fit: list[str]
) -> None:
    trial = load_trial("demo")
    other = stand_in(trial, FitOptions(compartments=1))
    other.save(tmp_path / "demo.json")  # a one-compartment fit where two-compartment ones go
    code, _, err = run(capsys, "fit", "--trial", "demo", "--out-dir", str(tmp_path))
    assert code == 2 and fake_fit == []
    line = one_error(err)
    assert "demo.json" in line and "another kind" in line and "compartments 1 → 2" in line
    assert "--force" in line
    code, _, _ = run(capsys, "fit", "--trial", "demo", "--out-dir", str(tmp_path), "--force")
    assert code == 0 and fake_fit == ["demo"]
    assert FitResult.load(tmp_path / "demo.json").fit_options["compartments"] == 2


# ---- resume: data, options, code and every output --------------------------------------------
def test_resume_checks_data_options_code_and_outputs(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    fake_fit: list[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    args = ("fit", "--trial", "demo", "--out-dir", str(tmp_path))
    assert run(capsys, *args)[0] == 0
    code, _, err = run(capsys, *args)
    assert code == 0 and "already fitted" in err and fake_fit == ["demo"]

    (tmp_path / "demo.png").unlink()  # a kill between the figure and the JSON cannot leave this
    code, _, err = run(capsys, *args)  # ... but a lost figure is made again
    assert code == 0 and "missing demo.png" in err and len(fake_fit) == 2

    code, _, err = run(capsys, *args, "--seed", "3")
    assert code == 0 and "other fit options (seed)" in err and len(fake_fit) == 3

    newer = {**code_version(), "git_commit": "0" * 40}
    monkeypatch.setattr(batch, "code_version", lambda: newer)
    code, _, err = run(capsys, *args, "--seed", "3")
    assert code == 0 and "other code (git_commit" in err and len(fake_fit) == 4


def test_a_hand_edited_fit_is_refitted_with_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fake_fit: list[str]
) -> None:
    args = ("fit", "--trial", "demo", "--out-dir", str(tmp_path))
    assert run(capsys, *args)[0] == 0
    path = tmp_path / "demo.json"
    d = json.loads(path.read_text())
    d["rmse"]["exact"]["pressure_kPa"] = 0.001  # a better fit, by hand
    path.write_text(json.dumps(d))
    code, _, err = run(capsys, *args)
    assert code == 0 and len(fake_fit) == 2
    assert "etid: warning:" in err and "checksum" in err and "refitting" in err
    assert FitResult.load(path).rmse["exact"].pressure_kPa != 0.001


def test_a_fit_without_a_checksum_is_refitted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fake_fit: list[str]
) -> None:
    args = ("fit", "--trial", "demo", "--out-dir", str(tmp_path))
    assert run(capsys, *args)[0] == 0
    path = tmp_path / "demo.json"
    d = json.loads(path.read_text())
    del d["content_sha256"]  # as an older etid wrote it (or a hand that removed it)
    path.write_text(json.dumps(d))
    code, _, err = run(capsys, *args)
    assert code == 0 and len(fake_fit) == 2 and "no checksum" in err


def test_a_user_file_named_like_a_trial_is_fitted_under_its_own_id(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fake_fit: list[str]
) -> None:
    import numpy as np
    import pandas as pd

    t = np.arange(150) * 0.02
    grow = np.clip((t - 0.5) / 2.0, 0.0, 1.0)
    csv = tmp_path / "tube1_t2.csv"
    pd.DataFrame(
        {
            "time_sec": t,
            "press_psi_1": 0.1 + 1.5 * grow,
            "flow_lpm_1": 0.3 + 0.5 * grow,
            "reel_lin_mm_1": -50 + 550 * grow,
        }
    ).to_csv(csv, index=False)
    out = tmp_path / "fits"
    code, stdout, err = run(capsys, "fit", "--data", str(csv), "--out-dir", str(out))
    assert code == 0, err
    (saved,) = out.glob("*.json")
    assert saved.name.startswith("user-tube1_t2-") and not (out / "tube1_t2.json").exists()
    assert fake_fit == [saved.stem]
    assert "named like the recording of trial 'tube1_t2'" in err
    assert "(a user's file)" in stdout


# ---- reports go through SavedResult, per file, and never mix kinds ---------------------------
def _broken(tmp_path: Path, name: str, change) -> Path:
    d = json.loads(TEMPLATE.read_text())
    d.pop("content_sha256", None)  # as if written by hand, without a checksum
    change(d)
    path = tmp_path / name
    path.write_text(json.dumps(d))
    return path


def test_report_skips_unusable_fits_and_names_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if not TEMPLATE.is_file():
        pytest.skip(f"{TEMPLATE} not in the checkout")
    (tmp_path / "tube1_t2.json").write_text(TEMPLATE.read_text())
    _broken(tmp_path, "empty_rmse.json", lambda d: d.update(rmse={}))
    _broken(tmp_path, "text_value.json", lambda d: d.update(wall_time_s="slow"))
    (tmp_path / "garbage.json").write_bytes(b"\xff\xfe\x00\x01")
    code, out, err = run(capsys, "report", "fits", "--fits-dir", str(tmp_path))
    assert code == 0, err
    assert "tube1_t2" in out and "Traceback" not in err
    warnings = [line for line in err.splitlines() if line.startswith("etid: warning:")]
    assert len(warnings) == 3, err
    for name, why in [
        ("empty_rmse.json", "'exact'"),
        ("text_value.json", "wall_time_s"),
        ("garbage.json", "UTF"),
    ]:
        assert any(name in w and why in w for w in warnings), (name, err)


def test_report_passes_over_other_results_beside_the_fits(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An identification or diagnosis saved beside the fits is not a fit, nor a broken one."""
    if not TEMPLATE.is_file():
        pytest.skip(f"{TEMPLATE} not in the checkout")
    (tmp_path / "tube1_t2.json").write_text(TEMPLATE.read_text())
    for kind in ("identify", "diagnose"):
        (tmp_path / f"tube1_t2.{kind}.json").write_text(json.dumps({"schema": f"etid.{kind}"}))
    (tmp_path / "notes.json").write_text(json.dumps({"schema": "someone.else"}))
    code, out, err = run(capsys, "report", "fits", "--fits-dir", str(tmp_path))
    assert code == 0, err
    assert out.count("tube1_t2") == 1
    warnings = [line for line in err.splitlines() if line.startswith("etid: warning:")]
    assert len(warnings) == 1 and "notes.json" in warnings[0], err


def test_batch_resume_meets_a_broken_fit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fake_fit: list[str]
) -> None:
    _broken(tmp_path, "demo.json", lambda d: d.update(rmse={}))
    code, _, err = run(capsys, "fit", "--trial", "demo", "--out-dir", str(tmp_path))
    assert code == 0 and fake_fit == ["demo"]
    assert "etid: warning:" in err and "refitting" in err


def test_report_refuses_to_mix_kinds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if not TEMPLATE.is_file():
        pytest.skip(f"{TEMPLATE} not in the checkout")
    (tmp_path / "tube1_t2.json").write_text(TEMPLATE.read_text())
    trial = load_trial("demo")
    stand_in(trial, FitOptions(compartments=1)).save(tmp_path / "demo.json")
    code, _, err = run(capsys, "report", "fits", "--fits-dir", str(tmp_path))
    assert code == 2
    line = one_error(err)
    assert "demo.json" in line and "tube1_t2.json" in line
    assert "model.compartments 1 vs 2" in line


# ---- simulate --fit needs the data it was fitted to ------------------------------------------
def test_simulate_fit_without_the_data_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    if not TEMPLATE.is_file():
        pytest.skip(f"{TEMPLATE} not in the checkout")
    monkeypatch.setenv(ENV_DATA_DIR, str(tmp_path / "no-data"))
    out = tmp_path / "sensors.csv"
    code, _, err = run(capsys, "simulate", "--fit", str(TEMPLATE), "--out", str(out))
    assert code == 2 and not out.exists()
    line = one_error(err)
    assert "recording of trial tube1_t2 is needed" in line

    user = dataclasses.replace(FitResult.load(TEMPLATE), trial_id="user-run1-0123abcd")
    user.save(tmp_path / "user.json")
    code, _, err = run(capsys, "simulate", "--fit", str(tmp_path / "user.json"))
    assert code == 2 and "expected --data FILE" in one_error(err)


# ---- the verdict -----------------------------------------------------------------------------
def test_a_fit_ends_with_a_verdict(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fake_fit: list[str]
) -> None:
    saved = FitResult.load(TEMPLATE)  # what the stand-in fit returns
    code, out, _ = run(capsys, "fit", "--trial", "demo", "--out-dir", str(tmp_path))
    assert code == 0
    last = out.strip().splitlines()[-1]
    optimum = saved.solver.optimum
    if optimum is not None:  # the global search's own verdict comes first
        assert last.startswith(f"verdict: {optimum.verdict}")
    else:
        assert last.startswith("verdict: reached its iteration budget")
    assert f"exact RMSE P {saved.rmse['exact'].pressure_kPa:.4g} kPa" in last
    for name, side in saved.at_bounds.items():
        assert f"{name} ({side})" in last
    code, out, _ = run(capsys, "fit", "--trial", "demo", "--out-dir", str(tmp_path), "--json")
    doc = json.loads(out)
    assert doc["skipped"] is True and doc["verdict"] == last
    assert doc["rmse"]["exact"]["pressure_kPa"] == pytest.approx(
        saved.rmse["exact"].pressure_kPa, rel=1e-12
    )
