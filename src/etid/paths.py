"""Where etid finds the lab's data, the golden trajectories and its trial descriptions.

Order for the lab's recordings (:func:`data_dir`): an explicit ``--data-dir``, else
``$ETID_DATA_DIR``, else ``../shared/data/evtmod`` beside the project root (or beside the
working directory), else the folder ``etid data fetch`` downloads into (:func:`fetch_dir`, in
the user's cache directory). The folder may be in etid's layout or be a clone of the upstream
repositories (:mod:`etid.data.layout`).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from etid.constants import DEMO_TRIAL, ENV_DATA_DIR, ENV_REFERENCE_DIR
from etid.errors import DataNotFoundError

PROJECT_ROOT = Path(__file__).resolve().parents[2]
"""Repository root for an editable install (``src/etid/..``)."""

DATA_SOURCE = (
    "the public repositories github.com/blake5634/evtMod and github.com/blake5634/evtParams"
)
FETCH_COMMAND = "etid data fetch"
"""The command that downloads the lab's data into :func:`fetch_dir`."""


def fetch_dir() -> Path:
    """Where ``etid data fetch`` puts the data by default, and the last place :func:`data_dir`
    looks: ``<user cache>/etid/evtMod`` (``~/.cache/etid/evtMod`` on Linux, honouring
    ``$XDG_CACHE_HOME``), a tree laid out as a clone of evtMod with evtParams inside."""
    import platformdirs

    return platformdirs.user_cache_path("etid") / "evtMod"


def data_not_found_hint() -> str:
    """How to get the data, for error messages (names the exact command)."""
    return (
        f"run `{FETCH_COMMAND}` (downloads them from {DATA_SOURCE} into {fetch_dir()}, where "
        f"etid looks by default), or pass --data-dir DIR / set {ENV_DATA_DIR}=DIR (etid's "
        f"layout or a clone of evtMod), or use --trial {DEMO_TRIAL} for the built-in synthetic "
        "trial"
    )


def _beside(*parts: str) -> list[Path]:
    bases = [PROJECT_ROOT, Path.cwd()]
    return [b.parent.joinpath(*parts) for b in bases]


def data_dir(explicit: str | os.PathLike[str] | None = None, *, required: bool = True) -> Path:
    """The lab's data folder: etid's layout (``eversion-2024-05/``, ``flow-2024-07-23/``,
    ``reference-fits/``) or a clone of evtMod (``dataAndyMay24/``, ``evtParams/`` ...).

    Raises:
        DataNotFoundError: no folder found (the message names ``etid data fetch``); with
            ``required=False`` the first candidate is returned instead.
    """
    if explicit is not None:
        candidates, origin = [Path(explicit)], "--data-dir"
    elif os.environ.get(ENV_DATA_DIR):
        candidates, origin = [Path(os.environ[ENV_DATA_DIR])], f"${ENV_DATA_DIR}"
    else:
        candidates = list(dict.fromkeys([*_beside("shared", "data", "evtmod"), fetch_dir()]))
        origin = "the default places"
    for c in candidates:
        if c.is_dir():
            return c
    if not required:
        return candidates[0]
    where = ", ".join(str(c) for c in candidates)
    raise DataNotFoundError(f"lab data not found ({origin}: {where}); {data_not_found_hint()}")


def reference_dir(data: Path | None = None) -> Path:
    """The golden trajectories of the reference simulator (``evtmod-reference/``)."""
    if os.environ.get(ENV_REFERENCE_DIR):
        p = Path(os.environ[ENV_REFERENCE_DIR])
    else:
        base = data if data is not None else data_dir(required=False)
        p = base.parent / "evtmod-reference"
    if not p.is_dir():
        raise DataNotFoundError(
            f"golden trajectories not found at {p}; set {ENV_REFERENCE_DIR} to the "
            "evtmod-reference folder, or make them from checkouts of evtMod and evtParams with "
            "scripts/regenerate_golden.py (README, Data)"
        )
    return p


def experiments_dir() -> Path:
    """``experiments/`` of the repository, or the copy packaged in a wheel."""
    p = PROJECT_ROOT / "experiments"
    if p.is_dir():
        return p
    return Path(str(resources.files("etid") / "_experiments"))


def fits_dir() -> Path:
    """Default folder for saved fits: ``fits/`` of the repository (or of the working dir)."""
    p = PROJECT_ROOT / "fits"
    return p if p.is_dir() else Path.cwd() / "fits"
