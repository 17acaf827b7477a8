"""Fit results on disk (etid.results): the JSON round trip of FitResult, its schema checks, and
atomic writes (no temp files left, permissions from the umask)."""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

import pytest

from etid._io import atomic_write_bytes, atomic_write_text, code_version
from etid.errors import EtidError
from etid.fitting.result import (
    SCHEMA,
    SCHEMA_VERSION,
    Costs,
    FitResult,
    Scores,
    ScreenRecord,
    SolverRecord,
)
from etid.model.options import preset
from etid.parameter_sets import parameter_set


def make_result(**over) -> FitResult:
    ps = parameter_set("demo")
    free = ["Psource", "Rsource", "PBA_static", "PHalt_dyn", "Kdrag"]
    kw = dict(
        trial_id="tube1_t2",
        data_sha256="ab" * 32,
        data_file="eversion-2024-05/eversion_52f8bea7-hi-inr_lo-fric_tube-1_trial-2.csv",
        window_s=(0.0, 6.5),
        preset="evtmod",
        model_options=preset("evtmod").to_dict(),
        fit_options={"n_starts": 4, "bounds": "table", "stages": [[1.0, 2e-3, 5e-3, 40]]},
        parameters={n: ps[n] for n in ps.complete() if n in ps.values},
        free=free,
        nuisance={"flow_gain": 0.102, "P_offset": 1346.0, "L_offset": -0.031, "t_start": -0.12},
        bounds={"Psource": [118_000.0, 145_000.0], "Kdrag": [0.15, 6.0]},
        at_bounds={"Kdrag": "upper"},
        rmse={
            "smooth": Scores(0.41, 0.08, 6.2),
            "exact": Scores(0.44, 0.09, 7.0),
        },
        cost=Costs(smooth=123.4, exact=130.2),
        sigma={"pressure_Pa": 60.0, "flow_m3_s": 1.7e-6, "length_m": 5e-4},
        solver=SolverRecord("ipopt ok", "Solve_Succeeded", 57, ScreenRecord(512, 3.2, 0.9)),
        wall_time_s=42.5,
        version={"etid_version": "0.1.0", "git_commit": "0" * 40, "git_dirty": False},
        created="2024-08-27T12:00:00+00:00",
        covariance=[[1.0, 0.1], [0.1, 2.0]],
        units={"Psource": "Pa", "Kdrag": "N·s/m"},
    )
    kw.update(over)
    return FitResult(**kw)


# ---- FitResult ---------------------------------------------------------------------------------
def test_round_trip(tmp_path: Path) -> None:
    res = make_result()
    path = res.save(tmp_path / "fits" / "tube1_t2.json")  # parent created
    assert path.is_file()
    back = FitResult.load(path)
    assert back.to_dict() == res.to_dict()  # NaN (an unrecorded speed RMSE) is not == itself
    assert back.rmse["exact"] == res.rmse["exact"] or math.isnan(back.rmse["exact"].speed_mm_s)
    assert isinstance(back.window_s, tuple)
    assert sorted(p.name for p in path.parent.iterdir()) == ["tube1_t2.json"]
    d = json.loads(path.read_text())
    assert d["schema"] == SCHEMA and d["schema_version"] == SCHEMA_VERSION


def test_round_trip_without_covariance(tmp_path: Path) -> None:
    res = make_result(covariance=None, at_bounds={})
    assert FitResult.load(res.save(tmp_path / "r.json")).to_dict() == res.to_dict()


def test_nan_is_written_as_null(tmp_path: Path) -> None:
    res = make_result(cost=Costs(smooth=math.nan, exact=1.0))
    path = res.save(tmp_path / "r.json")

    def no_constants(name: str) -> None:
        raise AssertionError(f"non-standard JSON constant {name}")

    d = json.loads(path.read_text(), parse_constant=no_constants)  # strict JSON
    assert d["cost"]["smooth"] is None
    cost = FitResult.load(path).cost
    assert math.isnan(cost.smooth) and cost.exact == 1.0


def test_the_result_rebuilds_its_model(tmp_path: Path) -> None:
    res = FitResult.load(make_result().save(tmp_path / "r.json"))
    assert res.options() == preset("evtmod")
    ps = res.parameter_set()
    assert ps["Kdrag"] == parameter_set("demo")["Kdrag"]
    assert ps.structure == {"compartments": 2, "split": "supply_line", "radius_profile": "constant"}


def test_summary_names_the_free_parameters() -> None:
    text = make_result().summary()
    assert text.startswith("[[etid fit: tube1_t2]]")
    for name in ("Psource", "Kdrag", "flow_gain", "AT UPPER BOUND"):
        assert name in text


def _saved_dict(tmp_path: Path) -> dict:
    return json.loads(make_result().save(tmp_path / "r.json").read_text())


@pytest.mark.parametrize("schema", ["etid.fits", "", None, 3])
def test_wrong_schema(tmp_path: Path, schema: object) -> None:
    d = _saved_dict(tmp_path)
    d["schema"] = schema
    f = tmp_path / "wrong.json"
    f.write_text(json.dumps(d))
    with pytest.raises(EtidError, match="not an etid fit") as exc:
        FitResult.load(f)
    assert "\n" not in str(exc.value)
    with pytest.raises(EtidError, match="not an etid fit"):
        FitResult.from_dict({k: v for k, v in d.items() if k != "schema"})


def test_newer_schema_version(tmp_path: Path) -> None:
    d = _saved_dict(tmp_path)
    d["schema_version"] = SCHEMA_VERSION + 1
    f = tmp_path / "newer.json"
    f.write_text(json.dumps(d))
    with pytest.raises(EtidError, match="expected at most"):
        FitResult.load(f)


def test_older_schema_version_and_unknown_keys_load(tmp_path: Path) -> None:
    d = _saved_dict(tmp_path)
    del d["content_sha256"]  # as written before the checksum existed
    d["schema_version"] = 1
    d["added_by_a_later_tool"] = {"x": 1}
    assert FitResult.from_dict(d).trial_id == "tube1_t2"


def test_a_hand_edited_fit_is_refused(tmp_path: Path) -> None:
    d = _saved_dict(tmp_path)
    d["rmse"]["exact"]["pressure_kPa"] = 0.01  # better than it was
    f = tmp_path / "edited.json"
    f.write_text(json.dumps(d))
    with pytest.raises(EtidError, match="does not match its checksum") as exc:
        FitResult.load(f)
    assert "\n" not in str(exc.value)


def test_a_string_where_a_number_belongs_is_named(tmp_path: Path) -> None:
    d = _saved_dict(tmp_path)
    del d["content_sha256"]
    d["parameters"]["Kdrag"] = "fast"
    with pytest.raises(EtidError, match=r"parameters\.Kdrag: 'fast' \(expected a number\)"):
        FitResult.from_dict(d)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, "not found \\(expected etid fit\\)"),
        ("{truncated", "not valid JSON"),
        (json.dumps({"schema": SCHEMA, "schema_version": 1, "trial_id": "x"}), "incomplete"),
    ],
)
def test_bad_files(tmp_path: Path, content: str | None, match: str) -> None:
    f = tmp_path / "fit.json"
    if content is not None:
        f.write_text(content)
    with pytest.raises(EtidError, match=match) as exc:
        FitResult.load(f)
    assert "\n" not in str(exc.value)


def test_code_version() -> None:
    v = code_version()
    assert v["etid_version"] == "0.1.0"
    assert set(v) == {"etid_version", "git_commit", "git_dirty"}


# ---- atomic writes -----------------------------------------------------------------------------
@pytest.fixture
def umask():
    """``os.umask`` for one test; the previous mask is restored afterwards."""
    old = os.umask(0o022)
    try:
        yield os.umask
    finally:
        os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077, 0o002])
def test_atomic_write_mode_follows_umask(tmp_path: Path, umask, mask: int) -> None:
    umask(mask)
    path = atomic_write_text(tmp_path / "out.txt", "θ = 2L/r\n")
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    assert path.read_text(encoding="utf-8") == "θ = 2L/r\n"


def test_atomic_write_leaves_no_temp_files(tmp_path: Path) -> None:
    target = tmp_path / "a.json"
    for i in range(3):
        atomic_write_text(target, f"{i}\n")
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.bin"]
    assert target.read_text() == "2\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"


def test_failed_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "fit.json"
    atomic_write_text(target, "old\n")

    def broken_replace(src, dst):  # the signature of os.replace
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(EtidError, match=r"fit\.json: cannot write: disk full"):
        atomic_write_text(target, "new\n")
    monkeypatch.undo()
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["fit.json"]  # the temp file is gone


def test_interrupted_write_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "fit.json"
    atomic_write_text(target, "old\n")

    def interrupted(fd: int) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(target, "new\n")
    monkeypatch.undo()
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["fit.json"]
