"""The diagnosis (etid.diagnose): the structure test, the residual in words, the baseline
spec, and one short diagnosis end to end through the user's path (a synthetic trial in the
lab's CSV format with a withheld leak, read with its rig file, ``etid diagnose --data --rig
--json``): the leak is named with its magnitude, and the JSON has exactly the issue's keys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid.cli import main
from etid.diagnose.benchmark import Case, outcome, write_case
from etid.diagnose.residuals import describe
from etid.diagnose.spec import BASELINE_FIXED, baseline_spec, parse_known
from etid.diagnose.structure import structure_test
from etid.errors import EtidError
from etid.synthetic import correlated_noise, sample_times

SCHEMA_KEYS = {"trial", "verdict", "selected", "located", "ranking", "rmse"}
SELECTED_KEYS = {"effect", "parameters", "interval", "shrink"}
RMSE_KEYS = {"baseline", "final", "held_out_baseline", "held_out_final"}


def test_structure_test_tells_noise_from_structure() -> None:
    rng = np.random.default_rng(5)
    t = sample_times(6.0, rng)
    noise = [structure_test(correlated_noise(t, 1.0, 0.05, 3, rng), t) for _ in range(40)]
    assert np.mean([s.structured for s in noise]) <= 0.05
    slow = [
        structure_test(correlated_noise(t, 1.0, 0.05, 3, rng) + 2.0 * np.sin(t), t)
        for _ in range(20)
    ]
    assert all(s.structured for s in slow)
    assert min(s.ratio for s in slow) > max(s.ratio for s in noise)


def test_residual_in_words() -> None:
    t = np.linspace(0, 6, 300)
    model = 1e-4 * (1.0 + np.sin(t))
    sub = pd.DataFrame(
        {
            "t": t,
            "phase": "burst",
            "flow_model": model,
            "flow_resid": model - 0.1 * model,  # the data read 10× low
            "pressure_model": np.ones_like(t),
            "pressure_resid": np.full_like(t, -1500.0),  # the data read 1.5 kPa high
        }
    )
    assert describe(sub, "flow").startswith("flow reads 10× low throughout")
    assert describe(sub, "pressure") == "pressure reads 1.5 kPa high throughout"


def test_baseline_spec() -> None:
    spec = baseline_spec()
    assert spec.options.compartments == 1
    assert spec.options.initial_moles_exclude_supply_line is False  # starts at atmosphere
    assert set(spec.free) & {"t_start", "L_offset"} == {"t_start", "L_offset"}
    assert not set(spec.free) & {"flow_gain", "P_offset", "K2drag", "threshold_taper"}
    assert spec.fixed["flow_gain"] == 1.0 == BASELINE_FIXED["flow_gain"]
    known = baseline_spec({"flow_gain": 0.097})
    assert known.fixed["flow_gain"] == 0.097
    two = baseline_spec(baseline_effects=["two_compartment"])
    assert two.options.compartments == 2 and "ET_Res_ratio" in two.free
    assert two.effects == ("two_compartment",)


@pytest.mark.parametrize(
    ("items", "match"),
    [
        (["flow_gain"], "expected name=value"),
        (["nope=1"], "unknown parameter"),
        (["flow_gain=abc"], "expected a number"),
    ],
)
def test_known_is_checked(items: list[str], match: str) -> None:
    with pytest.raises(EtidError, match=match) as exc:
        parse_known(items)
    assert "\n" not in str(exc.value)


def test_bad_input_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", "--trial", "demo", "--baseline", "three_compartment"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown effect 'three_compartment'" in err


def test_diagnosis_names_a_withheld_leak(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("ETID_FAST", "1")
    case = Case("leak_test", "library", "leak", {}, 3)
    csv, rig, record = write_case(case, tmp_path)
    code = main(
        [
            "diagnose",
            "--data",
            str(csv),
            "--rig",
            str(rig),
            "--json",
            "--t-end",
            "4",
            "--jobs",
            "1",
            "--candidates",
            "leak,flow_gain",
            "--out-dir",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == SCHEMA_KEYS
    assert set(out["rmse"]) == RMSE_KEYS
    assert out["verdict"] == "leak"
    sel = out["selected"][0]
    assert set(sel) == SELECTED_KEYS
    G = sel["parameters"]["G_leak"]
    true_G = record["truth"]["G_leak"]
    assert abs(G - true_G) < 0.1 * true_G
    lo, hi = sel["interval"]["G_leak"]
    assert lo <= G <= hi
    assert sel["shrink"]["flow"] < 0.2  # the flow residual shrinks at least fivefold
    (saved,) = tmp_path.glob("user-leak_test-*.diagnose.json")  # a user's file: its own id
    assert saved.with_suffix("").with_suffix(".diagnose.png").is_file()
    from etid.diagnose.result import DiagnoseResult

    res = DiagnoseResult.load(saved)
    assert outcome(record, res)["correct"]


@pytest.mark.parametrize("effect", ["sensor_lag_flow", "sensor_lag_pressure"])
def test_benchmark_case_carries_a_sensor_lag(tmp_path: Path, effect: str) -> None:
    """A benchmark case's sensor lag is in its data (it used to go into the parameter set,
    which the simulator ignores): at the truth the lagged model fits better than the
    unlagged one."""
    from etid.data import read_recording
    from etid.diagnose.effects import LIBRARY
    from etid.diagnose.run import Settings, fit_at, fit_mask, floors, problem_for
    from etid.model.registry import REGISTRY

    csv, rig, record = write_case(Case(f"{effect}_t", "library", effect, {}, 11), tmp_path)
    (name,) = LIBRARY[effect].parameter_names
    assert record["nuisance"][name] == record["truth"][name] > 0
    problem = problem_for(read_recording(csv, rig=rig), Settings(t_end_s=4.0))
    mask, floor = fit_mask(problem.t), floors(problem)
    base = {n: float(problem.base[n]) for n in REGISTRY if REGISTRY[n].in_model}
    spec = baseline_spec(relative_to=base).with_effect(LIBRARY[effect], base)
    truth = {**record["baseline_truth"], **record["nuisance"]}
    with_lag = fit_at(problem, spec, mask, floor, truth).m2ll
    without = fit_at(problem, spec, mask, floor, {**truth, name: 0.0}).m2ll
    assert with_lag < without - 50.0


def test_threshold_lines_recover_eq19() -> None:
    """Eq. 19 through the bursts: onsets on P₂ − taper·L, ends on P₁ + taper·L."""
    from etid.data.bursts import threshold_lines

    L_on, L_end = np.array([0.0, 0.12, 0.25, 0.4]), np.array([0.1, 0.22, 0.37])
    P2, P1, taper = 112_000.0, 108_500.0, 4200.0
    got = threshold_lines(L_on, P2 - taper * L_on, L_end, P1 + taper * L_end)
    np.testing.assert_allclose(got, (P2, P1, taper), rtol=1e-9)


def test_diagnosis_names_a_withheld_threshold_taper(tmp_path: Path, capsys, monkeypatch) -> None:
    """Thresholds that converge with length until they lock (from about a third of the
    length on): the baseline's optimum has merged thresholds (no hysteresis, steady growth),
    where the taper does nothing, so only the search from the taper read off the bursts
    finds it. Named, with its magnitude within 10 % and inside its interval."""
    monkeypatch.setenv("ETID_FAST", "1")
    case = Case("taper_test", "library", "threshold_taper", {}, 9)
    csv, rig, record = write_case(case, tmp_path)
    code = main(
        [
            *("diagnose", "--data", str(csv), "--rig", str(rig), "--json", "--jobs", "1"),
            *("--candidates", "threshold_taper,length_drag,reel_dynamics"),
            *("--out-dir", str(tmp_path)),
        ]
    )
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "threshold_taper"
    sel = out["selected"][0]
    taper, true_taper = sel["parameters"]["threshold_taper"], record["truth"]["threshold_taper"]
    assert abs(taper - true_taper) < 0.1 * true_taper
    lo, hi = sel["interval"]["threshold_taper"]
    assert lo <= true_taper <= hi


def test_a_run_that_blew_up_is_infinitely_bad_and_quiet() -> None:
    """A simulation whose readings overflow costs +inf (then 1e30 in a batch), with no
    RuntimeWarning on the user's terminal."""
    import warnings

    from etid.diagnose.likelihood import mean_squares

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ms = mean_squares({"flow": np.array([1e300, 1.0]), "length": np.zeros(2)}, np.ones(2, bool))
    assert ms["flow"] == np.inf and ms["length"] == 0.0


@pytest.mark.parametrize(
    ("shrink_pressure", "verdict"), [(0.91, "unexplained"), (0.6, "flow_gain")]
)
def test_an_effect_explains_the_gap_only_in_its_most_structured_signal(
    shrink_pressure: float, verdict: str
) -> None:
    """A flow gain that removes 99 % of a flow residual three times the noise does not explain
    a pressure residual thirty times it (the pressure-sensor non-linearity of the benchmark);
    one that also removes ≥ half of the pressure's squared residual does."""
    from types import SimpleNamespace

    from etid.diagnose.benchmark import rescored_verdict

    structure = {
        "pressure": {"structured": True, "ratio": 4.1, "noise_ratio": 34.0},
        "flow": {"structured": True, "ratio": 3.2, "noise_ratio": 3.1},
        "length": {"structured": False, "ratio": 1.1, "noise_ratio": 1.5},
    }
    shrink = {"pressure": shrink_pressure, "flow": 0.1, "length": 0.5}
    res = SimpleNamespace(
        verdict="flow_gain",
        selected=[{"effect": "flow_gain", "shrink": shrink}],
        structure={"baseline": structure},
    )
    assert rescored_verdict(res) == verdict
