"""Files and provenance: atomic writes, reading text, JSON of NumPy values, the code's version.

Files are written atomically (temp file in the same folder, then rename), so an interrupted
run never leaves a half-written result. A file that cannot be read or written (missing, in an
unreadable folder, a full disk, binary or UTF-16 where UTF-8 text is expected) is a one-line
:class:`~etid.errors.EtidError` naming the path.
"""

from __future__ import annotations

import errno
import functools
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def os_error(path: str | Path, action: str, exc: OSError) -> Exception:
    """A one-line error for an operating-system failure on ``path`` (``action``: "write")."""
    from etid.errors import EtidError

    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        reason += " (the disk or quota is full: free some space and run again)"
    elif exc.errno in (errno.EACCES, errno.EPERM):
        reason += " (expected permission to " + action + " it and to enter its folders)"
    return EtidError(f"{path}: cannot {action}: {reason}")


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, then rename).

    Raises:
        EtidError: the folder cannot be created or written, or the disk is full (nothing is
            left behind: the temp file is removed and an existing ``path`` is untouched).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise os_error(path, "write", exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise os_error(path, "write", exc) from None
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


def read_bytes(path: str | Path, what: str) -> bytes:
    """The bytes of a file; missing, a folder or unreadable is a one-line error naming it."""
    from etid.errors import EtidError

    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise EtidError(f"{path}: not found (expected {what})") from None
    except IsADirectoryError:
        raise EtidError(f"{path}: is a folder (expected {what})") from None
    except OSError as exc:
        raise os_error(path, "read", exc) from None


def decode_text(raw: bytes, path: str | Path, what: str) -> str:
    """UTF-8 text (a BOM allowed); binary and UTF-16 files are one-line errors naming ``path``."""
    from etid.errors import EtidError

    if raw.startswith((b"\xff\xfe", b"\xfe\xff")) or (
        len(raw) >= 4 and raw[1:4:2] == b"\x00\x00" and raw[0:4:2] != b"\x00\x00"
    ):
        raise EtidError(f"{path}: UTF-16 text (expected {what} as UTF-8 text: save it as UTF-8)")
    if b"\x00" in raw:
        raise EtidError(f"{path}: binary file (expected {what} as UTF-8 text)")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise EtidError(
            f"{path}: byte {exc.start} is not UTF-8 (expected {what} as UTF-8 text)"
        ) from None


def read_text(path: str | Path, what: str) -> str:
    """A UTF-8 text file (see :func:`read_bytes` and :func:`decode_text`)."""
    return decode_text(read_bytes(path, what), path, what)


def read_json(path: str | Path, what: str) -> Any:
    """The JSON document at ``path``; a missing or broken file is a one-line error naming it."""
    from etid.errors import EtidError

    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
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
    if not os.access(folder, os.W_OK | os.X_OK):
        raise EtidError(f"{folder}: output folder is not writable (expected write permission)")
    if path.is_dir():
        raise EtidError(f"{path}: is a folder (expected the name of a file to write)")
    return path
