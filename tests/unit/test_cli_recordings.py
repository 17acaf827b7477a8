"""Recordings with implausible content (etid.data.recording): refused in one line or kept
with a warning said plainly, by the reader, by ``etid check`` and by every load; and a user's
file never takes a recorded trial's identity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid import trials
from etid.cli import main
from etid.constants import T
from etid.errors import EtidError


def lab_like(n: int = 200, seed: int = 0, supply_psi: float = 2.3) -> pd.DataFrame:
    """A plausible recording in the lab's columns: a 4 s eversion sampled at 50 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.02
    grow = np.clip((t - 0.5) / 3.0, 0.0, 1.0)
    return pd.DataFrame(
        {
            "time_sec": t,
            "press_psi_1": 0.1 + 1.6 * np.sqrt(grow) + rng.normal(0, 0.01, n),
            "flow_lpm_1": 0.3 + 0.5 * grow + rng.normal(0, 0.01, n),
            "reel_lin_mm_1": -50.0 + 550.0 * grow,
            "reel_lin_mm_2": np.gradient(-50.0 + 550.0 * grow, t),
            "supply_psi": np.full(n, supply_psi),
        }
    )


def write(frame: pd.DataFrame, folder: Path, name: str = "run.csv") -> Path:
    path = folder / name
    frame.to_csv(path, index=False)
    return path


def refused(path: Path, *parts: str) -> str:
    with pytest.raises(EtidError) as exc:
        trials.read_recording(path)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(f"{path.name}: ")
    for part in parts:
        assert part in message, (part, message)
    return message


def check(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["check", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_plausible_recording_loads_without_warnings(tmp_path: Path) -> None:
    trial = trials.read_recording(write(lab_like(), tmp_path))
    assert trial.warnings == ()


def test_kpa_in_the_psi_column_on_a_low_supply(tmp_path: Path) -> None:
    frame = lab_like()
    frame["press_psi_1"] *= 6.894757  # kPa numbers, on the 2.3 psi supply
    refused(write(frame, tmp_path), "press_psi_1", "supply of 2.3 psi", "looks like kPa")


def test_a_reel_length_of_1e300(tmp_path: Path) -> None:
    frame = lab_like()
    frame.loc[50, "reel_lin_mm_1"] = 1e300
    refused(write(frame, tmp_path), "row 52", "reel_lin_mm_1", "1e+300 mm", "below 10,000 mm")


def test_all_signals_constant_zero(tmp_path: Path) -> None:
    frame = lab_like()
    for c in ("press_psi_1", "flow_lpm_1", "reel_lin_mm_1", "reel_lin_mm_2"):
        frame[c] = 0.0
    refused(write(frame, tmp_path), "constant", "nothing was recorded")


def test_a_recording_5_5_microseconds_long(tmp_path: Path) -> None:
    frame = lab_like(n=12)
    frame["time_sec"] = np.arange(12) * 0.5e-6
    refused(write(frame, tmp_path), "time_sec", "5.5 µs", "at least 0.1 s")


def test_negative_times_are_shifted_with_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frame = lab_like()
    frame["time_sec"] -= 0.5
    path = write(frame, tmp_path)
    trial = trials.read_recording(path)
    assert trial.data[T].iloc[0] == 0.0
    np.testing.assert_allclose(trial.data[T].to_numpy(), frame["time_sec"] + 0.5, atol=1e-12)
    assert any("starts at -0.5 s" in w and "shifted by +0.5 s" in w for w in trial.warnings)
    code, out, err = check(capsys, str(path))
    assert code == 0
    assert "warning:      column 'time_sec' starts at -0.5 s" in out
    assert "shifted" in err  # also logged on stderr, as every load does


def test_a_constant_pressure_is_a_warning(tmp_path: Path) -> None:
    frame = lab_like()
    frame["press_psi_1"] = 1.0
    trial = trials.read_recording(write(frame, tmp_path))
    assert any("press_psi_1" in w and "constant" in w for w in trial.warnings)


def test_a_negative_supply_is_refused(tmp_path: Path) -> None:
    refused(write(lab_like(supply_psi=-2.3), tmp_path), "supply_psi", "≥ 0")


@pytest.mark.parametrize("name", ["tube1_t2.csv", "demo.csv", "52f8bea7.csv"])
def test_a_user_file_never_takes_a_recorded_trial_identity(
    tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(lab_like(), tmp_path, name)
    trial = trials.read_recording(path)
    assert trial.id.startswith("user-") and trial.id.endswith(trial.sha256[:8])
    assert trial.id not in trials.load_manifest() and trial.id != "demo"
    assert trials.find_trial_id(trial.id) is None
    assert trial.info.campaign == "user" and trial.info.reference_set is None
    assert any("user's trial" in w for w in trial.warnings)
    code, out, _ = check(capsys, str(path))
    assert code == 0 and f"trial:        {trial.id}" in out


def test_a_user_file_may_not_be_given_a_recorded_trial_id(tmp_path: Path) -> None:
    path = write(lab_like(), tmp_path)
    with pytest.raises(EtidError, match="names the recorded trial 'tube1_t2'"):
        trials.read_recording(path, trial_id="tube1_t2")
    with pytest.raises(EtidError, match="names the recorded trial 'demo'"):
        trials.read_recording(path, trial_id="demo")
    assert trials.read_recording(path, trial_id="my_run").id == "my_run"


def test_check_refuses_each_bad_file_and_reports_the_good_ones(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = write(lab_like(), tmp_path, "good.csv")
    frame = lab_like()
    frame["press_psi_1"] *= 6.894757
    bad = write(frame, tmp_path, "bad.csv")
    code, out, err = check(capsys, str(good), str(bad))
    assert code == 2
    assert "good.csv" in out
    errors = [line for line in err.splitlines() if line.startswith("etid: error:")]
    assert len(errors) == 1 and "bad.csv" in errors[0] and "looks like kPa" in errors[0]
    assert "Traceback" not in err
