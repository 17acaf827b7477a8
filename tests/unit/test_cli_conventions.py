"""The command line follows the conventions (etid.cli_common): results on stdout and nothing
else there, progress and logs on stderr (``--quiet``), ``--json`` on every command that
reports something, help with defaults and examples for every subcommand and option, tables
that fit 120 columns with 4 significant figures, a parameter file written from the command
line, the numba compile said, the environment switches documented, and ``.gitignore``
covering what the README's commands write."""

from __future__ import annotations

import argparse
import json
import logging
import re
import shutil
import subprocess
import types
from pathlib import Path

import pytest

from etid import cli_common
from etid.cli import EPILOG, build_parser, main
from etid.constants import ENV_FAST
from etid.fitting.result import FitResult
from etid.model import exact
from etid.parameter_sets import read_parameter_file
from etid.paths import PROJECT_ROOT

FITS = PROJECT_ROOT / "fits"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


# ---- help ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(subcommands()))
def test_every_subcommand_and_option_has_help_and_an_example(name: str) -> None:
    parser = subcommands()[name]
    assert parser.description and parser.epilog and parser.epilog.startswith("examples:")
    assert f"etid {name}" in parser.epilog
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
            continue
        assert action.help and action.help.strip(), (name, action.dest)
    text = parser.format_help()
    if name == "fit":
        assert "(default: 8.0)" in text and "(default: evtmod)" in text


def test_the_main_help_documents_exit_codes_and_environment() -> None:
    for words in ("0 ok", "1 a batch item failed", "2 bad input", "130", "ETID_FAST", "--debug"):
        assert words in EPILOG
    assert "ETID_DEBUG" not in EPILOG  # replaced by --debug


# ---- stdout and stderr ------------------------------------------------------------------------
def test_results_on_stdout_logs_on_stderr_quiet_silences_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_csv = tmp_path / "traj.csv"
    argv = ("simulate", "--params", "demo", "--t-end", "0.5", "--out", str(out_csv))
    code, out, err = run(capsys, *argv)
    assert code == 0 and out == "" and err.startswith(f"etid: wrote {out_csv}")
    code, out, err = run(capsys, *argv, "--quiet")
    assert code == 0 and out == "" and err == ""
    code, out, err = run(capsys, "-q", *argv)
    assert code == 0 and out == "" and err == ""


@pytest.mark.parametrize(
    "argv",
    [
        ("trials", "--json"),
        ("params", "--json"),
        ("params", "--set", "demo", "--json"),
        ("simulate", "--params", "demo", "--t-end", "0.3", "--json"),
        ("report", "fits", "--json"),
        ("report", "params", "--json"),
    ],
)
def test_json_is_the_only_thing_on_stdout(
    capsys: pytest.CaptureFixture[str], argv: tuple[str, ...]
) -> None:
    if argv[0] == "report" and not FITS.is_dir():
        pytest.skip("no fits/ in the checkout")
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    doc = json.loads(out)
    assert doc


def test_check_json_lists_each_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("[known]\nVhousing = 1.2e-3\n")
    ps = tmp_path / "set.toml"
    ps.write_text("[parameters]\nPsource = 1.3e5\n")
    code, out, _ = run(capsys, "check", str(rig), str(ps), "--json")
    assert code == 0
    doc = json.loads(out)
    assert [d["kind"] for d in doc] == ["rig", "parameter set"]
    assert doc[0]["known"] == {"Vhousing": 1.2e-3} and doc[1]["parameters"] == {"Psource": 1.3e5}


# ---- tables --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv", [("trials",), ("params",), ("report", "fits"), ("report", "compartments")]
)
def test_tables_fit_120_columns(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, argv: tuple[str, ...]
) -> None:
    if argv[0] == "report" and not (FITS / "one").is_dir():
        pytest.skip("no fits/ in the checkout")
    if argv[-1] == "compartments":
        from etid import paths
        from etid.errors import DataNotFoundError

        try:
            paths.data_dir()  # the table re-scores fits on their recordings
        except DataNotFoundError as exc:
            pytest.skip(f"lab data not available: {exc}")
    monkeypatch.delenv("COLUMNS", raising=False)
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    widest = max(len(line) for line in out.splitlines())
    assert widest <= 120, (argv, widest)
    monkeypatch.setenv("COLUMNS", "80")
    code, out, _ = run(capsys, *argv)
    if argv == ("trials",):
        assert max(len(line) for line in out.splitlines()[:16]) <= 80


def test_reports_show_four_significant_figures(capsys: pytest.CaptureFixture[str]) -> None:
    if not (FITS / "tube1_t2.json").is_file():
        pytest.skip("no fits/ in the checkout")
    _, out, _ = run(capsys, "report", "fits")
    row = next(line.split() for line in out.splitlines() if line.startswith("tube1_t2 "))
    rmse = FitResult.load(FITS / "tube1_t2.json").rmse["exact"]
    expected = (rmse.pressure_kPa, rmse.flow_Lmin, rmse.length_mm)  # P kPa, flow L/min, L mm
    assert row[1:4] == [f"{v:.4g}" for v in expected]
    assert all(len(c.replace(".", "").lstrip("0")) <= 4 for c in row[1:4])
    assert cli_common.sig(123456.0) == "1.235e+05" and cli_common.sig(0.000123456) == "0.0001235"


def test_format_table_shrinks_and_drops_to_fit() -> None:
    rows = [{"name": "x" * 10, "value": 1.23456789, "note": "long words " * 20}]
    text = cli_common.format_table(rows, width=60, shrink=["note"])
    assert max(len(line) for line in text.splitlines()) <= 60 and "…" in text
    assert "1.235" in text
    text = cli_common.format_table(rows, width=20, optional=["note"])
    assert "note" not in text


# ---- writing a parameter file -------------------------------------------------------------------
def test_params_writes_a_parameter_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "my.toml"
    code, _, err = run(
        capsys, "params", "--set", "demo", "--param", "Psource=130000", "--out", str(out)
    )
    assert code == 0 and f"wrote {out}" in err
    ps = read_parameter_file(out)
    assert ps["Psource"] == 130000.0 and ps.structure
    code, _, err = run(capsys, "params", "--set", "demo", "--param", "Psource=1e300")
    assert code == 2 and "outside its domain" in err


# ---- plot --fit -------------------------------------------------------------------------------
def test_plot_fit_needs_its_data(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    if not (FITS / "tube1_t2.json").is_file():
        pytest.skip("no fits/ in the checkout")
    monkeypatch.setenv("ETID_DATA_DIR", str(tmp_path / "none"))
    code, _, err = run(capsys, "plot", "--fit", str(FITS / "tube1_t2.json"))
    assert code == 2 and "recording of trial tube1_t2 is needed" in err
    code, _, err = run(capsys, "plot", "--fit", str(FITS / "tube1_t2.json"), "--out", "x.svg")
    assert code == 2


# ---- numba, environment, verbosity ---------------------------------------------------------------
class _Index:
    def __init__(self, entries: dict) -> None:
        self.entries = entries

    def _load_index(self) -> dict:
        return self.entries


class _Cache:
    def __init__(self, entries: dict) -> None:
        self._cache_file = _Index(entries)
        self._cache_path = "/tmp/numba-cache"


class _Kernel:
    def __init__(self, name: str, entries: dict) -> None:
        self.__name__ = name
        self.py_func = types.SimpleNamespace(__qualname__=name)
        self.signatures: list = []
        self._cache = _Cache(entries)


def test_a_cold_numba_cache_is_announced(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="etid"):
        exact._announce_compile(_Kernel("_cold_kernel", {}))
        exact._announce_compile(_Kernel("_warm_kernel", {"sig": "entry"}))
        exact._announce_compile(_Kernel("_cold_kernel", {}))  # said once
        exact._announce_compile(_Kernel(f"_run{exact._FOR}0123abcd", {}))
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 2
    assert "compiling the exact simulator's cold_kernel kernel with numba" in messages[0]
    assert "/tmp/numba-cache" in messages[0]
    assert "run kernel for these model options (0123abcd) with numba" in messages[1]


def test_fast_environment_and_verbosity(monkeypatch: pytest.MonkeyPatch) -> None:
    from etid.cli import _fit_options

    parser = build_parser()
    args = parser.parse_args(["fit", "--trial", "demo"])
    assert not _fit_options(args).is_quick and _fit_options(args).ipopt_print_level == 0
    monkeypatch.setenv(ENV_FAST, "1")
    assert _fit_options(args).is_quick
    monkeypatch.setenv(ENV_FAST, "0")
    assert not _fit_options(args).is_quick
    args = parser.parse_args(["fit", "--trial", "demo", "-vv"])
    assert _fit_options(args).ipopt_print_level == 5


# ---- .gitignore covers what the README's commands write ------------------------------------------
README_OUTPUTS = [
    "my-fits/tube1_t2.json",
    "my-fits/tube1_t2.png",
    "traj.csv",
    "sensors.csv",
    "my.toml",
    "etid_tube1_t4.png",
    "etid_tube1_t4.svg",
    "etid_tube2_t1.png",
    "fits/wide/tube1_t2.json",
    "fits/fast/tube1_t2.json",
]


def test_gitignore_covers_the_readme_outputs() -> None:
    readme = (PROJECT_ROOT / "README.md").read_text(encoding="utf-8")
    for path in ("my-fits", "traj.csv", "sensors.csv", "my.toml", "--bounds wide", "--plot"):
        assert path in readme, path
    git = shutil.which("git")
    if git is None or not (PROJECT_ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    res = subprocess.run(
        [git, "check-ignore", "--no-index", *README_OUTPUTS],
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    ignored = set(res.stdout.split())
    assert ignored == set(README_OUTPUTS), set(README_OUTPUTS) - ignored
    res = subprocess.run(
        [git, "check-ignore", "--no-index", "fits/one/tube1_t2.json", "fits/tube1_t2.json"],
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert res.stdout.strip() == ""  # the committed fits stay tracked


def test_no_stray_env_vars_in_the_code() -> None:
    """ETID_DEBUG is gone (--debug), ETID_IPOPT_PRINT too (-vv); the rest are documented."""
    src = PROJECT_ROOT / "src" / "etid"
    names = set()
    for path in src.rglob("*.py"):
        names |= set(re.findall(r"\bETID_[A-Z_]+\b", path.read_text(encoding="utf-8")))
    assert "ETID_DEBUG" not in names and "ETID_IPOPT_PRINT" not in names
    readme = (PROJECT_ROOT / "README.md").read_text(encoding="utf-8")
    for name in names:
        assert name in readme and name in EPILOG, name
