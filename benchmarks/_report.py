"""What every benchmark prints last and records: the machine it ran on, and the results file.

The benchmarks are scripts (``python benchmarks/bench_x.py``); their folder is on ``sys.path``,
so they import this module as ``_report``.
"""

from __future__ import annotations

import datetime as dt_
import os
import platform
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from etid import __version__


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment(libraries: Mapping[str, str], extra: str = "") -> str:
    """One line: CPU, logical CPUs, Python, numpy and the given libraries' versions, etid's
    version and the local time; ``extra`` (e.g. the browser) before etid's version."""
    libs = "".join(f", {name} {version}" for name, version in libraries.items())
    tail = f"; {extra}" if extra else ""
    return (
        f"environment: {cpu_name()}, {os.cpu_count()} logical CPUs; Python "
        f"{platform.python_version()}, numpy {np.__version__}{libs}{tail}; etid {__version__}; "
        f"{dt_.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}"
    )


def publish(lines: list[str], results: Path, save: bool = True) -> str:
    """Print the lines and, with ``save``, write them to ``results``; returns the text."""
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if save:
        results.parent.mkdir(parents=True, exist_ok=True)
        results.write_text(text)
        print(f"\nwrote {results}")
    return text
