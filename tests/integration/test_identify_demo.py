"""``etid identify`` end to end on the demo trial, in a reduced setting (few profile points).

The demo is fitted on a 3 s window (a quick fit, saved where the command looks for it). The
tip does not reach the end stop in 3 s, so Lmax must not come out identifiable: the
"too short to reach the end stop" case of the issue.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from etid.cli import main
from etid.fitting.fit import fit
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem
from etid.identify.result import IdentifyResult
from etid.trials import load_trial

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo_fit(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fits")
    options = FitOptions.quick(
        t_end_s=3.0,
        n_screen=16,
        n_starts=1,
        polish=False,
        n_burst_starts=0,
        stages=((3.0, 5e-3, 1e-2, 15),),
    )
    res = fit(make_problem(load_trial("demo"), options))
    res.save(folder / "demo.json")
    return folder


def test_identify_demo_json_page_and_resume(
    demo_fit: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["identify", "--trial", "demo", "--dir", str(demo_fit), "--fast", "--points", "2"]
    args += ["--params", "Psource,Lmax", "--jobs", "1", "--json"]
    assert main(args) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"trial", "parameters", "correlation", "wall_s"}
    assert [p["name"] for p in d["parameters"]] == ["Psource", "Lmax"]
    lmax = d["parameters"][1]
    assert lmax["verdict"] != "identifiable"  # 3 s: the end stop is never reached
    assert lmax["ci95"][1] is None
    saved = IdentifyResult.load(demo_fit / "demo.identify.json")
    assert set(saved.profiles) == {"Psource", "Lmax"}
    assert saved.noise["tau_pooled"] >= 1.0
    for suffix in (".identify.md", ".profiles.png", ".correlation.png"):
        assert (demo_fit / f"demo{suffix}").stat().st_size > 0
    page = (demo_fit / "demo.identify.md").read_text()
    assert "Lmax" in page and "Noise correction" in page
    # a second run reuses the saved profiles (same fit, same options)
    assert main([*args, "--no-figures"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["parameters"] == d["parameters"]
    resumed = IdentifyResult.load(demo_fit / "demo.identify.json")
    for name, rec in saved.profiles.items():
        assert resumed.profiles[name].values == rec.values  # not recomputed
        assert resumed.profiles[name].wall_time_s == rec.wall_time_s


def test_identify_bad_parameter_is_one_line(
    demo_fit: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["identify", "--trial", "demo", "--dir", str(demo_fit), "--params", "Kdrg"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Kdrg" in err[0] and "expected" in err[0]


@pytest.mark.parametrize("step", ["0", "-5e-5", "nan", "fast"])
def test_identify_bad_step_is_one_line(
    demo_fit: Path, capsys: pytest.CaptureFixture[str], step: str
) -> None:
    assert main(["identify", "--trial", "demo", "--dir", str(demo_fit), f"--dt={step}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dt" in err[0] and step in err[0] and "expected" in err[0]
