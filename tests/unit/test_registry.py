"""The parameter registry (etid.params): completeness of every entry, Table 1's bounds of the
free parameters pinned exactly, the author's keys, and value checking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from etid.constants import ROLE_FREE, ROLE_KNOWN, ROLE_NUISANCE, ROLES
from etid.errors import EtidError
from etid.model.registry import (
    FREE_NAMES,
    MODEL_INDEX,
    MODEL_NAMES,
    NUISANCE_NAMES,
    REGISTRY,
    check_value,
)

# Seed Table 1, free parameters, converted to SI (kPa → Pa; "(8–14)×10⁷" Pa·s/m³). Lmax is
# listed there as Known (0.5–0.8 m) but the author fitted it, so etid frees it.
TABLE_1_BOUNDS = {
    "ET_Res_ratio": (0.3, 0.6),
    "K2drag": (0.16, 4.0),
    "Kdrag": (0.15, 6.0),
    "PBA_static": (107_000.0, 118_500.0),
    "PHalt_dyn": (61_000.0, 116_000.0),
    "Psource": (118_000.0, 145_000.0),
    "Rsource": (8.0e7, 1.4e8),
    "threshold_taper": (640.0, 3800.0),
    "Lmax": (0.5, 0.8),
}

AUTHOR_KEYS = {
    "Psource_SIu": "Psource",
    "Rsource_SIu": "Rsource",
    "Vhousing_m3": "Vhousing",
    "Patmosphere": "Patm",
    "Threshold Taper": "threshold_taper",
}


@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_parameter_is_documented(name: str) -> None:
    p = REGISTRY[name]
    assert p.name == name
    assert p.unit.strip(), f"{name}: no unit"
    assert p.role in ROLES
    assert p.description.strip(), f"{name}: no description"
    assert p.source.strip(), f"{name}: no source"
    assert p.symbol.strip(), f"{name}: no symbol"
    assert math.isfinite(p.default)
    assert p.scale in ("linear", "log")
    if p.scale == "log":
        assert p.bounds_for()[0] > 0.0, f"{name}: log scale needs positive bounds"


@pytest.mark.parametrize("name", list(REGISTRY))
def test_bounds_are_ordered_and_hold_the_default(name: str) -> None:
    p = REGISTRY[name]
    for b in (p.bounds, p.wide_bounds):
        if b is not None:
            assert b[0] < b[1]
    if p.role in (ROLE_FREE, ROLE_NUISANCE):
        assert p.bounds is not None, f"{name}: a free or nuisance parameter needs bounds"
        lo, hi = p.bounds
        assert lo <= p.default <= hi
    if p.bounds is not None and p.wide_bounds is not None:
        # the wide range contains Table 1's
        assert p.wide_bounds[0] <= p.bounds[0] and p.bounds[1] <= p.wide_bounds[1]


@pytest.mark.parametrize(("name", "bounds"), list(TABLE_1_BOUNDS.items()))
def test_free_parameters_carry_table_1_bounds_exactly(
    name: str, bounds: tuple[float, float]
) -> None:
    p = REGISTRY[name]
    assert p.role == ROLE_FREE
    assert p.bounds == bounds  # exact, not approximate
    assert p.bounds_for("table") == bounds


def test_free_set_is_table_1_plus_the_brake_torque() -> None:
    # Tau_coulomb is Known in Table 1 but was never recorded per brake setting: freed with a
    # prior range rather than a Table 1 range.
    assert set(FREE_NAMES) == set(TABLE_1_BOUNDS) | {"Tau_coulomb"}
    assert REGISTRY["Tau_coulomb"].bounds == (0.5e-3, 20e-3)


def test_roles_partition_the_registry() -> None:
    names = {r: REGISTRY.names(r) for r in ROLES}
    assert sum(len(v) for v in names.values()) == len(REGISTRY)
    assert tuple(names[ROLE_FREE]) == FREE_NAMES
    assert tuple(names[ROLE_NUISANCE]) == NUISANCE_NAMES
    assert "Patm" in names[ROLE_KNOWN] and "RT" in names[ROLE_KNOWN]


def test_model_vector_order() -> None:
    assert list(MODEL_NAMES) == REGISTRY.model_names
    assert [MODEL_INDEX[n] for n in MODEL_NAMES] == list(range(len(MODEL_NAMES)))
    assert not set(NUISANCE_NAMES) & set(MODEL_NAMES)  # the simulators never see the sensors


@pytest.mark.parametrize(("author", "name"), list(AUTHOR_KEYS.items()))
def test_author_keys_map_to_etid_names(author: str, name: str) -> None:
    assert REGISTRY.canonical(author) == name
    assert REGISTRY.canonical(name) == name
    assert REGISTRY[name].author_key == author


def test_unknown_key_has_no_canonical_name() -> None:
    assert REGISTRY.canonical("Psource_kPa") is None
    assert REGISTRY.canonical("threshold taper") is None  # the author's spelling, exactly


def test_unknown_parameter_is_a_one_line_error() -> None:
    with pytest.raises(EtidError, match="unknown parameter 'Kdrga'") as exc:
        REGISTRY["Kdrga"]
    assert "\n" not in str(exc.value)


def test_table_has_one_row_per_parameter() -> None:
    df = REGISTRY.table()
    assert list(df["name"]) == list(REGISTRY)
    row = df.set_index("name").loc["Psource"]
    assert (row["lower"], row["upper"]) == TABLE_1_BOUNDS["Psource"]
    assert row["author_key"] == "Psource_SIu"


@pytest.mark.parametrize("value", [1, 2.5, "3.5e-3", np.float32(0.25), np.int64(7)])
def test_check_value_accepts_numbers(value: object) -> None:
    assert check_value("Kdrag", value) == float(value)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (float("nan"), "finite"),
        (float("inf"), "finite"),
        (-np.inf, "finite"),
        ("nan", "finite"),
        ("eight", "expected a number"),
        ("", "expected a number"),
        (None, "expected a number"),
        ([1.0], "expected a number"),
    ],
)
def test_check_value_rejects_non_finite_and_text(value: object, expected: str) -> None:
    with pytest.raises(EtidError, match=expected) as exc:
        check_value("Kdrag", value, where="set.txt: ")
    msg = str(exc.value)
    assert "\n" not in msg
    assert "'Kdrag'" in msg
    assert msg.startswith("set.txt: ")


def test_check_value_unknown_name() -> None:
    with pytest.raises(EtidError, match="unknown parameter 'nope'"):
        check_value("nope", 1.0)
