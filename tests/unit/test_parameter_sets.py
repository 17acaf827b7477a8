"""Parameter sets (etid.parameter_sets): the built-in sets keep the seed's numbers, the author's
text format parses into values, structure and extras, etid's TOML/JSON round-trip, and (with the
lab's data folder) every hand-tuned and golden set loads."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from etid.constants import SPLIT_HOUSING, SPLIT_SUPPLY_LINE
from etid.errors import EtidError
from etid.model.registry import REGISTRY
from etid.model.sensors import AUTHOR_ATMOSPHERE_PA
from etid.parameter_sets import (
    BUILTIN,
    ParameterSet,
    parameter_set,
    read_parameter_file,
)

# seed §3 (Baseline Parameter Values), SI
BASELINE = {
    "moles_per_m3": 44.623,
    "Psource": 120_660.0,
    "Rsource": 1.0e8,
    "Vhousing": 1.4616e-3,
    "Kdrag": 0.3,
    "PBA_static": 117_210.0,
    "PHalt_dyn": 110_320.0,
    "Patm": 101_320.0,
    "ET_radius": 0.0125,
}
# seed §4 (Modified Parameter Values): the starred J, Vhousing, Kdrag, Threshold Taper and the
# new thresholds and source pressure
MODIFIED = {
    "moles_per_m3": 44.623,
    "Patm": 101_320.0,
    "Psource": 122_010.0,
    "Rsource": 1.0e8,
    "J": 1.02e-3,
    "Vhousing": 1.4616e-4,
    "Kdrag": 1.2,
    "threshold_taper": 3571.4,
    "PBA_static": 118_560.0,
    "PHalt_dyn": 111_670.0,
    "ET_radius": 0.0125,
}

AUTHOR_TEXT = """\
# a hand-tuned set in the author's format
COMP1               : supply_tubing   # compartment 1 is the supply line
Compartments        : 2.0000000E+00
DataFile            : 15g42423
ET_RofL_mode        : ramp
ET_Res_ratio        : .25
ET_radius           : 1.2500000E-02
Kdrag               : 1.0       # plain old damping
K2drag              : 6.
Lmax                : 0.425
PBA_static          : 1.120E+05
PHalt_dyn           : 1.10E+05
Patmosphere         : 1.0132000E+05
Psource_SIu         : 1.175E+05
Rsource_SIu         : 1.30E+08
Threshold Taper     : 1.5E+03
Vhousing_m3         : 1.2600000E-03
dt                  : 2.5000000E-04

th_dot_minCoulomb   : 7.0000000E-02
"""


# ---- built-in sets -------------------------------------------------------------------------
@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_sets_load(name: str) -> None:
    ps = parameter_set(name)
    assert ps.name == name
    assert ps.source
    assert set(ps.values) <= set(REGISTRY)
    assert all(math.isfinite(v) for v in ps.values.values())
    assert ps.model_vector().shape == (len(REGISTRY.model_names),)
    assert parameter_set(name.upper()).values == ps.values  # names are case-insensitive


@pytest.mark.parametrize(("name", "pinned"), [("baseline", BASELINE), ("modified", MODIFIED)])
def test_seed_sets_keep_their_values(name: str, pinned: dict[str, float]) -> None:
    ps = parameter_set(name)
    for key, value in pinned.items():
        assert key in ps, f"{name}: {key} not set explicitly"
        assert ps[key] == value, key  # exact: these are the seed's printed numbers
    assert ps.structure == {"compartments": 1, "split": SPLIT_HOUSING}


def test_baseline_listing_is_consistent() -> None:
    """The seed's derived numbers follow from the set: area πR², the load line's flow and
    speed intercepts (computed by the author against his 14.5 psi atmosphere; the listing
    prints five digits of rounded inputs, hence rel=2e-4)."""
    ps = parameter_set("baseline")
    area = math.pi * ps["ET_radius"] ** 2
    assert area == pytest.approx(4.9087e-4, rel=1e-4)
    f_intercept = (ps["Psource"] - AUTHOR_ATMOSPHERE_PA) / ps["Rsource"]
    assert f_intercept == pytest.approx(2.0684e-4, rel=2e-4)
    assert f_intercept / area == pytest.approx(4.2137e-1, rel=2e-4)


def test_modified_changes_only_starred_and_threshold_values() -> None:
    base, mod = parameter_set("baseline"), parameter_set("modified")
    changed = {n for n in REGISTRY if base[n] != mod[n]}
    assert changed == {
        "J",
        "Vhousing",
        "Kdrag",
        "threshold_taper",
        "PBA_static",
        "PHalt_dyn",
        "Psource",
    }


def test_demo_set() -> None:
    ps = parameter_set("demo")
    assert ps.structure == {
        "compartments": 2,
        "split": SPLIT_SUPPLY_LINE,
        "radius_profile": "constant",
    }
    # its free parameters sit inside Table 1's ranges
    for n, p in REGISTRY.items():
        if p.role == "free":
            lo, hi = p.bounds
            assert lo <= ps[n] <= hi, n
    assert ps["Lmax"] == 0.55
    assert ps["P_offset"] == 300.0 and ps["L_offset"] == -0.03 and ps["t_start"] == -0.05


def test_missing_values_fall_back_to_registry_defaults() -> None:
    ps = ParameterSet({"Kdrag": 1.5})
    assert ps["Kdrag"] == 1.5
    assert ps["Psource"] == REGISTRY["Psource"].default
    assert "Psource" not in ps
    assert ps.complete().keys() == set(REGISTRY)


def test_with_values_does_not_mutate() -> None:
    ps = parameter_set("demo")
    ps2 = ps.with_values(Kdrag=3.0)
    assert ps["Kdrag"] == 0.8 and ps2["Kdrag"] == 3.0
    assert ps2.structure == ps.structure


def test_unknown_builtin_name() -> None:
    with pytest.raises(EtidError, match="unknown parameter set 'basline'") as exc:
        parameter_set("basline")
    assert "\n" not in str(exc.value)


# ---- the author's text format ----------------------------------------------------------------
def test_author_text_format(tmp_path: Path) -> None:
    f = tmp_path / "Set1Params.txt"
    f.write_text(AUTHOR_TEXT)
    ps = read_parameter_file(f)
    assert ps.name == "Set1Params"
    assert ps.source == str(f)
    assert ps.structure == {
        "split": SPLIT_SUPPLY_LINE,
        "compartments": 2,
        "radius_profile": "ramp",
    }
    assert isinstance(ps.structure["compartments"], int)
    assert ps.extras == {"DataFile": "15g42423", "dt": 2.5e-4, "th_dot_minCoulomb": 0.07}
    assert ps.values == {
        "ET_Res_ratio": 0.25,
        "ET_radius": 0.0125,
        "Kdrag": 1.0,
        "K2drag": 6.0,
        "Lmax": 0.425,
        "PBA_static": 112_000.0,
        "PHalt_dyn": 110_000.0,
        "Patm": 101_320.0,
        "Psource": 117_500.0,
        "Rsource": 1.3e8,
        "threshold_taper": 1500.0,
        "Vhousing": 1.26e-3,
    }
    opts = ps.options("evtmod")
    assert (opts.compartments, opts.split, opts.radius_profile) == (2, SPLIT_SUPPLY_LINE, "ramp")


def test_author_text_housing_split_and_one_compartment(tmp_path: Path) -> None:
    f = tmp_path / "one.txt"
    f.write_text("COMP1 : housing\nCompartments : 1\nKdrag : 2\n")
    ps = read_parameter_file(f)
    assert ps.structure == {"split": SPLIT_HOUSING, "compartments": 1}
    assert ps.values == {"Kdrag": 2.0}


def test_unknown_author_key_names_file_and_key(tmp_path: Path) -> None:
    f = tmp_path / "bad.txt"
    f.write_text(AUTHOR_TEXT + "Kdarg : 3.0\n")
    with pytest.raises(EtidError) as exc:
        read_parameter_file(f)
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(f) in msg
    assert "'Kdarg'" in msg


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("Kdrag 3.0", "line 1: expected 'name : value'"),
        ("Kdrag :", "line 1: expected 'name : value'"),
        ("Kdrag : fast", "'Kdrag'"),
        ("Kdrag : nan", "finite"),
        ("Compartments : 3", "Compartments"),
        ("COMP1 : reel", "COMP1"),
        ("ET_RofL_mode : zigzag", "zigzag"),
    ],
)
def test_bad_author_lines_are_one_line_errors(tmp_path: Path, line: str, expected: str) -> None:
    f = tmp_path / "bad.txt"
    f.write_text(line + "\n")
    with pytest.raises(EtidError, match=expected) as exc:
        read_parameter_file(f)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("digest", ["00123456", "12e45678"])
def test_data_file_hash_stays_a_string(tmp_path: Path, digest: str) -> None:
    f = tmp_path / "hash.txt"
    f.write_text(f"DataFile : {digest}\nKdrag : 1.0\n")
    assert read_parameter_file(f).extras["DataFile"] == digest


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(EtidError, match=r"absent\.toml: not found"):
        read_parameter_file(tmp_path / "absent.toml")


# ---- etid's own formats ----------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".toml", ".json"])
@pytest.mark.parametrize("name", BUILTIN)
def test_round_trip(tmp_path: Path, name: str, suffix: str) -> None:
    ps = parameter_set(name)
    path = ps.write(tmp_path / f"copy{suffix}")
    back = read_parameter_file(path)
    assert back.values == ps.values
    assert back.structure == ps.structure
    assert back.name == ps.name and back.source == ps.source
    assert list(tmp_path.iterdir()) == [path]  # no temp files left behind


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_round_trip_keeps_extras(tmp_path: Path, suffix: str) -> None:
    src = tmp_path / "Set1Params.txt"
    src.write_text(AUTHOR_TEXT)
    ps = read_parameter_file(src)
    back = read_parameter_file(ps.write(tmp_path / f"copy{suffix}"))
    assert back.values == ps.values
    assert back.structure == ps.structure
    assert back.extras == ps.extras


def test_write_needs_a_known_suffix(tmp_path: Path) -> None:
    with pytest.raises(EtidError, match=r"expected a \.toml or \.json"):
        parameter_set("demo").write(tmp_path / "demo.yaml")


def test_etid_json_with_bad_parameter(tmp_path: Path) -> None:
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"name": "x", "parameters": {"Kdrag": "fast"}}))
    with pytest.raises(EtidError, match="'Kdrag'"):
        read_parameter_file(f)
    f.write_text(json.dumps({"name": "x", "parameters": {"Kdrag": 1.0}, "model": {"bad": 1}}))
    with pytest.raises(EtidError, match="unknown model option 'bad'"):
        read_parameter_file(f)
    f.write_text("{not json")
    with pytest.raises(EtidError, match="not valid JSON"):
        read_parameter_file(f)


# ---- the lab's data folder ---------------------------------------------------------------------
REFERENCE_NAMES = (
    [f"2comp/set{n}" for n in (*range(9), 10, 11, 12, 13, 14, 15)]
    + [f"1comp/set{n}" for n in (*range(9), 10, 11, 12, 13, 14, 15)]
    + [f"jul23/set{n}" for n in range(20, 26)]
)


@pytest.mark.data
def test_every_reference_file_is_covered(data_layout) -> None:
    from etid.data.layout import REFERENCE_FOLDERS

    on_disk = {
        f"{group}/{p.stem.removesuffix('Params').lower()}"
        for group in REFERENCE_FOLDERS
        for p in data_layout.path(f"reference-fits/{group}/x").parent.glob("Set*Params.txt")
    }
    assert on_disk == set(REFERENCE_NAMES)


@pytest.mark.data
@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_hand_tuned_sets_load(data_dir: Path, name: str) -> None:
    ps = parameter_set(name, data_dir)
    assert ps.name == name
    assert "hand-tuned" in ps.source
    assert ps.structure["compartments"] in (1, 2)
    # COMP1 is absent from some files: the evtmod preset's supply-line split applies
    assert ps.structure.get("split", SPLIT_SUPPLY_LINE) == SPLIT_SUPPLY_LINE
    assert ps.options("evtmod").split == SPLIT_SUPPLY_LINE
    assert isinstance(ps.extras["DataFile"], str) and len(ps.extras["DataFile"]) == 8
    for n in ("Psource", "Rsource", "PBA_static", "PHalt_dyn", "Kdrag", "Lmax"):
        assert n in ps
    # "evtmod:" prefix and capitals are accepted too
    assert parameter_set("evtmod:" + name.replace("set", "Set"), data_dir).values == ps.values


@pytest.mark.data
def test_pinned_hand_tuned_values(data_dir: Path) -> None:
    s8 = parameter_set("2comp/set8", data_dir)
    assert s8["K2drag"] == -8.0
    assert s8["Kdrag"] == 8.0
    assert s8["Lmax"] == 0.54
    assert s8["Psource"] == 117_000.0 and s8["Rsource"] == 9.0e7
    assert s8.extras["DataFile"] == "52f8bea7"
    s1 = parameter_set("2comp/set1", data_dir)
    assert s1.structure["radius_profile"] == "ramp"
    assert s1.extras["DataFile"] == "15g42423"  # not hexadecimal, kept as text
    assert parameter_set("1comp/set3", data_dir).structure["compartments"] == 1
    assert parameter_set("jul23/set20", data_dir)["Kdrag"] == 50.0


@pytest.mark.data
def test_missing_hand_tuned_set(data_dir: Path) -> None:
    with pytest.raises(EtidError, match="hand-tuned set '2comp/set9' not found"):
        parameter_set("2comp/set9", data_dir)


@pytest.mark.data
def test_golden_parameter_files_load(reference_dir: Path) -> None:
    files = sorted(reference_dir.glob("*.params.json"))
    assert len(files) == 30
    for f in files:
        ps = read_parameter_file(f)
        group, num = f.name.removesuffix(".params.json").split("_set")
        assert ps.structure["compartments"] == (2 if group == "2comp" else 1)
        # the golden run used the hand-tuned file's values
        hand = parameter_set(f"{group}/set{num}", reference_dir.parent / "evtmod")
        assert ps.values == pytest.approx(hand.values, rel=1e-12), f.name
        assert ps.options("evtmod") == hand.options("evtmod"), f.name
