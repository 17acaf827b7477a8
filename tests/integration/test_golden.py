"""The exact simulator against the 30 golden trajectories of the author's reference simulator
(``evtmod-reference/``), each run with the default ``evtmod`` preset, the set's own
``.params.json`` and the step size and recording stride of ``index.json``. The golden files
are the author's simulator's own output; ``scripts/regenerate_golden.py`` makes them again,
byte for byte, from checkouts of evtMod (0466091) and evtParams (a30ec16). Without them every
test here is skipped with that reason.

Tolerances (measured today: every quantity agrees to the golden files' ten printed digits —
L to ≤ 5e-9 m, pressure ≤ 1e-4 Pa RMS, θ ≤ 1e-6 rad, flows ≤ 5e-12 m³/s, thresholds ≤ 1e-4 Pa,
the mode sequence identical):

======================  ==============  ===================================================
quantity                tolerance       why this size
======================  ==============  ===================================================
L                       1 mm, max abs   the reel encoder's resolution class
sensed pressure         20 Pa, RMS      a third of the sensor noise (σ ≈ 60 Pa)
mode sequence           identical       run-length collapsed: same bursts, same order
θ                       0.1 rad, max    θ = 2L/r while taut: 1 mm of L is 0.18 rad
L̇                       2 mm/s, RMS     a few % of a burst's peak speed
f_source                2e-7 m³/s, RMS  20 Pa across Rsource (≈ 1e8 Pa·s/m³)
F_ever                  0.02 N, RMS     20 Pa on ½·πR² of the widest (ramp) tube
P_breakaway, P_stuck    5 Pa, max abs   1 mm of L at the steepest taper (3800 Pa/m)
======================  ==============  ===================================================

A second, tight tier (:func:`test_reproduces_golden_to_print_precision`) guards the reference
conventions themselves: switching on the current instead of the previous step's pressure
(it moves L by ≤ 0.65 mm) passes the tolerances above for 25 of the 30 sets, while the tight
tier — 1 µm, 0.01 Pa max, an identical mode in every row — fails it on 23. Loosen that tier
only for a deliberate change of the kernel's arithmetic.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etid import paths
from etid.errors import DataNotFoundError
from etid.parameter_sets import read_parameter_file
from etid.simulate import simulate

pytestmark = pytest.mark.data

T_END_S = 8.0
TOL_L_M = 1e-3
TOL_P_RMS_PA = 20.0
TOL_THETA_RAD = 0.1
TOL_LDOT_RMS_M_S = 2e-3
TOL_FLOW_RMS_M3_S = 2e-7
TOL_FEVER_RMS_N = 0.02
TOL_THRESHOLD_PA = 5.0
TIGHT_L_M = 1e-6
TIGHT_P_PA = 0.01


def _golden_names() -> list[str]:
    """Set names from index.json, or the expected 30 when the data is absent (the fixture then
    skips each test with the reason)."""
    try:
        index = paths.reference_dir() / "index.json"
        return sorted(json.loads(index.read_text()))
    except (DataNotFoundError, OSError):
        nums = (*range(9), 10, 11, 12, 13, 14, 15)
        return sorted(f"{g}_set{n}" for g in ("1comp", "2comp") for n in nums)


NAMES = _golden_names()


@pytest.fixture(scope="module")
def index(reference_dir: Path) -> dict[str, dict]:
    return json.loads((reference_dir / "index.json").read_text())


def _rms(a: pd.Series, b: pd.Series) -> float:
    return float(np.sqrt(np.mean((a.to_numpy() - b.to_numpy()) ** 2)))


def _max_abs(a: pd.Series, b: pd.Series) -> float:
    return float(np.max(np.abs(a.to_numpy() - b.to_numpy())))


def _runs(x: pd.Series) -> list[int]:
    """Run-length collapsed sequence: [2, 0, 2, 0, 2] for stuck, grow, stuck, grow, stuck."""
    v = x.to_numpy().astype(int)
    keep = np.r_[True, v[1:] != v[:-1]]
    return v[keep].tolist()


def _golden_and_simulated(
    reference_dir: Path, index: dict[str, dict], name: str
) -> tuple[object, pd.DataFrame, pd.DataFrame]:
    """The golden set's parameters, its trajectory, and etid's run of it on the same grid."""
    entry = index[name]
    ps = read_parameter_file(reference_dir / f"{name}.params.json")
    golden = pd.read_csv(reference_dir / f"{name}.csv")
    sim = simulate(ps, t_end=T_END_S, dt=entry["dt"], record_every=entry["every_nth_step"])
    return ps, golden, sim


def test_thirty_golden_sets(index: dict[str, dict]) -> None:
    assert len(index) == 30
    assert sorted(index) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_reproduces_golden_trajectory(
    reference_dir: Path, index: dict[str, dict], name: str
) -> None:
    entry = index[name]
    ps, golden, sim = _golden_and_simulated(reference_dir, index, name)

    assert len(sim) == len(golden) == entry["rows"]
    np.testing.assert_allclose(sim["t"], golden["t"], rtol=0, atol=1e-9)

    two = ps.structure["compartments"] == 2
    p_golden = golden["P_C2" if two else "P_C1"]  # what the reference's pressure sensor reads

    assert _max_abs(sim["L"], golden["L"]) <= TOL_L_M
    assert _rms(sim["P_sensor"], p_golden) <= TOL_P_RMS_PA
    assert _runs(sim["mode"]) == _runs(golden["state"])
    assert _max_abs(sim["theta"], golden["theta"]) <= TOL_THETA_RAD
    assert _rms(sim["L_dot"], golden["L_dot"]) <= TOL_LDOT_RMS_M_S
    assert _rms(sim["f_source"], golden["f_source"]) <= TOL_FLOW_RMS_M3_S
    assert _rms(sim["F_ever"], golden["F_ever"]) <= TOL_FEVER_RMS_N
    assert _max_abs(sim["P_breakaway"], golden["P_breakaway"]) <= TOL_THRESHOLD_PA
    assert _max_abs(sim["P_stuck"], golden["P_stuck"]) <= TOL_THRESHOLD_PA


@pytest.mark.parametrize("name", NAMES)
def test_reproduces_golden_to_print_precision(
    reference_dir: Path, index: dict[str, dict], name: str
) -> None:
    ps, golden, sim = _golden_and_simulated(reference_dir, index, name)
    p_golden = golden["P_C2" if ps.structure["compartments"] == 2 else "P_C1"]
    assert _max_abs(sim["L"], golden["L"]) <= TIGHT_L_M
    assert _max_abs(sim["P_sensor"], p_golden) <= TIGHT_P_PA
    np.testing.assert_array_equal(sim["mode"].to_numpy(), golden["state"].to_numpy())


@pytest.mark.parametrize("name", ["2comp_set8", "1comp_set0"])
def test_golden_conventions(reference_dir: Path, index: dict[str, dict], name: str) -> None:
    """Conventions the data README documents, seen in the simulator's own columns: L(0) =
    2.5 mm, no SLACK, one-compartment runs start below atmosphere (P(0) ≈ 92 kPa after the
    first step), V_C1 = Vhousing in the golden file."""
    ps, golden, sim = _golden_and_simulated(reference_dir, index, name)
    assert sim["L"].iloc[0] == pytest.approx(0.0025)
    assert not set(sim["mode"].unique()) & {1, 3}
    assert np.allclose(golden["V_C1"], ps["Vhousing"])
    if ps.structure["compartments"] == 1:
        assert 91_000.0 < sim["P_sensor"].iloc[0] < 93_000.0
        assert (golden["P_C2"] == 0.0).all()
