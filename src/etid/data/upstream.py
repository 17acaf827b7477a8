"""The upstream files etid reads, pinned: ``experiments/upstream.toml``.

The lab's data are public in two GitHub repositories, read at fixed commits:
github.com/blake5634/evtMod (the recordings) and github.com/blake5634/evtParams (the author's
hand-tuned parameter sets; evtMod has it as its submodule folder ``evtParams/``). The registry
lists every file etid uses with its size, sha256 and git blob sha1 (``git hash-object``), so
that a download (:mod:`etid.data.fetch`) or a clone can be checked against the versions etid's
results were made with.

>>> from etid.data.upstream import load_registry
>>> reg = load_registry()
>>> reg.repositories["evtMod"].commit[:7]
'0466091'
"""

from __future__ import annotations

import functools
import hashlib
import tomllib
from dataclasses import dataclass
from pathlib import Path

from etid import paths
from etid.errors import EtidError

RAW_BASE_URL = "https://raw.githubusercontent.com"
"""Where GitHub serves files at a commit: ``<base>/<owner>/<name>/<commit>/<path>``."""


@dataclass(frozen=True)
class Repository:
    """One upstream repository: ``owner/name`` at a pinned ``commit``; its files go to
    ``folder`` of the fetched tree (``""`` for evtMod, ``"evtParams"`` for its submodule)."""

    name: str
    slug: str
    commit: str
    folder: str

    def raw_url(self, path: str, base: str = RAW_BASE_URL) -> str:
        """URL of ``path`` (in this repository) at the pinned commit."""
        from urllib.parse import quote

        return f"{base.rstrip('/')}/{self.slug}/{self.commit}/{quote(path)}"


@dataclass(frozen=True)
class PinnedFile:
    """A file of an upstream repository at its pinned commit.

    Attributes:
        repo: the repository's name (``evtMod`` or ``evtParams``).
        path: path inside that repository.
        tree_path: path in the fetched tree (a clone of evtMod with evtParams inside).
        size_bytes, sha256, git_sha1: the file's size and hashes.
    """

    repo: str
    path: str
    tree_path: str
    size_bytes: int
    sha256: str
    git_sha1: str


@dataclass(frozen=True)
class Registry:
    repositories: dict[str, Repository]
    files: tuple[PinnedFile, ...]

    @functools.cached_property
    def by_tree_path(self) -> dict[str, PinnedFile]:
        return {f.tree_path: f for f in self.files}

    def url(self, f: PinnedFile, base: str = RAW_BASE_URL) -> str:
        return self.repositories[f.repo].raw_url(f.path, base)

    @property
    def total_bytes(self) -> int:
        return sum(f.size_bytes for f in self.files)


def registry_path() -> Path:
    """``experiments/upstream.toml``."""
    return paths.experiments_dir() / "upstream.toml"


def _parse(doc: dict, where: str) -> Registry:
    repos = {}
    for name, r in doc.get("repositories", {}).items():
        try:
            repos[name] = Repository(name, str(r["slug"]), str(r["commit"]), str(r["folder"]))
        except (KeyError, TypeError):
            raise EtidError(
                f"{where}: [repositories.{name}] needs slug, commit and folder"
            ) from None
    files = []
    for i, f in enumerate(doc.get("files", [])):
        try:
            repo = repos[f["repo"]]
            tree = f"{repo.folder}/{f['path']}" if repo.folder else str(f["path"])
            files.append(
                PinnedFile(
                    repo.name, str(f["path"]), tree, int(f["bytes"]), f["sha256"], f["git_sha1"]
                )
            )
        except (KeyError, TypeError, ValueError):
            raise EtidError(
                f"{where}: files[{i}] needs repo (one of {', '.join(repos)}), path, bytes, "
                "sha256 and git_sha1"
            ) from None
    if not files:
        raise EtidError(f"{where}: no [[files]] (expected the pinned upstream files)")
    return Registry(repos, tuple(files))


@functools.cache
def _load(path: Path) -> Registry:
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise EtidError(f"{path}: not found (expected the registry of upstream files)") from None
    except tomllib.TOMLDecodeError as exc:
        raise EtidError(f"{path}: not valid TOML ({exc})") from None
    return _parse(doc, path.name)


def load_registry(path: str | Path | None = None) -> Registry:
    """The pinned upstream files (default ``experiments/upstream.toml``; cached)."""
    return _load(Path(path) if path is not None else registry_path())


def sha256_of(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def git_blob_sha1(path: str | Path) -> str:
    """The file's git blob id, as ``git hash-object`` prints it: sha1 of
    ``b"blob <size>\\0" + content``."""
    data = Path(path).read_bytes()
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()
