"""Physical domains of the parameters (etid.model.registry): every reader refuses a value
outside a parameter's domain in one line naming the file and the parameter, booleans are never
numbers, and any value inside a domain simulates without NaN."""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from etid.data import load_rig
from etid.errors import EtidError
from etid.fitting.options import DEFAULT_FREE, FitOptions
from etid.fitting.result import FitResult, _content_sha256
from etid.model.registry import REGISTRY, Domain, check_value
from etid.parameter_sets import ParameterSet, parameter_set, read_parameter_file
from etid.paths import PROJECT_ROOT
from etid.simulate import simulate

NAMES = list(REGISTRY)
MODEL = [n for n in NAMES if REGISTRY[n].in_model]
NUISANCE = [n for n in NAMES if not REGISTRY[n].in_model]
SAVED_FIT = PROJECT_ROOT / "fits" / "tube1_t2.json"

CHEAP = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FILES = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@contextmanager
def folder() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


def outside(name: str) -> st.SearchStrategy[object]:
    """Values a parameter cannot take: below or above its domain (an open end itself),
    NaN, ±inf and the booleans."""
    d = REGISTRY[name].domain
    parts: list[st.SearchStrategy[object]] = [
        st.sampled_from([math.nan, math.inf, -math.inf, True, False])
    ]
    finite = {"allow_nan": False, "allow_infinity": False}
    if math.isfinite(d.lower):
        parts.append(st.floats(max_value=d.lower, exclude_max=not d.lower_open, **finite))
    if math.isfinite(d.upper):
        parts.append(st.floats(min_value=d.upper, exclude_min=not d.upper_open, **finite))
    return st.one_of(*parts)


def inside(name: str) -> st.SearchStrategy[float]:
    """Values inside a domain: uniform (hypothesis' floats, ends included when closed) and
    log-uniform across the decades of a positive domain."""
    d = REGISTRY[name].domain
    lin = st.floats(
        d.lower, d.upper, exclude_min=d.lower_open, exclude_max=d.upper_open, allow_nan=False
    )
    if d.lower >= 0 and d.upper > 0:
        lo = max(d.lower, d.upper * 1e-12)
        log = st.floats(0.0, 1.0).map(lambda u: float(lo * (d.upper / lo) ** u))
        log = log.filter(lambda v: v in d)
        return st.one_of(lin, log)
    return lin


def refused(exc: pytest.ExceptionInfo[EtidError], *parts: str) -> None:
    message = str(exc.value)
    assert "\n" not in message
    for part in parts:
        assert part in message, (part, message)


def domain_words(name: str) -> str:
    p = REGISTRY[name]
    return p.domain.describe(name, p.unit)


# ---- the registry's domains ------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_defaults_and_bounds_lie_inside_the_domain(name: str) -> None:
    p = REGISTRY[name]
    assert p.domain != Domain(), f"{name}: no physical domain"
    assert p.default in p.domain
    for b in (p.bounds, p.wide_bounds):
        if b is not None:
            assert b[0] in p.domain and b[1] in p.domain, (name, b, domain_words(name))


@pytest.mark.parametrize("name", ["baseline", "modified", "demo"])
def test_builtin_sets_lie_inside_the_domains(name: str) -> None:
    ps = parameter_set(name)
    for n, v in ps.values.items():
        assert v in REGISTRY[n].domain, (name, n, v)


def test_the_issue_cases_are_refused() -> None:
    for name, value in [
        ("Rsource", 0.0),
        ("Rsource", -1.0e8),
        ("Vhousing", 0.0),
        ("rReel", 0.0),
        ("J", 0.0),
        ("ET_radius", -0.01),
        ("Lmax", 0.0),
        ("Kdrag", -1.0),
        ("Patm", 0.0),
        ("RT", -2456.0),
        ("Psource", 1e300),
        ("ET_Res_ratio", 1.0),
        ("flow_gain", 0.0),
    ]:
        with pytest.raises(EtidError) as exc:
            check_value(name, value, where="my.toml: ")
        refused(exc, "my.toml: ", repr(name), domain_words(name))


def test_drag_may_not_turn_negative_before_the_end_stop() -> None:
    ParameterSet({"Kdrag": 8.0, "K2drag": -8.0, "Lmax": 0.54})  # the author's 2comp/set8
    with pytest.raises(EtidError) as exc:
        ParameterSet({"Kdrag": 1.0, "K2drag": -8.0, "Lmax": 0.54})
    refused(exc, "Kdrag + K2drag·Lmax", "≥ 0")


# ---- every reader refuses what lies outside --------------------------------------------------
@CHEAP
@given(data=st.data())
def test_parameter_set_construction_refuses_outside(data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(NAMES))
    value = data.draw(outside(name))
    with pytest.raises(EtidError) as exc:
        ParameterSet({name: value}, name="mine")
    refused(exc, "'mine'", repr(name))


@FILES
@given(data=st.data())
def test_parameter_files_refuse_outside(data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(NAMES))
    value = data.draw(outside(name))
    key = REGISTRY[name].author_key or name
    with folder() as d:
        files = {
            d / "set.toml": tomli_w.dumps({"parameters": {name: value}}),
            d / "set.json": json.dumps({"parameters": {name: value}}),
            d / "author.json": json.dumps({key: value}),
            d / "author.txt": f"{key} : {value!r}\n",
        }
        for path, text in files.items():
            path.write_text(text)
            with pytest.raises(EtidError) as exc:
                read_parameter_file(path)
            refused(exc, str(path), repr(name))


@FILES
@given(data=st.data())
def test_rig_files_refuse_outside(data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(MODEL))
    value = data.draw(outside(name))
    with folder() as d:
        for path, text in {
            d / "rig.toml": tomli_w.dumps({"known": {name: value}}),
            d / "rig.json": json.dumps({"known": {name: value}}),
            d / "flat.json": json.dumps({name: value}),
        }.items():
            path.write_text(text)
            with pytest.raises(EtidError) as exc:
                load_rig(path)
            refused(exc, path.name, name)


@pytest.fixture(scope="module")
def saved_fit() -> dict:
    if not SAVED_FIT.is_file():
        pytest.skip(f"{SAVED_FIT} not in the checkout")
    return json.loads(SAVED_FIT.read_text())


@CHEAP
@given(data=st.data())
def test_saved_fits_refuse_outside(data: st.DataObject, saved_fit: dict) -> None:
    """A value outside its domain in a saved fit whose checksum was recomputed (so that only
    the domain can refuse it)."""
    name = data.draw(st.sampled_from(NAMES))
    value = data.draw(outside(name))
    d = json.loads(json.dumps(saved_fit))
    d["parameters" if name in MODEL else "nuisance"][name] = value
    d["content_sha256"] = _content_sha256(d)
    with pytest.raises(EtidError) as exc:
        FitResult.from_dict(d, "fits/x.json")
    refused(exc, "fits/x.json", name)


@CHEAP
@given(data=st.data())
def test_fixed_fit_values_refuse_outside(data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(MODEL))
    value = data.draw(outside(name))
    free = tuple(n for n in DEFAULT_FREE if n != name)
    with pytest.raises(EtidError) as exc:
        FitOptions(free=free, fixed=((name, value),))
    refused(exc, repr(name))


@CHEAP
@given(data=st.data())
def test_command_line_values_refuse_outside(data: st.DataObject) -> None:
    """``--param NAME=VALUE`` (the command line's reader) over a parameter set."""
    import argparse

    from etid.cli import _with_overrides
    from etid.cli_common import name_value

    name = data.draw(st.sampled_from(NAMES))
    value = data.draw(outside(name).filter(lambda v: not isinstance(v, bool)))
    args = argparse.Namespace(param=[name_value(f"{name}={value!r}")])
    with pytest.raises(EtidError) as exc:
        _with_overrides(ParameterSet({}), args)
    refused(exc, "--param", repr(name))


# ---- booleans are never numbers --------------------------------------------------------------
def test_booleans_are_refused_by_every_reader(tmp_path: Path) -> None:
    cases = {
        "p.toml": "[parameters]\nPsource = true\n",
        "m.toml": "[parameters]\nPsource = 130000.0\n[model]\ncompartments = true\n",
        "p.json": '{"parameters": {"Psource": true}}',
        "a.json": '{"Psource_SIu": true}',
        "c.json": '{"Psource_SIu": 130000, "Compartments": true}',
    }
    for fname, text in cases.items():
        path = tmp_path / fname
        path.write_text(text)
        with pytest.raises(EtidError) as exc:
            read_parameter_file(path)
        refused(exc, str(path), "ompartments" if fname[0] in "mc" else "'Psource'", "True")
    rig = tmp_path / "rig.toml"
    rig.write_text("[known]\nVhousing = true\n")
    with pytest.raises(EtidError) as exc:
        load_rig(rig)
    refused(exc, "rig.toml", "known.Vhousing")


def test_model_must_be_a_table(tmp_path: Path) -> None:
    path = tmp_path / "two.json"
    path.write_text('{"parameters": {"Psource": 130000}, "model": "two"}')
    with pytest.raises(EtidError) as exc:
        read_parameter_file(path)
    refused(exc, str(path), "model = 'two'", "compartments = 2")


# ---- rig files: names are checked ------------------------------------------------------------
def test_a_misspelt_rig_key_is_refused_with_a_suggestion(tmp_path: Path) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("[known]\nET_radus = 0.0125\n")
    with pytest.raises(EtidError) as exc:
        load_rig(rig)
    refused(exc, "rig.toml", "known.ET_radus", "did you mean 'ET_radius'?")
    rig.write_text("[known]\nflow_gain = 0.1\n")
    with pytest.raises(EtidError) as exc:
        load_rig(rig)
    refused(exc, "known.flow_gain", "sensor parameter")


# ---- inside a domain: the simulator stays finite ---------------------------------------------
OPTIONS = {
    "evtmod two": {"preset": "evtmod"},
    "evtmod one": {"preset": "evtmod", "compartments": 1},
    "seed one": {"preset": "seed"},
}


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_value_inside_its_domain_simulates_without_nan(data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(MODEL))
    value = data.draw(inside(name))
    kind = data.draw(st.sampled_from(list(OPTIONS)))
    values = {name: value}
    if name == "K2drag" and value < 0:  # keep the drag coefficient ≥ 0 up to the end stop
        values["Kdrag"] = max(REGISTRY["Kdrag"].default, -value * REGISTRY["Lmax"].default)
        if values["Kdrag"] not in REGISTRY["Kdrag"].domain:
            values["Lmax"] = REGISTRY["Lmax"].domain.lower
            values["Kdrag"] = -value * values["Lmax"]
    ps = ParameterSet(values)
    opts = dict(OPTIONS[kind])
    preset_name = opts.pop("preset")
    traj = simulate(ps, t_end=0.3, options=ps.options(preset_name, **opts), record_every=1)
    rows = traj.to_numpy(dtype=float)
    assert np.isfinite(rows).all(), (name, value, kind)
