"""Where each data file lives: etid's layout of the lab's data, or the upstream repositories'.

The same files come in two layouts, and etid reads either as it is:

* **etid's** (``../shared/data/evtmod``): ``eversion-2024-05/``,
  ``flow-2024-07-23/{eversion,fixed-volume}/`` and ``reference-fits/{2comp,1comp,jul23}/``.
* **upstream**: a clone of github.com/blake5634/evtMod (``dataAndyMay24/``,
  ``dataFlowTests23Jul/flowEversion/processed_data/``, ``.../flowFixedVol/processed_data/``)
  with github.com/blake5634/evtParams (``2Comp/``, ``1Comp/``, ``23-Jul-FlowData/``) inside it
  as its submodule folder ``evtParams/``, or cloned beside it (``../evtParams``), or a clone of
  evtParams alone (parameter sets only). ``etid data fetch`` writes this layout.

Everything in etid names a data file by its path in etid's layout (``TrialInfo.file``,
``reference-fits/2comp/Set8Params.txt``); :meth:`DataLayout.path` finds it in the folder at
hand. The map to upstream paths is the manifest's ``upstream`` field for recordings and
:data:`REFERENCE_FOLDERS` for the parameter sets. Files read from an upstream clone are
compared with the pinned versions (:mod:`etid.data.upstream`): a different version (for
example evtParams at evtMod's older submodule commit) is reported on the ``etid`` logger.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from pathlib import Path

from etid import paths
from etid.data.manifest import manifest_path, read_manifest
from etid.data.upstream import git_blob_sha1, load_registry
from etid.errors import DataNotFoundError

LAYOUT_ETID = "etid"
LAYOUT_UPSTREAM = "upstream"
LAYOUT_NONE = "none"
"""A folder in neither layout (empty, or elsewhere): read as etid's, every file missing."""

REFERENCE_DIR = "reference-fits"
"""etid's folder of the author's parameter files (the whole evtParams repository upstream)."""

REFERENCE_FOLDERS = {"2comp": "2Comp", "1comp": "1Comp", "jul23": "23-Jul-FlowData"}
"""etid's group of hand-tuned sets → evtParams' folder."""

EVTPARAMS = "evtParams"
"""evtMod's submodule folder holding the evtParams repository."""

IN_EVTMOD_ROOT = frozenset({"tuningResults03-Jul.csv"})
"""Files of etid's ``reference-fits/`` that live at evtMod's top level upstream."""

_ETID_MARKERS = ("eversion-2024-05", "flow-2024-07-23", REFERENCE_DIR)
_EVTMOD_MARKERS = ("dataAndyMay24", "dataFlowTests23Jul")

log = logging.getLogger("etid")


@functools.cache
def _upstream_of_recordings() -> dict[str, str]:
    """etid-layout path → upstream path of every recording and meta file of the manifest."""
    out = {}
    for info in read_manifest(manifest_path()).values():
        for mine, theirs in ((info.file, info.upstream), (info.meta, info.upstream_meta)):
            if mine and theirs:
                out[mine] = theirs
    return out


def upstream_path(rel: str) -> str:
    """The upstream tree path (evtMod's, with ``evtParams/`` inside) of a file named by its path
    in etid's layout; paths etid does not know are returned unchanged.

    >>> upstream_path("reference-fits/2comp/Set8Params.txt")
    'evtParams/2Comp/Set8Params.txt'
    """
    rel = Path(rel).as_posix()
    recordings = _upstream_of_recordings()
    if rel in recordings:
        return recordings[rel]
    parts = rel.split("/")
    if parts[0] != REFERENCE_DIR or len(parts) < 2:
        return rel
    if len(parts) == 2 and parts[1] in IN_EVTMOD_ROOT:
        return parts[1]
    if len(parts) >= 3 and parts[1] in REFERENCE_FOLDERS:
        parts[1] = REFERENCE_FOLDERS[parts[1]]
    return "/".join([EVTPARAMS, *parts[1:]])


def _has_params(folder: Path) -> bool:
    return any((folder / f).is_dir() for f in REFERENCE_FOLDERS.values())


@dataclass(frozen=True)
class DataLayout:
    """A data folder and how its files are laid out.

    Attributes:
        root: the folder (``--data-dir``).
        kind: ``etid``, ``upstream`` or ``none`` (neither; files are looked for as in etid's).
        evtparams: for ``upstream``, the folder holding evtParams' files (``root/evtParams``,
            ``root/../evtParams`` or ``root`` itself); None when there is none.
    """

    root: Path
    kind: str
    evtparams: Path | None = None

    def path(self, rel: str) -> Path:
        """Where the file named ``rel`` in etid's layout is in this folder (it may not exist)."""
        if self.kind != LAYOUT_UPSTREAM:
            return self.root / rel
        up = upstream_path(rel)
        if up.startswith(EVTPARAMS + "/"):
            base = self.evtparams if self.evtparams is not None else self.root / EVTPARAMS
            return base / up.removeprefix(EVTPARAMS + "/")
        return self.root / up

    def describe(self) -> str:
        if self.kind == LAYOUT_ETID:
            return f"{self.root} (etid's layout)"
        if self.kind == LAYOUT_NONE:
            return (
                f"{self.root}, which holds neither etid's layout (eversion-2024-05/, "
                "reference-fits/) nor a clone of github.com/blake5634/evtMod (dataAndyMay24/, "
                "evtParams/)"
            )
        if self.evtparams is not None:
            return f"{self.root} (a clone of evtMod; evtParams at {self.evtparams})"
        commit = load_registry().repositories[EVTPARAMS].commit[:7]
        return (
            f"{self.root} (a clone of evtMod without evtParams: clone "
            f"github.com/blake5634/evtParams into {self.root / EVTPARAMS} at {commit})"
        )

    def find(self, rel: str, what: str) -> Path:
        """:meth:`path`, checked: it exists, and an upstream file is the pinned version.

        Raises:
            DataNotFoundError: the file is missing (the message says how to get it).
        """
        p = self.path(rel)
        if not p.is_file():
            raise DataNotFoundError(
                f"{what} not found: {p} (data folder {self.describe()}); "
                f"{paths.data_not_found_hint()}"
            )
        if self.kind == LAYOUT_UPSTREAM:
            _check_pinned(p, upstream_path(rel))
        return p


def _check_pinned(p: Path, tree_path: str) -> None:
    pinned = load_registry().by_tree_path.get(tree_path)
    if pinned is None or git_blob_sha1(p) == pinned.git_sha1:
        return
    repo = load_registry().repositories[pinned.repo]
    log.warning(
        "%s differs from %s at %s, the version etid's results were made with (git blob %s, "
        "expected %s); check that repository out at that commit, or run `%s`",
        p,
        repo.slug,
        repo.commit[:7],
        git_blob_sha1(p)[:10],
        pinned.git_sha1[:10],
        paths.FETCH_COMMAND,
    )


def layout_of(root: str | Path) -> DataLayout:
    """The layout of a data folder: etid's, a clone of evtMod (with evtParams inside or
    beside it), a clone of evtParams alone, or ``none`` of these."""
    root = Path(root)
    if any((root / m).is_dir() for m in _ETID_MARKERS):
        return DataLayout(root, LAYOUT_ETID)
    if any((root / m).is_dir() for m in _EVTMOD_MARKERS):
        for cand in (root / EVTPARAMS, root.parent / EVTPARAMS):
            if _has_params(cand):
                return DataLayout(root, LAYOUT_UPSTREAM, cand)
        return DataLayout(root, LAYOUT_UPSTREAM, None)
    if _has_params(root):  # a clone of evtParams alone
        return DataLayout(root, LAYOUT_UPSTREAM, root)
    return DataLayout(root, LAYOUT_NONE)


def data_layout(data_dir: str | Path | None = None) -> DataLayout:
    """The layout of the data folder :func:`etid.paths.data_dir` finds."""
    return layout_of(paths.data_dir(data_dir))
