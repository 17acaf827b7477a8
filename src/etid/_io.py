"""Files and provenance: atomic writes, JSON of NumPy values, and the code's version.

Files are written atomically (temp file in the same folder, then rename), so an interrupted
run never leaves a half-written result.
"""

from __future__ import annotations

import functools
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write text (UTF-8) atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


@functools.lru_cache(maxsize=1)
def _code_version() -> tuple[tuple[str, str | bool | None], ...]:
    return tuple(_read_code_version().items())


def code_version() -> dict[str, str | bool | None]:
    """etid's version and, from a git checkout, the commit and whether ``src`` was dirty, as
    they were when etid's fitting code was imported (``etid.fit`` calls it at import), so a
    long run does not report a commit made while it was running."""
    return dict(_code_version())


def _read_code_version() -> dict[str, str | bool | None]:
    import subprocess

    from etid._version import __version__
    from etid.paths import PROJECT_ROOT

    commit: str | None = None
    dirty: bool | None = None
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=PROJECT_ROOT,
            check=True,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "src"],
            cwd=PROJECT_ROOT,
            check=True,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout
        dirty = bool(status.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return {"etid_version": __version__, "git_commit": commit, "git_dirty": dirty}


def jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.floating | float):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON (NaN as null), atomically."""
    return atomic_write_text(path, json.dumps(jsonable(obj), indent=1) + "\n")


def read_json(path: str | Path, what: str) -> Any:
    """The JSON document at ``path``; a missing or broken file is a one-line error naming it."""
    from etid.errors import EtidError

    path = Path(path)
    if not path.is_file():
        raise EtidError(f"{path}: {what} not found")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise EtidError(f"{path}: not valid JSON ({exc}); expected {what}") from None


def check_writable(path: str | Path) -> Path:
    """Refuse, before any work, an output file whose folder cannot be created or written."""
    from etid.errors import EtidError

    path = Path(path)
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EtidError(f"{folder}: cannot create the output folder ({exc.strerror})") from None
    if not os.access(folder, os.W_OK):
        raise EtidError(f"{folder}: output folder is not writable (expected write permission)")
    return path
