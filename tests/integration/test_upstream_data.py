"""The lab's data in the upstream repositories' own layout, and ``etid data fetch``.

A fake clone of evtMod (with evtParams in its submodule folder) is built in a temporary folder
from ``../shared/data``: every upstream file of ``upstream-layout.txt`` whose git blob sha1 is
that of a file of ``../shared/data/evtmod`` is linked under its upstream name, duplicates
included (``FixedVol/`` and ``flowFixedVol/`` copies, ``TwoCompBACKUP/``, ``burstyPs/``), as a
clone has them. Every trial and parameter set must load through it to the same content as
through etid's layout. The fetch runs against a local HTTP server serving that tree as
raw.githubusercontent.com does (``<owner>/<name>/<commit>/<path>``); nothing here uses the
network.
"""

from __future__ import annotations

import functools
import http.server
import logging
import shutil
import threading
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from etid import cli, paths
from etid.data import layout as layout_mod
from etid.data.fetch import fetch_data
from etid.data.layout import LAYOUT_ETID, LAYOUT_UPSTREAM, layout_of
from etid.data.manifest import load_manifest
from etid.data.upstream import git_blob_sha1, load_registry, sha256_of
from etid.errors import DataNotFoundError, EtidError
from etid.parameter_sets import parameter_set
from etid.trials import load_trial

pytestmark = pytest.mark.data

REFERENCE_NAMES = (
    [f"2comp/set{n}" for n in (*range(9), *range(10, 16))]
    + [f"1comp/set{n}" for n in (*range(9), *range(10, 16))]
    + [f"jul23/set{n}" for n in range(20, 26)]
)


def read_listing(path: Path) -> dict[str, tuple[int, str]]:
    """Tree path (evtMod's, evtParams' under ``evtParams/``) → (bytes, git blob sha1)."""
    out, section = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
        elif line and not line.startswith("#") and section:
            rel, size, sha1 = line.split("\t")
            out[rel if section == "evtMod" else f"evtParams/{rel}"] = (int(size), sha1)
    return out


def _listing_path(data_dir: Path) -> Path:
    return data_dir.parent / "upstream-layout.txt"


@pytest.fixture(scope="module")
def listing(data_dir: Path) -> dict[str, tuple[int, str]]:
    if not _listing_path(data_dir).is_file():
        pytest.skip(f"upstream-layout.txt not found beside {data_dir}")
    return read_listing(_listing_path(data_dir))


@pytest.fixture(scope="module")
def etid_dir(data_dir: Path) -> Path:
    """The data folder, when it is in etid's layout (../shared/data/evtmod)."""
    if layout_of(data_dir).kind != LAYOUT_ETID:
        pytest.skip(f"{data_dir} is not in etid's layout (nothing to compare the clone with)")
    return data_dir


@pytest.fixture(scope="module")
def clone(data_dir: Path, tmp_path_factory) -> Path:
    """A clone of evtMod with evtParams inside: the data folder itself when it is one (as
    `etid data fetch` writes), else a fake one linked to its files: every upstream file of
    upstream-layout.txt with the same content (duplicates included), or, without the
    listing, the pinned files of the registry."""
    if layout_of(data_dir).kind == LAYOUT_UPSTREAM:
        return data_dir
    local = {git_blob_sha1(p): p for p in data_dir.rglob("*") if p.is_file()}
    wanted = {f.tree_path: f.git_sha1 for f in load_registry().files}
    if _listing_path(data_dir).is_file():
        wanted |= {path: sha1 for path, (_, sha1) in read_listing(_listing_path(data_dir)).items()}
    root = tmp_path_factory.mktemp("upstream") / "evtMod"
    for tree_path, sha1 in wanted.items():
        if sha1 in local:
            target = root / tree_path
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(local[sha1])
    return root


# ---- the registry ------------------------------------------------------------------------------
def test_registry_matches_the_listing(listing) -> None:
    reg = load_registry()
    assert {r.commit[:7] for r in reg.repositories.values()} == {"0466091", "a30ec16"}
    for f in reg.files:
        if f.tree_path in listing:
            assert listing[f.tree_path] == (f.size_bytes, f.git_sha1), f.tree_path
        else:  # not in the listing; identical to evtMod's at the pinned commit
            assert f.tree_path == "tuningResults03-Jul.csv"


def test_registry_matches_the_local_files(data_dir: Path) -> None:
    reg = load_registry()
    local = {git_blob_sha1(p): p for p in data_dir.rglob("*") if p.is_file()}
    assert len(reg.files) == len(local)  # every local file, once
    for f in reg.files:
        mine = local[f.git_sha1]
        assert mine.stat().st_size == f.size_bytes
        assert sha256_of(mine) == f.sha256, f.tree_path
        assert reg.url(f).startswith(
            f"https://raw.githubusercontent.com/{reg.repositories[f.repo].slug}/"
            f"{reg.repositories[f.repo].commit}/"
        )


def test_manifest_upstream_paths_are_the_identical_copies(etid_dir: Path, listing) -> None:
    for info in load_manifest().values():
        for mine, theirs in ((info.file, info.upstream), (info.meta, info.upstream_meta)):
            if mine is None:
                continue
            assert theirs in listing, f"{info.id}: {theirs}"
            assert listing[theirs][1] == git_blob_sha1(etid_dir / mine), f"{info.id}: {theirs}"
    # of the duplicate copies upstream, the ones the author's own code reads
    assert load_manifest()["jul23_fill_lo"].upstream.startswith(
        "dataFlowTests23Jul/flowFixedVol/processed_data/"
    )
    assert load_manifest()["jul23_ev_t1"].upstream.startswith(
        "dataFlowTests23Jul/flowEversion/processed_data/"
    )


# ---- reading a clone as it is ------------------------------------------------------------------
def test_layouts_are_recognised(etid_dir: Path, clone: Path) -> None:
    assert layout_of(etid_dir).kind == LAYOUT_ETID
    lay = layout_of(clone)
    assert lay.kind == LAYOUT_UPSTREAM and lay.evtparams == clone / "evtParams"
    assert lay.path("reference-fits/2comp/Set1Params.txt") == (
        clone / "evtParams" / "2Comp" / "Set1Params.txt"
    )


def test_every_trial_loads_from_the_clone(data_dir: Path, clone: Path) -> None:
    for tid in load_manifest():
        mine, theirs = load_trial(tid, data_dir), load_trial(tid, clone)
        assert theirs.path.is_relative_to(clone), tid
        assert theirs.sha256 == mine.sha256, tid
        pd.testing.assert_frame_equal(theirs.data, mine.data)
        assert theirs.info == mine.info


@pytest.mark.parametrize("name", REFERENCE_NAMES)
def test_every_parameter_set_loads_from_the_clone(data_dir: Path, clone: Path, name: str) -> None:
    mine, theirs = parameter_set(name, data_dir), parameter_set(name, clone)
    assert theirs.values == mine.values and theirs.structure == mine.structure
    assert theirs.name == name


def test_cli_reads_the_clone(clone: Path, capsys) -> None:
    assert cli.main(["params", "--set", "jul23/set23", "--data-dir", str(clone)]) == 0
    assert "Set23Params.txt" in capsys.readouterr().out


def test_evtparams_cloned_beside_evtmod(clone: Path, tmp_path: Path) -> None:
    side = tmp_path / "evtMod"
    shutil.copytree(clone, side, symlinks=True, ignore=shutil.ignore_patterns("evtParams"))
    (side / "evtParams").mkdir()  # an uninitialised submodule: empty
    with pytest.raises(DataNotFoundError) as err:
        parameter_set("2comp/set8", side)
    msg = str(err.value)
    assert "\n" not in msg and "etid data fetch" in msg and "a30ec16" in msg
    shutil.copytree(clone / "evtParams", tmp_path / "evtParams", symlinks=True)
    assert layout_of(side).evtparams == tmp_path / "evtParams"
    assert parameter_set("2comp/set8", side).values == parameter_set("2comp/set8", clone).values
    # and a clone of evtParams alone gives the parameter sets
    assert layout_of(tmp_path / "evtParams").kind == LAYOUT_UPSTREAM
    assert "Psource" in parameter_set("1comp/set3", tmp_path / "evtParams")


def test_other_version_of_a_file_is_reported(clone: Path, tmp_path: Path, caplog) -> None:
    copy = tmp_path / "evtMod"
    shutil.copytree(clone, copy, symlinks=True)
    set1 = copy / "evtParams" / "2Comp" / "Set1Params.txt"
    text = set1.read_text()
    set1.unlink()
    # evtMod's submodule commit a1a867a has the constant radius profile here
    set1.write_text(text.replace("ET_RofL_mode        : ramp", "ET_RofL_mode        : constant"))
    with caplog.at_level(logging.WARNING, logger="etid"):
        ps = parameter_set("2comp/set1", copy)
    assert ps.structure["radius_profile"] == "constant"  # read as it is ...
    (record,) = caplog.records
    assert "a30ec16" in record.getMessage() and "Set1Params.txt" in record.getMessage()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="etid"):
        parameter_set("2comp/set1", clone)  # ... and the pinned version says nothing
    assert not caplog.records


def test_not_a_data_folder(tmp_path: Path) -> None:
    with pytest.raises(DataNotFoundError) as err:
        load_trial("tube1_t2", tmp_path)
    msg = str(err.value)
    assert "etid data fetch" in msg and "dataAndyMay24" in msg and "trial-2.csv" in msg
    assert cli.main(["params", "--set", "2comp/set1", "--data-dir", str(tmp_path)]) == 2


# ---- etid data fetch ---------------------------------------------------------------------------
class _Server:
    """raw.githubusercontent.com for the pinned commits, served from a folder on 127.0.0.1."""

    def __init__(self, root: Path) -> None:
        self.requests: list[str] = []
        log = self.requests

        class Handler(http.server.SimpleHTTPRequestHandler):
            def log_message(self, *args) -> None:
                log.append(self.path)

        self.httpd = http.server.ThreadingHTTPServer(
            ("127.0.0.1", 0), functools.partial(Handler, directory=str(root))
        )
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def __enter__(self) -> _Server:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join()


@pytest.fixture
def served(clone: Path, tmp_path: Path) -> Iterator[tuple[_Server, Path]]:
    """A local copy of both repositories at their pinned commits, and its server."""
    reg = load_registry()
    site = tmp_path / "site"
    for repo in reg.repositories.values():
        src = clone / repo.folder if repo.folder else clone
        skip = None if repo.folder else shutil.ignore_patterns("evtParams")  # its own repository
        shutil.copytree(src, site / repo.slug / repo.commit, ignore=skip)
    for f in reg.files:  # every pinned file is served
        repo = reg.repositories[f.repo]
        assert (site / repo.slug / repo.commit / f.path).is_file()
    with _Server(site) as server:
        yield server, site


def test_fetch_downloads_checks_and_caches(served, tmp_path: Path, data_dir: Path) -> None:
    server, _ = served
    dest = tmp_path / "data"
    report = fetch_data(dest, base_url=server.url)
    reg = load_registry()
    assert len(report.downloaded) == len(reg.files) and not report.present
    assert len(server.requests) == len(reg.files)
    assert {r.split("/")[2] for r in server.requests} == {"evtMod", "evtParams"}
    for f in reg.files:
        assert sha256_of(dest / f.tree_path) == f.sha256
    lay = layout_of(dest)
    assert lay.kind == LAYOUT_UPSTREAM and lay.evtparams == dest / "evtParams"
    assert load_trial("tube1_t4", dest).sha256 == load_trial("tube1_t4", data_dir).sha256
    assert parameter_set("2comp/set8", dest).values == parameter_set("2comp/set8", data_dir).values
    # again: nothing downloaded, the folder is the cache
    again = fetch_data(dest, base_url=server.url)
    assert len(again.present) == len(reg.files) and not again.downloaded
    assert len(server.requests) == len(reg.files)
    assert "64 files" in again.summary() and "sha256" in again.summary()


def test_fetch_refuses_a_corrupted_file(served, tmp_path: Path, capsys) -> None:
    server, site = served
    reg = load_registry()
    f = next(f for f in reg.files if f.path.endswith("trial-2.csv"))
    served_file = site / reg.repositories[f.repo].slug / reg.repositories[f.repo].commit / f.path
    served_file.write_bytes(served_file.read_bytes().replace(b"1", b"2", 1))
    dest = tmp_path / "data"
    with pytest.raises(EtidError, match="does not have the pinned sha256") as err:
        fetch_data(dest, base_url=server.url, retries=0)
    assert "\n" not in str(err.value) and f.tree_path in str(err.value)
    assert not (dest / f.tree_path).exists()
    code = cli.main(["data", "fetch", "--dest", str(dest), "--base-url", server.url])
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err_lines) == 1 and "refused" in err_lines[0]
    assert not (dest / f.tree_path).exists()


def test_fetch_unreachable_server_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(EtidError, match="failed") as err:
        fetch_data(tmp_path / "d", base_url="http://127.0.0.1:9", retries=0)
    assert "\n" not in str(err.value)


def test_after_fetch_the_default_search_finds_it(
    served, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    """No --data-dir, no $ETID_DATA_DIR, no ../shared: `etid data fetch` is all a user needs."""
    server, _ = served
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("ETID_DATA_DIR", raising=False)
    monkeypatch.setattr(paths, "_beside", lambda *parts: [tmp_path / "no" / "shared"])
    with pytest.raises(DataNotFoundError, match="run `etid data fetch`"):
        paths.data_dir()
    assert cli.main(["simulate", "--trial", "tube1_t2"]) == 2
    assert "etid data fetch" in capsys.readouterr().err
    assert cli.main(["data", "fetch", "--base-url", server.url]) == 0
    out = capsys.readouterr().out
    assert str(tmp_path / "cache" / "etid" / "evtMod") in out
    assert "with no option" in out
    assert paths.data_dir() == tmp_path / "cache" / "etid" / "evtMod"
    assert load_trial("tube1_t2").path.is_relative_to(tmp_path / "cache")
    assert layout_mod.data_layout().kind == LAYOUT_UPSTREAM
