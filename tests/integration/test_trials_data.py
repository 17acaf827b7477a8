"""The 15 recordings of the manifest, read from the lab's data folder (skipped without it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etid import trials
from etid.constants import (
    FLOW,
    KIND_FIXED_VOLUME,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    PA_PER_PSI,
    TRIAL_COLUMNS,
    T,
)
from etid.errors import EtidError

pytestmark = pytest.mark.data

MANIFEST = trials.load_manifest()
IDS = list(MANIFEST)
MAY = [tid for tid, info in MANIFEST.items() if info.campaign == "2024-05"]


@pytest.fixture(scope="module")
def loaded(data_dir: Path) -> dict[str, trials.Trial]:
    return {tid: trials.load_trial(tid, data_dir) for tid in IDS}


def test_manifest_lists_fifteen_runs() -> None:
    assert len(IDS) == 15
    assert len(MAY) == 9
    kinds = [info.kind for info in MANIFEST.values()]
    assert kinds.count(KIND_FIXED_VOLUME) == 3


@pytest.mark.parametrize("tid", IDS)
def test_trial_loads(loaded: dict[str, trials.Trial], data_layout, tid: str) -> None:
    trial = loaded[tid]
    info = trial.info
    assert trial.id == info.id == tid
    assert isinstance(info.hash, str) and len(info.hash) == 8
    assert info.file is not None
    assert info.hash in Path(info.file).name
    assert trial.path == data_layout.path(info.file)
    assert len(trial.sha256) == 64
    assert tuple(trial.data.columns) == TRIAL_COLUMNS
    assert all(dt == np.float64 for dt in trial.data.dtypes)
    assert len(trial.data) >= 100
    assert np.all(np.diff(trial.data[T]) > 0)
    for col in (T, P_GAUGE, FLOW, L_REEL):
        assert np.isfinite(trial.data[col]).all()
    # the pressure is gauge psi: about 0 at t = 0, a few psi at most
    assert 0.0 < trial.data[P_GAUGE].iloc[0] < 0.5 * PA_PER_PSI
    assert trial.data[P_GAUGE].max() < 6.0 * PA_PER_PSI
    assert trial.rig and all(np.isfinite(v) for v in trial.rig.values())
    assert "rReel" in trial.rig


def test_hash_is_a_string_even_when_not_hex(loaded: dict[str, trials.Trial]) -> None:
    assert loaded["tube1_t4"].info.hash == "15g42423"
    assert loaded["tube3_t3"].info.hash == "5d0f0862"


@pytest.mark.parametrize("tid", MAY)
def test_may_flow_is_as_logged(loaded: dict[str, trials.Trial], tid: str) -> None:
    peak_lpm = loaded[tid].data[FLOW].max() / M3_S_PER_LPM
    assert 0.5 < peak_lpm < 2.0  # reads ~10x low; never rescaled on loading


def test_tube1_t2_peak_flow(loaded: dict[str, trials.Trial]) -> None:
    peak = loaded["tube1_t2"].data[FLOW].max()
    assert peak == pytest.approx(0.8929 * M3_S_PER_LPM, rel=1e-3)
    assert peak == pytest.approx(1.488e-5, rel=1e-3)


def test_july_flow_is_as_logged(loaded: dict[str, trials.Trial]) -> None:
    fill = loaded["jul23_fill_hi"].data[FLOW] / M3_S_PER_LPM
    assert fill.max() == pytest.approx(19.98, abs=0.01)  # the 0-20 L/min sensor saturates


def test_fixed_volume_reel_does_not_move(loaded: dict[str, trials.Trial]) -> None:
    for tid, trial in loaded.items():
        if trial.info.kind == KIND_FIXED_VOLUME:
            assert np.allclose(trial.data[L_REEL], -0.05241), tid


@pytest.mark.parametrize(
    ("tid", "duration_s"),
    [("tube1_t4", 11.62), ("tube2_t1", 16.25), ("tube3_t2", 2.37), ("jul23_ev_t1", 31.54)],
)
def test_durations(loaded: dict[str, trials.Trial], tid: str, duration_s: float) -> None:
    trial = loaded[tid]
    assert trial.t_end_s - trial.data[T].iloc[0] == pytest.approx(duration_s, abs=0.01)


def test_window(loaded: dict[str, trials.Trial]) -> None:
    trial = loaded["tube1_t4"]
    short = trial.window(3.0)
    assert short.t_end_s <= 3.0 < trial.t_end_s
    assert len(short.data) < len(trial.data)


@pytest.mark.parametrize(
    ("name", "tid"),
    [
        ("Tube 1, Trial 2 (hi inertia, hi friction)", "tube1_t4"),
        ("tube 1, trial 2  (HI inertia, hi friction)", "tube1_t4"),
        ("15g42423", "tube1_t4"),
        ("seed-fig-6", "tube1_t4"),
        ("5d0f0862", "tube3_t3"),
        ("jul23_fill_md", "jul23_fill_md"),
        ("demo", "demo"),
    ],
)
def test_aliases_resolve(name: str, tid: str) -> None:
    assert trials.resolve_trial_id(name) == tid


def test_load_by_alias(data_dir: Path) -> None:
    trial = trials.load_trial("Tube 1, Trial 2 (hi inertia, hi friction)", data_dir)
    assert trial.id == "tube1_t4"


def test_unknown_trial_is_one_line() -> None:
    with pytest.raises(EtidError) as info:
        trials.resolve_trial_id("nope")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("unknown trial 'nope': expected one of ")
    assert all(tid in message for tid in [*IDS, "demo"])


def test_missing_file_in_data_folder(tmp_path: Path) -> None:
    with pytest.raises(EtidError) as info:
        trials.load_trial("tube1_t4", tmp_path)
    message = str(info.value)
    assert "\n" not in message
    assert "eversion_15g42423-hi-inr_hi-fric_tube-1_trial-4.csv" in message
    assert "github.com/blake5634/evtMod" in message


def test_check_recording_summary(data_layout) -> None:
    info = MANIFEST["tube1_t4"]
    text = trials.check_recording(data_layout.path(str(info.file)))
    assert "15g42423" in text
    assert "tube1_t4" in text
    assert "566" in text  # samples
    assert "kPa gauge" in text and "L/min as logged" in text
    assert info.flow_logging in text


def test_a_copy_named_like_the_lab_file_is_still_a_user_trial(
    data_dir: Path, tmp_path: Path
) -> None:
    """Only the manifest's own file in the data folder is that trial; a copy elsewhere, even
    under the very same name, is a user's file (and says so)."""
    info = MANIFEST["tube1_t2"]
    copy = tmp_path / Path(str(info.file)).name
    copy.write_bytes((data_dir / str(info.file)).read_bytes())
    trial = trials.read_recording(copy)
    assert trial.id.startswith("user-") and trial.id != "tube1_t2"
    assert trial.info.campaign == "user"
    assert any("tube1_t2" in w and "user" in w for w in trial.warnings)
    assert trials.read_recording(data_dir / str(info.file)).id == "tube1_t2"


def test_read_recording_of_a_copy_is_a_user_trial(data_layout, tmp_path: Path) -> None:
    info = MANIFEST["tube3_t3"]
    copy = tmp_path / "my_copy.csv"
    copy.write_bytes(data_layout.path(str(info.file)).read_bytes())
    trial = trials.read_recording(copy)
    assert trial.id == f"user-my_copy-{trial.sha256[:8]}"
    assert trial.info.campaign == "user"
    assert trial.info.hash == "71e05251"  # the CSV's own processing id, a string
    assert trial.info.flow_gain_prior == (0.03, 3.0)
    assert trial.rig == {}
