"""Reading and validating the lab's CSV format (etid.trials), on synthetic files.

Each property test builds a small valid recording in a temporary folder, corrupts it in one
way and checks that :func:`etid.trials.read_recording` rejects it with a one-line
:class:`EtidError` naming the file and, where it applies, the row and the column.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etid import trials
from etid.constants import (
    FLOW,
    KIND_EVERSION,
    L_DOT_REEL,
    L_REEL,
    M3_S_PER_LPM,
    P_GAUGE,
    PA_PER_PSI,
    RAW_NUMERIC_COLUMNS,
    RAW_TEXT_COLUMNS,
    THETA_REEL,
    TIP,
    TRIAL_COLUMNS,
    T,
)
from etid.errors import EtidError

FAST = settings(max_examples=50, deadline=None, database=None, derandomize=True)
REQUIRED = trials.REQUIRED_COLUMNS
USED = (*trials.REQUIRED_COLUMNS, *trials.OPTIONAL_COLUMNS)
FILE_NAME = "tube.csv"


# ---- synthetic recordings ----------------------------------------------------------------------
def synthetic_frame(n: int, seed: int, *, p_max_psi: float = 2.5) -> pd.DataFrame:
    """A valid recording in the lab's raw format: n samples at about 50 Hz."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 0.03, n - 1))])
    s = t / t[-1]
    length = -55.0 + 560.0 * s**1.5 + rng.normal(0.0, 0.2, n)
    theta = np.maximum(length + 55.0, 0.0) / 5.9
    cols: dict[str, object] = {
        "time_sec": t,
        "tof_pos_mm_1": 130.0 + 400.0 * s + rng.normal(0.0, 5.0, n),
        "tof_pos_mm_2": rng.normal(0.0, 50.0, n),
        "tof_pos_mm_3": rng.normal(0.0, 500.0, n),
        "reel_radians_1": theta,
        "reel_radians_2": np.gradient(theta, t),
        "reel_radians_3": rng.normal(0.0, 10.0, n),
        "reel_lin_mm_1": length,
        "reel_lin_mm_2": np.gradient(length, t),
        "reel_lin_mm_3": rng.normal(0.0, 100.0, n),
        "press_psi_1": 0.12 + p_max_psi * (1.0 - np.exp(-4.0 * s)),
        "press_psi_2": rng.normal(0.0, 1.0, n),
        "press_psi_3": rng.normal(0.0, 5.0, n),
        "flow_lpm_1": 0.3 + 0.6 * np.sin(np.pi * s) ** 2,
        "flow_lpm_2": rng.normal(0.0, 1.0, n),
        "flow_lpm_3": rng.normal(0.0, 5.0, n),
        "supply_psi": np.full(n, 2.404),
        "fric_level": ["hi"] * n,
        "inertia_level": ["lo"] * n,
        # looks like a number in scientific notation: must stay a string
        "hash": ["00123e45"] * n,
    }
    frame = pd.DataFrame(cols)
    assert tuple(frame.columns) == (*RAW_NUMERIC_COLUMNS, *RAW_TEXT_COLUMNS)
    return frame


def write_csv(frame: pd.DataFrame, folder: Path, name: str = FILE_NAME) -> Path:
    path = folder / name
    frame.to_csv(path, index=False)
    return path


@contextmanager
def tmp_folder() -> Iterator[Path]:
    """A fresh folder per hypothesis example (function-scoped fixtures do not reset)."""
    with tempfile.TemporaryDirectory(prefix="etid-trials-") as d:
        yield Path(d)


def rejected(path: Path, *parts: str) -> str:
    """read_recording's one-line error for path; it must name the file and all parts."""
    with pytest.raises(EtidError) as info:
        trials.read_recording(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path.name}: "), message
    assert "(expected" in message, message
    for part in parts:
        assert part in message, (part, message)
    return message


sizes = st.integers(min_value=10, max_value=60)
seeds = st.integers(min_value=0, max_value=2**32 - 1)


# ---- the valid file --------------------------------------------------------------------------
@FAST
@given(n=sizes, seed=seeds)
def test_valid_file_loads_and_converts_units(n: int, seed: int) -> None:
    frame = synthetic_frame(n, seed)
    with tmp_folder() as d:
        path = write_csv(frame, d)
        trial = trials.read_recording(path)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    data = trial.data
    assert tuple(data.columns) == TRIAL_COLUMNS
    assert all(dt == np.float64 for dt in data.dtypes)
    assert len(data) == n
    np.testing.assert_allclose(data[T], frame["time_sec"], rtol=1e-15)
    np.testing.assert_allclose(data[P_GAUGE], frame["press_psi_1"] * PA_PER_PSI, rtol=1e-14)
    np.testing.assert_allclose(data[FLOW], frame["flow_lpm_1"] * M3_S_PER_LPM, rtol=1e-14)
    np.testing.assert_allclose(data[L_REEL], frame["reel_lin_mm_1"] / 1000.0, rtol=1e-14)
    np.testing.assert_allclose(data[L_DOT_REEL], frame["reel_lin_mm_2"] / 1000.0, rtol=1e-14)
    np.testing.assert_allclose(data[TIP], frame["tof_pos_mm_1"] / 1000.0, rtol=1e-14)
    np.testing.assert_allclose(data[THETA_REEL], frame["reel_radians_1"], rtol=1e-14)
    assert trial.sha256 == digest
    assert trial.id == f"user-tube-{digest[:8]}"
    assert trial.path == path
    assert trial.rig == {}
    info = trial.info
    assert info.hash == "00123e45" and isinstance(info.hash, str)
    assert (info.kind, info.friction, info.inertia) == (KIND_EVERSION, "hi", "lo")
    assert info.supply_psi == pytest.approx(2.404)
    assert info.flow_gain_prior == trials.USER_FLOW_GAIN_PRIOR
    assert info.flow_logging == trials.USER_FLOW_LOGGING
    assert trial.t_end_s == pytest.approx(frame["time_sec"].iloc[-1])


def test_flow_is_never_rescaled(tmp_path: Path) -> None:
    frame = synthetic_frame(30, 1)
    trial = trials.read_recording(write_csv(frame, tmp_path))
    peak_lpm = trial.data[FLOW].max() / M3_S_PER_LPM
    assert peak_lpm == pytest.approx(frame["flow_lpm_1"].max(), rel=1e-12)


def test_optional_columns_may_be_absent(tmp_path: Path) -> None:
    frame = synthetic_frame(20, 2).drop(columns=["reel_lin_mm_2", "tof_pos_mm_1", "supply_psi"])
    frame = frame.drop(columns=["reel_radians_1", *RAW_TEXT_COLUMNS])
    trial = trials.read_recording(write_csv(frame, tmp_path))
    for col in (L_DOT_REEL, TIP, THETA_REEL):
        assert trial.data[col].isna().all()
    assert trial.data[[T, P_GAUGE, FLOW, L_REEL]].notna().all().all()
    assert trial.info.supply_psi is None
    assert trial.info.friction is None
    assert trial.info.hash == trial.sha256[:8]


def test_trial_id_and_rig_file(tmp_path: Path) -> None:
    rig = tmp_path / "myrig.json"
    rig.write_text(json.dumps({"known": {"rReel": 0.011, "J": 1e-4}}))
    path = write_csv(synthetic_frame(20, 3), tmp_path)
    trial = trials.read_recording(path, rig=rig, trial_id="my_run")
    assert trial.id == trial.info.id == "my_run"
    assert trial.rig == {"rReel": 0.011, "J": 1e-4}


def test_blank_lines_keep_line_numbers(tmp_path: Path) -> None:
    frame = synthetic_frame(20, 4)
    frame.loc[10, "flow_lpm_1"] = np.nan
    lines = frame.to_csv(index=False).splitlines()
    lines.insert(5, "")  # a blank line 6: data row 10 is now on line 13
    path = tmp_path / FILE_NAME
    path.write_text("\n".join(lines) + "\n\n")
    rejected(path, "row 13", "'flow_lpm_1'", "empty")  # to_csv writes NaN as ""


def test_window_and_summary(tmp_path: Path) -> None:
    path = write_csv(synthetic_frame(40, 5), tmp_path)
    trial = trials.read_recording(path)
    half = trial.window(trial.t_end_s / 2)
    assert half.t_end_s <= trial.t_end_s / 2
    assert 2 <= len(half.data) < len(trial.data)
    assert half.sha256 == trial.sha256 and half.info is trial.info
    assert trial.window(None) is trial
    with pytest.raises(EtidError, match="window"):
        trial.window(-1.0)
    text = trials.check_recording(path)
    assert "00123e45" in text and "tube" in text and "kPa gauge" in text
    assert "L/min as logged" in text


def test_synthetic_trial_digest_is_of_the_data(tmp_path: Path) -> None:
    base = trials.read_recording(write_csv(synthetic_frame(20, 6), tmp_path))
    synthetic = trials.Trial(id="demo", data=base.data.copy(), info=base.info)
    assert synthetic.sha256 == trials.data_sha256(base.data)
    assert len(synthetic.sha256) == 64
    changed = base.data.copy()
    changed.loc[3, P_GAUGE] += 1.0
    assert trials.data_sha256(changed) != synthetic.sha256


# ---- corrupted files ---------------------------------------------------------------------------
@FAST
@given(n=sizes, seed=seeds, col=st.sampled_from(REQUIRED))
def test_missing_required_column(n: int, seed: int, col: str) -> None:
    with tmp_folder() as d:
        path = write_csv(synthetic_frame(n, seed).drop(columns=[col]), d)
        message = rejected(path, f"column '{col}' missing")
    assert "did you mean" not in message


renamings = st.sampled_from(
    [str.upper, str.title, lambda c: f" {c}", lambda c: f"{c} ", lambda c: c.replace("_", " ")]
)


@FAST
@given(n=sizes, seed=seeds, col=st.sampled_from(REQUIRED), rename=renamings)
def test_renamed_required_column(n: int, seed: int, col: str, rename) -> None:
    new = rename(col)
    with tmp_folder() as d:
        path = write_csv(synthetic_frame(n, seed).rename(columns={col: new}), d)
        rejected(path, f"column '{col}' missing", f"did you mean {new!r}?")


bad_cells = st.sampled_from(["nan", "NaN", "inf", "-inf", "Infinity", "", "abc", "1.2.3", "n/a"])


@FAST
@given(data=st.data(), n=sizes, seed=seeds, col=st.sampled_from(USED), bad=bad_cells)
def test_bad_cell_names_row_and_column(
    data: st.DataObject, n: int, seed: int, col: str, bad: str
) -> None:
    row = data.draw(st.integers(min_value=0, max_value=n - 1), label="row")
    frame = synthetic_frame(n, seed).astype({col: object})
    frame.loc[row, col] = bad
    with tmp_folder() as d:
        path = write_csv(frame, d)
        # header = line 1, data row i (0-based) = line i + 2
        rejected(path, f"row {row + 2}, column '{col}'", "finite number")


@FAST
@given(data=st.data(), n=sizes, seed=seeds, backwards=st.booleans())
def test_time_not_increasing_names_first_row(
    data: st.DataObject, n: int, seed: int, backwards: bool
) -> None:
    row = data.draw(st.integers(min_value=1, max_value=n - 1), label="row")
    frame = synthetic_frame(n, seed)
    t = frame["time_sec"].to_numpy().copy()
    t[row] = t[row - 1] - (0.005 if backwards else 0.0)
    frame["time_sec"] = t
    with tmp_folder() as d:
        path = write_csv(frame, d)
        rejected(path, f"row {row + 2}, column 'time_sec'", "strictly increasing")


@FAST
@given(n=sizes, seed=seeds, p_max=st.floats(min_value=0.5, max_value=6.0))
def test_pressure_in_pascal(n: int, seed: int, p_max: float) -> None:
    frame = synthetic_frame(n, seed, p_max_psi=p_max)
    frame["press_psi_1"] *= PA_PER_PSI
    with tmp_folder() as d:
        rejected(write_csv(frame, d), "'press_psi_1'", "look like Pa", "psi gauge")


def test_pressure_in_kilopascal(tmp_path: Path) -> None:
    frame = synthetic_frame(30, 7, p_max_psi=12.0)
    frame["press_psi_1"] *= PA_PER_PSI / 1000.0
    rejected(write_csv(frame, tmp_path), "'press_psi_1'", "look like kPa")


def test_pressure_absolute(tmp_path: Path) -> None:
    frame = synthetic_frame(30, 8)
    frame["press_psi_1"] += 14.7
    rejected(write_csv(frame, tmp_path), "'press_psi_1'", "absolute", "gauge")


@FAST
@given(data=st.data(), n=sizes, seed=seeds, p=st.floats(min_value=-1000.0, max_value=-3.01))
def test_negative_pressure(data: st.DataObject, n: int, seed: int, p: float) -> None:
    row = data.draw(st.integers(min_value=0, max_value=n - 1), label="row")
    frame = synthetic_frame(n, seed)
    frame.loc[row, "press_psi_1"] = p
    expected = "look like" if abs(p) > trials.MAX_ABS_PSI else f"row {row + 2}"
    with tmp_folder() as d:
        rejected(write_csv(frame, d), "'press_psi_1'", expected)


@pytest.mark.parametrize(
    ("column", "factor", "parts"),
    [
        ("time_sec", 1000.0, ("'time_sec'", "milliseconds", "seconds")),
        ("reel_lin_mm_1", 1e-3, ("'reel_lin_mm_1'", "metres", "mm")),
        ("flow_lpm_1", 1000.0, ("'flow_lpm_1'", "L/min")),
    ],
)
def test_wrong_units(tmp_path: Path, column: str, factor: float, parts: tuple[str, ...]) -> None:
    frame = synthetic_frame(60, 9)
    frame[column] *= factor
    if column == "time_sec":  # a long recording: 60 samples over ~1.2 s → 1,200 "s"
        assert frame[column].iloc[-1] > trials.MAX_SECONDS
    rejected(write_csv(frame, tmp_path), *parts)


def test_constant_reel_length_is_fine(tmp_path: Path) -> None:
    """Fixed-volume fills hold the reel still (−52.41 mm throughout)."""
    frame = synthetic_frame(30, 10)
    frame["reel_lin_mm_1"] = -52.41
    frame["reel_lin_mm_2"] = 0
    frame["reel_radians_1"] = 0
    trial = trials.read_recording(write_csv(frame, tmp_path))
    assert (trial.data[L_REEL] == -0.05241).all()


@FAST
@given(k=st.integers(min_value=1, max_value=trials.MIN_SAMPLES - 1), seed=seeds)
def test_too_few_samples(k: int, seed: int) -> None:
    with tmp_folder() as d:
        rejected(write_csv(synthetic_frame(30, seed).head(k), d), f"only {k} samples")


@pytest.mark.parametrize(
    ("content", "parts"),
    [
        (b"", ("empty", "no samples")),
        (b"\n\n  \n", ("empty", "no samples")),
        (b"PK\x03\x04\x00\x00\x08\x00", ("binary",)),
        (b"<html><body>time_sec</body></html>\n", ("no commas",)),
        (b"time_sec,press_psi_1,flow_lpm_1,reel_lin_mm_1\n0,1,2,3\n1,2,3,4,5\n", ("line 3",)),
    ],
)
def test_not_a_recording(tmp_path: Path, content: bytes, parts: tuple[str, ...]) -> None:
    path = tmp_path / FILE_NAME
    path.write_bytes(content)
    rejected(path, *parts)


def test_header_only(tmp_path: Path) -> None:
    path = write_csv(synthetic_frame(20, 11).head(0), tmp_path)
    rejected(path, "no samples")


def test_file_missing(tmp_path: Path) -> None:
    rejected(tmp_path / FILE_NAME, "not found", str(tmp_path))


def test_duplicate_column(tmp_path: Path) -> None:
    frame = synthetic_frame(20, 12)
    frame.columns = [*frame.columns[:-1], "flow_lpm_1"]
    rejected(write_csv(frame, tmp_path), "'flow_lpm_1'", "twice")


# ---- rig files -------------------------------------------------------------------------------
def test_load_rig_toml_and_json(tmp_path: Path) -> None:
    toml = tmp_path / "rig.toml"
    toml.write_text('name = "x"\n[known]\nrReel = 0.0109\nJ = 3e-4\n[other]\na = "b"\n')
    assert trials.load_rig(toml) == {"rReel": 0.0109, "J": 3e-4}
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps({"name": "mine", "Vhousing": 1.2e-3}))
    assert trials.load_rig(flat) == {"Vhousing": 1.2e-3}


@pytest.mark.parametrize(
    ("name", "text", "parts"),
    [
        ("bad.toml", "[known]\nJ = nan\n", ("known.J", "finite number")),
        ("bad.toml", '[known]\nJ = "heavy"\n', ("known.J", "finite number")),
        ("bad.toml", "[known]\nJ = true\n", ("known.J",)),
        ("bad.toml", "J = 1.0\n", ("[known]",)),
        ("bad.toml", "[known\n", ("TOML",)),
        ("bad.json", '{"known": {"rReel": [1, 2]}}', ("known.rReel",)),
        ("bad.json", '{"rReel": "big"}', ("rReel",)),
        ("bad.json", "[1, 2]", ("object",)),
        ("bad.json", "{", ("JSON",)),
        ("bad.yaml", "J: 1\n", (".yaml",)),
    ],
)
def test_load_rig_errors(tmp_path: Path, name: str, text: str, parts: tuple[str, ...]) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(EtidError) as info:
        trials.load_rig(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{name}: ")
    for part in parts:
        assert part in message, (part, message)


def test_load_rig_missing(tmp_path: Path) -> None:
    with pytest.raises(EtidError, match=r"^none\.toml: not found"):
        trials.load_rig(tmp_path / "none.toml")


# ---- the manifest (in the repository, no data needed) --------------------------------------
def test_manifest_and_resolution() -> None:
    manifest = trials.load_manifest()
    assert len(manifest) == 15
    assert all(isinstance(info.hash, str) and len(info.hash) == 8 for info in manifest.values())
    assert trials.resolve_trial_id("tube1_t4") == "tube1_t4"
    assert trials.resolve_trial_id("15G42423") == "tube1_t4"
    assert trials.resolve_trial_id("  tube 1,  Trial 2 (HI inertia, hi friction) ") == "tube1_t4"
    assert trials.resolve_trial_id("Demo") == "demo"
    with pytest.raises(EtidError) as info:
        trials.resolve_trial_id("xyz")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("unknown trial 'xyz': expected one of tube1_t1, ")
    assert ", demo" in message


def test_trials_table() -> None:
    table = trials.trials_table()
    assert len(table) == 15
    for col in ("id", "hash", "kind", "tube", "trial", "inertia", "friction", "supply_psi"):
        assert col in table.columns
    for col in ("flow_gain_prior", "reference_set", "aliases", "file"):
        assert col in table.columns
    row = table.set_index("id").loc["tube1_t4"]
    assert row["hash"] == "15g42423"
    assert "Tube 1, Trial 2 (hi inertia, hi friction)" in row["aliases"]
