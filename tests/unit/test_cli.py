"""The ``etid`` command line (etid.cli), in-process through :func:`etid.cli.main` and once as a
real subprocess: every command's happy path and the one-line errors (exit status 2)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid import __version__, trials
from etid.cli import main
from etid.constants import DEMO_TRIAL, ENV_DATA_DIR

REQUIRED_COLUMNS = (
    "t",
    "L",
    "L_dot",
    "theta",
    "theta_dot",
    "Lc",
    "mode",
    "P_C1",
    "P_C2",
    "P_sensor",
    "f_source",
    "f_T",
    "V_et",
    "P_breakaway",
    "P_stuck",
    "F_ever",
    "F_drag",
)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, out: str, err: str) -> str:
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("etid: error:")
    assert "Traceback" not in err and "Traceback" not in out
    return lines[0]


def _etid_executable() -> str:
    beside = Path(sys.executable).with_name("etid")
    found = str(beside) if beside.is_file() else shutil.which("etid")
    if found is None:
        pytest.skip("the etid console script is not installed")
    return found


# ---- version, trials, params -----------------------------------------------------------------
def test_version_subprocess() -> None:
    res = subprocess.run(
        [_etid_executable(), "--version"], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"etid {__version__}"


def test_trials_lists_every_manifest_trial(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "trials")
    assert code == 0 and err == ""
    ids = list(trials.load_manifest())
    assert len(ids) == 15
    table, footer = out.split("\n\n", 1)
    first_words = [line.split()[0] for line in table.splitlines()[1:] if line.strip()]
    assert first_words == ids
    assert "15g42423" in out  # hashes are shown as text
    assert DEMO_TRIAL in footer  # the built-in synthetic trial is named too


def test_demo_trial_is_accepted(capsys: pytest.CaptureFixture[str]) -> None:
    """``demo`` is the 16th trial id: resolvable everywhere a trial id is."""
    assert trials.resolve_trial_id(DEMO_TRIAL) == DEMO_TRIAL
    code, out, _ = run(capsys, "simulate", "--trial", DEMO_TRIAL, "--t-end", "0.5")
    assert code == 0 and out


def test_params_prints_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "params")
    assert code == 0 and err == ""
    for name in ("Psource", "Rsource", "threshold_taper", "PBA_static", "flow_gain"):
        assert name in out
    row = next(line.split() for line in out.splitlines() if line.split()[:1] == ["Psource"])
    assert row[3] == "free"
    assert (float(row[5]), float(row[6])) == (118_000.0, 145_000.0)  # Table 1's bounds


def test_params_prints_a_set(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "params", "--set", "modified")
    assert code == 0 and err == ""
    assert out.startswith("# modified: seed section 4")
    assert "# model: compartments=1, split=housing" in out
    rows = {line.split()[0]: line.split()[1] for line in out.splitlines()[2:]}
    assert float(rows["Psource"]) == 122_010.0
    assert float(rows["threshold_taper"]) == 3571.4
    assert "(registry default)" in out  # values the seed does not list are marked


def test_params_unknown_set(capsys: pytest.CaptureFixture[str]) -> None:
    line = assert_one_line_error(*run(capsys, "params", "--set", "nosuchset"))
    assert "nosuchset" in line


# ---- check -----------------------------------------------------------------------------------
@pytest.mark.data
def test_check_good_file(capsys: pytest.CaptureFixture[str], data_layout) -> None:
    info = trials.load_manifest()["tube1_t4"]
    path = data_layout.path(info.file)
    code, out, err = run(capsys, "check", str(path))
    assert code == 0 and err == ""
    assert "15g42423" in out
    assert hashlib.sha256(path.read_bytes()).hexdigest() in out
    assert "tube1_t4" in out


def _corruptions(good: str) -> dict[str, str]:
    lines = good.splitlines(keepends=True)
    header = lines[0].split(",")
    i_press = header.index("press_psi_1")
    row = lines[5].split(",")
    row[i_press] = "oops"
    return {
        "empty": "",
        "header only": lines[0],
        "renamed column": good.replace("press_psi_1", "pressure", 1),
        "text in a number": "".join([*lines[:5], ",".join(row), *lines[6:]]),
        "truncated row": "".join(lines[:40]) + lines[40][: len(lines[40]) // 3] + "\n",
    }


CORRUPTIONS = ["empty", "header only", "renamed column", "text in a number", "truncated row"]


@pytest.mark.data
@pytest.mark.parametrize("kind", CORRUPTIONS)
def test_check_corrupt_file(
    capsys: pytest.CaptureFixture[str], data_layout, tmp_path: Path, kind: str
) -> None:
    good = data_layout.path(trials.load_manifest()["tube1_t2"].file).read_text()
    bad = tmp_path / "corrupt.csv"
    bad.write_text(_corruptions(good)[kind])
    line = assert_one_line_error(*run(capsys, "check", str(bad)))
    assert "corrupt.csv" in line


@pytest.mark.parametrize(
    "content", [b"", b"a,b\n1,2\n", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", b"time_sec\n0\n"]
)
def test_check_garbage_without_data(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, content: bytes
) -> None:
    bad = tmp_path / "garbage.csv"
    bad.write_bytes(content)
    line = assert_one_line_error(*run(capsys, "check", str(bad)))
    assert "garbage.csv" in line


def test_check_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert_one_line_error(*run(capsys, "check", str(tmp_path / "absent.csv")))


# ---- simulate --------------------------------------------------------------------------------
def test_simulate_demo_to_csv(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_csv = tmp_path / "demo.csv"
    code, out, err = run(capsys, "simulate", "--trial", "demo", "--out", str(out_csv))
    assert code == 0 and out == ""  # the result is the file; what was written is said on stderr
    assert f"etid: wrote {out_csv}" in err
    df = pd.read_csv(out_csv)
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    assert not missing
    assert len(df) > 2000  # 6 s of the demo at 2.5 ms
    assert np.isfinite(df[list(REQUIRED_COLUMNS)].to_numpy()).all()
    assert set(df["mode"].unique()) <= {0, 1, 2, 3}
    assert df["L"].iloc[-1] > 0.4  # the demo grows to its end stop
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.csv"]


def test_simulate_baseline_seed_preset(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_csv = tmp_path / "baseline.csv"
    code, _, err = run(
        capsys,
        "simulate",
        "--params",
        "baseline",
        "--preset",
        "seed",
        "--t-end",
        "1",
        "--out",
        str(out_csv),
        "--quiet",
    )
    assert code == 0 and err == ""  # --quiet: nothing but warnings on stderr
    df = pd.read_csv(out_csv)
    assert all(c in df.columns for c in REQUIRED_COLUMNS)
    assert len(df) == 400  # 1 s at 2.5 ms
    assert df["L"].iloc[0] == 0.0  # seed §2.1: L(0) = 0
    assert df["P_sensor"].iloc[0] == pytest.approx(101_320.0)


def test_simulate_unknown_trial(capsys: pytest.CaptureFixture[str]) -> None:
    line = assert_one_line_error(*run(capsys, "simulate", "--trial", "nope"))
    assert "'nope'" in line
    assert "demo" in line  # the message lists the ids


def test_simulate_needs_a_source(capsys: pytest.CaptureFixture[str]) -> None:
    line = assert_one_line_error(*run(capsys, "simulate"))
    assert "--params" in line


def test_simulate_without_the_data_folder(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(ENV_DATA_DIR, str(tmp_path / "not-there"))
    line = assert_one_line_error(*run(capsys, "simulate", "--trial", "tube1_t4"))
    assert "--trial demo" in line


def test_simulate_with_an_empty_data_folder(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv(ENV_DATA_DIR, str(empty))
    line = assert_one_line_error(*run(capsys, "simulate", "--trial", "tube1_t4"))
    assert "--trial demo" in line


# ---- plot ------------------------------------------------------------------------------------
def test_plot_demo(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    stem = tmp_path / "figure"
    code, out, err = run(capsys, "plot", "--trial", "demo", "--out", str(stem), "--t-end", "3")
    assert code == 0 and out == ""
    png, svg = tmp_path / "figure.png", tmp_path / "figure.svg"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert svg.read_text()[:200].lstrip().startswith(("<?xml", "<svg"))
    assert f"wrote {png}" in err and f"wrote {svg}" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png", "figure.svg"]


def test_plot_needs_a_trial(capsys: pytest.CaptureFixture[str]) -> None:
    assert_one_line_error(*run(capsys, "plot"))


@pytest.mark.data
def test_plot_fit_redraws_a_saved_fit(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, data_dir: Path
) -> None:
    from etid.paths import PROJECT_ROOT

    fit = tmp_path / "tube1_t2.json"
    shutil.copy(PROJECT_ROOT / "fits" / "tube1_t2.json", fit)
    code, out, err = run(capsys, "plot", "--fit", str(fit), "--data-dir", str(data_dir))
    assert code == 0 and out == "" and f"wrote {tmp_path / 'tube1_t2.png'}" in err  # beside it
    code, out, _ = run(capsys, "plot", "--fit", str(fit), "--out", str(tmp_path / "b"))
    assert code == 0 and (tmp_path / "b.png").is_file() and (tmp_path / "b.svg").is_file()
    line = assert_one_line_error(*run(capsys, "plot", "--fit", str(fit), "--params", "baseline"))
    assert "--params" in line


@pytest.mark.data
def test_plot_covers_the_whole_recording(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, data_dir: Path, monkeypatch
) -> None:
    """tube2_t1 runs 16 s: the simulation is not cut at 8 s."""
    from etid.report.figures import six_panel as module

    seen = {}
    original = module.six_panel

    def spy(sim, *args, **kwargs):
        seen["t_end"] = float(sim["t"].iloc[-1])
        return original(sim, *args, **kwargs)

    monkeypatch.setattr(module, "six_panel", spy)
    code, _, _ = run(capsys, "plot", "--trial", "tube2_t1", "--out", str(tmp_path / "p"))
    assert code == 0
    assert seen["t_end"] >= trials.load_trial("tube2_t1", data_dir).t_end_s - 0.01
