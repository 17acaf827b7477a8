"""No tracebacks, ever: the cases of issue 11 end in one line on stderr with the documented exit
status (2 bad input, 1 unexpected, 130 interrupted), and ``--debug`` shows the traceback."""

from __future__ import annotations

import errno
import os
import pathlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid import cli
from etid.cli import main
from etid.errors import EtidError
from etid.parameter_sets import parameter_set
from etid.simulate import MAX_RECORDED_BYTES, n_steps_for, simulate


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line(code: int, err: str, expected_code: int = 2) -> str:
    assert code == expected_code, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("etid: error:")
    return lines[0]


# ---- options refused, never replaced by defaults ---------------------------------------------
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (("fit", "--trial", "demo", "--starts", "0"), "--starts: '0': expected an integer ≥ 1"),
        (("fit", "--trial", "demo", "--starts", "-3"), "--starts: '-3'"),
        (("fit", "--trial", "demo", "--seed", "-1"), "--seed: '-1': expected an integer ≥ 0"),
        (("fit", "--all", "--jobs", "0"), "--jobs: '0': expected an integer ≥ 1"),
        (("fit", "--trial", "demo", "--t-end", "0"), "--t-end: '0': expected a finite number"),
        (("fit", "--trial", "demo", "--t-end", "nan"), "--t-end: 'nan'"),
        (("simulate", "--params", "demo", "--dt", "-1"), "--dt: '-1'"),
        (("simulate", "--params", "demo", "--param", "Psource"), "expected NAME=VALUE"),
        (("fit", "--tube", "0"), "--tube: '0'"),
        (("joint", "--cycles", "0"), "--cycles: '0'"),
    ],
)
def test_impossible_options_are_refused(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...], words: str
) -> None:
    line = one_line(*run(capsys, *argv)[::2])
    assert words in line, line


def test_simulate_counts_its_steps_without_the_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    """1e9-step runs are counted, not enumerated; rows that would not fit in memory are
    refused before anything is allocated."""

    def no_grid(*args, **kwargs):
        raise AssertionError("numpy.arange builds the time grid")

    with monkeypatch.context() as m:
        m.setattr(np, "arange", no_grid)
        assert n_steps_for(8.0, 1e-9) == 8_000_000_000
    with pytest.raises(EtidError) as exc:
        simulate(parameter_set("demo"), t_end=8.0, dt=1e-8, record_every=1)
    message = str(exc.value)
    assert "800,000,000 recorded rows" in message
    assert f"limit of {MAX_RECORDED_BYTES / 2**30:g} GiB" in message


def test_simulate_with_too_many_steps(capsys: pytest.CaptureFixture[str]) -> None:
    line = one_line(
        *run(capsys, "simulate", "--params", "demo", "--t-end", "1e6", "--dt", "1e-7")[::2]
    )
    assert "steps: expected at most" in line


def test_a_rig_with_vhousing_zero(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("[known]\nVhousing = 0.0\n")
    line = one_line(*run(capsys, "check", "--rig", str(rig))[::2])
    assert "rig.toml: known.Vhousing = 0.0: outside its domain 1e-5 ≤ Vhousing ≤ 1 m³" in line
    t = np.arange(100) * 0.02
    grow = np.clip((t - 0.5) / 1.2, 0.0, 1.0)
    csv = tmp_path / "run.csv"
    pd.DataFrame(
        {
            "time_sec": t,
            "press_psi_1": 0.1 + 1.5 * grow,
            "flow_lpm_1": 0.3 + 0.5 * grow,
            "reel_lin_mm_1": -50 + 550 * grow,
        }
    ).to_csv(csv, index=False)
    code, _, err = run(capsys, "fit", "--data", str(csv), "--rig", str(rig))
    assert "known.Vhousing = 0.0: outside its domain" in one_line(code, err)


def test_check_rig_names_a_misspelt_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("[known]\nET_radus = 0.0125\n")
    line = one_line(*run(capsys, "check", "--rig", str(rig))[::2])
    assert "known.ET_radus" in line and "did you mean 'ET_radius'?" in line


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "binary file"),
        ("[parameters]\nPsource = 1.3e5\n".encode("utf-16"), "UTF-16"),
        ("[parameters]\nPsource = 1.3e5\n".encode("utf-16-le"), "UTF-16"),
        (b"[parameters]\nPsource = \xe9\n", "not UTF-8"),
        (b'{"parameters": {"Psource": 130000}, "model": "two"}', "model = 'two'"),
    ],
)
def test_unreadable_parameter_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, words: str
) -> None:
    path = tmp_path / ("set.json" if content.startswith(b"{") else "set.toml")
    path.write_bytes(content)
    for argv in (("params", "--set", str(path)), ("simulate", "--params", str(path))):
        line = one_line(*run(capsys, *argv)[::2])
        assert str(path) in line and words in line, line


def test_a_binary_rig(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_bytes(b"\x00\x01\x02\x03")
    assert "binary file" in one_line(*run(capsys, "check", "--rig", str(rig))[::2])


def test_a_full_disk_is_one_line_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("etid._io.os.fsync", full)
    out = tmp_path / "traj.csv"
    code, _, err = run(capsys, "simulate", "--params", "demo", "--t-end", "0.2", "--out", str(out))
    line = one_line(code, err)
    assert str(out) in line and "No space left on device" in line and "disk" in line
    assert list(tmp_path.iterdir()) == []  # no half-written file, no temp file


def test_an_unreadable_file_is_one_line_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "locked" / "set.toml"
    path.parent.mkdir()
    path.write_text("[parameters]\nPsource = 1.3e5\n")
    real = pathlib.Path.read_bytes

    def denied(self: pathlib.Path) -> bytes:
        if self.parent.name == "locked":
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
        return real(self)

    monkeypatch.setattr(pathlib.Path, "read_bytes", denied)
    for argv in (("params", "--set", str(path)), ("check", str(path.with_suffix(".csv")))):
        if argv[0] == "check":
            path.with_suffix(".csv").write_text("time_sec\n")
        line = one_line(*run(capsys, *argv)[::2])
        assert "locked" in line and "Permission denied" in line, line


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads every folder")
def test_a_folder_without_permission(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "locked"
    folder.mkdir()
    (folder / "set.toml").write_text("[parameters]\nPsource = 1.3e5\n")
    folder.chmod(0)
    try:
        line = one_line(*run(capsys, "params", "--set", str(folder / "set.toml"))[::2])
        assert "locked" in line
    finally:
        folder.chmod(0o755)


# ---- the top-level guard -------------------------------------------------------------------------
def _explode(args) -> int:
    raise ZeroDivisionError("a bug")


def test_an_unexpected_error_is_one_line_and_exit_1(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cli, "cmd_trials", _explode)
    line = one_line(*run(capsys, "trials")[::2], expected_code=1)
    assert "ZeroDivisionError: a bug" in line and "--debug" in line
    with pytest.raises(ZeroDivisionError):
        main(["--debug", "trials"])
    with pytest.raises(ZeroDivisionError):
        main(["trials", "--debug"])


def test_an_os_error_is_one_line_and_exit_2(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def disk(args) -> int:
        raise OSError(errno.EIO, "Input/output error", "/mnt/lab/data.csv")

    monkeypatch.setattr(cli, "cmd_trials", disk)
    line = one_line(*run(capsys, "trials")[::2])
    assert "/mnt/lab/data.csv" in line and "Input/output error" in line


def test_ctrl_c_in_a_command_is_exit_130(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def interrupted(args) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_trials", interrupted)
    code, _, err = run(capsys, "trials")
    assert code == 130 and err.startswith("etid: interrupted") and "Traceback" not in err


def test_a_saved_result_given_as_parameters(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fit = tmp_path / "fit.json"
    fit.write_text('{"schema": "etid.fit", "schema_version": 2, "parameters": {}}')
    line = one_line(*run(capsys, "simulate", "--params", str(fit))[::2])
    assert "a saved etid result" in line and "--fit FILE" in line
