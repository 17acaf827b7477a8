"""``etid data fetch``: download the lab's public data at the pinned commits, checked by sha256.

The files of :mod:`etid.data.upstream` (``experiments/upstream.toml``: 64 files, 2 MB) are
downloaded with pooch from raw.githubusercontent.com at the pinned commits of
github.com/blake5634/evtMod and github.com/blake5634/evtParams, into a tree laid out as a clone
of evtMod with evtParams in its submodule folder (:mod:`etid.data.layout` reads it as it is).
Each file is downloaded to a temporary name, checked against its sha256 and only then moved into
place; a file already there with the right sha256 is not downloaded again (the folder is the
cache). The default folder, :func:`etid.paths.fetch_dir` in the user's cache directory, is one
etid searches, so after ``etid data fetch`` every command finds the data with no option.

>>> from etid.data.fetch import fetch_data
>>> report = fetch_data()  # doctest: +SKIP
>>> print(report.summary())  # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from etid import paths
from etid._io import check_writable
from etid.constants import ENV_DATA_DIR
from etid.data.upstream import RAW_BASE_URL, Registry, load_registry, sha256_of
from etid.errors import EtidError

RETRIES = 1
"""Further download attempts for a file that fails (a flaky connection), 1 s apart."""


@dataclass
class FetchReport:
    """What :func:`fetch_data` did.

    Attributes:
        dest: the folder the files are in.
        downloaded, present: tree paths of the files downloaded now, and of those already
            there with the right sha256.
        registry: the pinned files.
    """

    dest: Path
    registry: Registry
    downloaded: list[str] = field(default_factory=list)
    present: list[str] = field(default_factory=list)

    def summary(self) -> str:
        repos = ", ".join(f"{r.slug}@{r.commit[:7]}" for r in self.registry.repositories.values())
        n = len(self.downloaded) + len(self.present)
        return (
            f"{n} files ({self.registry.total_bytes / 1e6:.1f} MB) of {repos} in {self.dest}: "
            f"{len(self.downloaded)} downloaded, {len(self.present)} already there; every file "
            "checked by sha256"
        )


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def fetch_data(
    dest: str | Path | None = None,
    *,
    base_url: str = RAW_BASE_URL,
    registry: Registry | None = None,
    retries: int = RETRIES,
    progress: Callable[[str], None] | None = None,
) -> FetchReport:
    """Download the pinned upstream files into ``dest`` (default :func:`etid.paths.fetch_dir`).

    Args:
        dest: the folder; it ends up laid out as a clone of evtMod with evtParams inside.
        base_url: where the repositories' files are served, as
            ``<base_url>/<owner>/<name>/<commit>/<path>`` (raw.githubusercontent.com; a mirror
            or, in the tests, a local server).
        registry: the files (default ``experiments/upstream.toml``).
        retries: further attempts per file after a failed download or a wrong checksum.
        progress: called with each file's tree path before it is fetched.

    Raises:
        EtidError: a download failed or a file's sha256 differs from the pinned one (that file
            is not written), or ``dest`` is not writable.
    """
    import pooch
    import requests

    reg = registry or load_registry()
    folder = Path(dest) if dest is not None else paths.fetch_dir()
    check_writable(folder / ".etid-fetch")
    store = pooch.create(
        path=folder,
        base_url=base_url,
        registry={f.tree_path: f"sha256:{f.sha256}" for f in reg.files},
        urls={f.tree_path: reg.url(f, base_url) for f in reg.files},
        retry_if_failed=retries,
    )
    report = FetchReport(folder, reg)
    pooch_log = pooch.get_logger()
    level = pooch_log.level
    pooch_log.setLevel(logging.WARNING)  # etid reports; pooch would log every file
    try:
        for f in reg.files:
            if progress is not None:
                progress(f.tree_path)
            done = report.present if _has(folder / f.tree_path, f.sha256) else report.downloaded
            try:
                store.fetch(f.tree_path)
            except ValueError:
                repo = reg.repositories[f.repo]
                raise EtidError(
                    f"{f.tree_path}: the download from {reg.url(f, base_url)} does not have the "
                    f"pinned sha256 {f.sha256[:12]}… (refused, not written; the file differs "
                    f"from {repo.slug} at {repo.commit[:7]})"
                ) from None
            except requests.exceptions.RequestException as exc:
                raise EtidError(
                    f"{f.tree_path}: download from {reg.url(f, base_url)} failed "
                    f"({_one_line(exc)}); check the connection, or clone the repositories and "
                    "pass --data-dir"
                ) from None
            done.append(f.tree_path)
    finally:
        pooch_log.setLevel(level)
    return report


def _has(path: Path, sha256: str) -> bool:
    return path.is_file() and sha256_of(path) == sha256


# ---- the command line ----------------------------------------------------------------------------
def how_etid_finds(dest: Path) -> str:
    """One line telling the user how etid finds the data in ``dest``."""
    try:
        found = paths.data_dir()
    except EtidError:
        found = None
    if found is not None and found.resolve() == dest.resolve():
        return (
            "etid finds them there with no option, e.g. `etid fit --trial tube1_t2 --out-dir "
            "my-fits`"
        )
    if dest.resolve() == paths.fetch_dir().resolve():
        return (
            f"etid finds {found} first; to use these pass --data-dir {dest} or "
            f"`export {ENV_DATA_DIR}={dest}`"
        )
    return f"etid finds them with --data-dir {dest}, or after `export {ENV_DATA_DIR}={dest}`"


def cmd_data_fetch(args: argparse.Namespace) -> int:
    """``etid data fetch``: download, check and say where the files are."""
    from tqdm import tqdm

    reg = load_registry()
    bar = tqdm(
        total=len(reg.files), unit="file", desc="etid data fetch", disable=not sys.stderr.isatty()
    )
    try:
        report = fetch_data(args.dest, base_url=args.base_url, progress=lambda _: bar.update())
    finally:
        bar.close()
    print(report.summary())
    print(how_etid_finds(report.dest))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``etid data`` (with ``fetch``) on the CLI's subparsers."""
    from etid.cli_common import HelpFormatter, add_command, add_verbosity

    default = paths.fetch_dir()
    p = add_command(
        subparsers,
        "data",
        _needs_a_data_command,
        help="the lab's data: download them from GitHub (etid data fetch)",
        description="The lab's data (github.com/blake5634/evtMod and evtParams).",
        examples=["etid data fetch", "etid data fetch --dest ~/evtmod-data"],
    )
    sub = p.add_subparsers(
        dest="data_command", required=True, metavar="{fetch}", help="what to do with the data"
    )
    f = sub.add_parser(
        "fetch",
        help="download the lab's data at the pinned commits, checked by sha256",
        description=(
            "Download the files etid reads (64 files, 2 MB) from raw.githubusercontent.com at "
            "the commits of experiments/upstream.toml, check each file's sha256, and say how "
            "etid finds them. Files already there with the right checksum are kept."
        ),
        epilog=f"examples:\n  etid data fetch   (into {default}, where etid looks by default)",
        formatter_class=HelpFormatter,
    )
    add_verbosity(f, suppress=True)
    f.add_argument(
        "--dest",
        default=str(default),
        help="folder to put them in; it is laid out as a clone of evtMod with evtParams inside "
        "(default: %(default)s)",
    )
    f.add_argument(
        "--base-url",
        default=RAW_BASE_URL,
        help="where the repositories' files are served (<url>/<owner>/<name>/<commit>/<path>; "
        "default: %(default)s)",
    )
    f.set_defaults(func=cmd_data_fetch)


def _needs_a_data_command(args: argparse.Namespace) -> int:
    from etid.errors import EtidError

    raise EtidError("etid data: expected a command, e.g. `etid data fetch`")
