"""Where etid finds the lab's data, the golden trajectories and its trial descriptions.

Order for the lab's recordings: an explicit ``--data-dir``, else ``$ETID_DATA_DIR``, else
``../shared/data/evtmod`` beside the project root (or beside the working directory).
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
    "the public evtMod repository (github.com/blake5634/evtMod: dataAndyMay24/ and "
    "dataFlowTests23Jul/)"
)


def _beside(*parts: str) -> list[Path]:
    bases = [PROJECT_ROOT, Path.cwd()]
    return [b.parent.joinpath(*parts) for b in bases]


def data_dir(explicit: str | os.PathLike[str] | None = None, *, required: bool = True) -> Path:
    """The folder holding ``eversion-2024-05/``, ``flow-2024-07-23/`` and ``reference-fits/``."""
    if explicit is not None:
        candidates, origin = [Path(explicit)], "--data-dir"
    elif os.environ.get(ENV_DATA_DIR):
        candidates, origin = [Path(os.environ[ENV_DATA_DIR])], f"${ENV_DATA_DIR}"
    else:
        candidates, origin = _beside("shared", "data", "evtmod"), "../shared/data/evtmod"
    for c in candidates:
        if c.is_dir():
            return c
    if not required:
        return candidates[0]
    raise DataNotFoundError(
        f"lab data not found at {candidates[0]} ({origin}); get it from {DATA_SOURCE} and "
        f"pass --data-dir or set {ENV_DATA_DIR}, or use --trial {DEMO_TRIAL} for the "
        "built-in synthetic trial"
    )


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
            "evtmod-reference folder"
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
