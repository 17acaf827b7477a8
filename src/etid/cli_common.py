"""The command line's conventions, in one place, for every package that adds a subcommand.

A package adds its subcommand with an ``add_parser(subparsers)`` function that
:func:`etid.cli.build_parser` calls; it declares the command with :func:`add_command` and its
options with the helpers below, so that one flag has one meaning everywhere::

    # etid/identify/cli.py
    from etid.cli_common import add_command, add_data_dir, add_json, add_trial_source, emit

    def add_parser(subparsers) -> None:
        p = add_command(
            subparsers, "identify", cmd_identify,
            help="profile likelihoods of a saved fit",
            examples=["etid identify --fit fits/tube1_t2.json --out-dir profiles"],
        )
        add_trial_source(p)
        add_json(p)
        add_data_dir(p)

    def cmd_identify(args) -> int:
        from etid.trials import trial_from    # the layer that loads what the options name
        trial = trial_from(args.trial, args.data, args.rig, args.data_dir)
        ...
        emit(args, text=result.summary(), data=result.to_dict())
        return EXIT_OK

Conventions:

* **Results on stdout, everything else on stderr.** Progress, notes and warnings go through
  :mod:`logging` (logger ``etid`` and its children) to stderr; ``--quiet`` keeps only
  warnings, ``-v`` adds debug lines (``-vv`` also IPOPT's output). Results are printed with
  :func:`emit` (text, or JSON with ``--json``) and :func:`print_table`.
* **One flag, one meaning**: ``--trial ID`` | ``--data FILE`` (with ``--rig FILE``) a trial;
  ``--params NAME|FILE`` a parameter set, ``--param NAME=VALUE`` one value over it;
  ``--fit FILE`` a saved fit; ``--fits-dir DIR`` where saved fits are read; ``--out FILE`` a
  file written; ``--out-dir DIR`` a folder written; ``--data-dir DIR`` the lab's data;
  ``--json`` the result as JSON; ``--jobs N`` / ``--scheduler ADDRESS`` how a batch runs.
* **Bad input** raises :class:`~etid.errors.EtidError` (one line, exit 2); the command
  function returns an exit code (:data:`EXIT_OK`, :data:`EXIT_FAILED`). Anything else that
  escapes is reported by :func:`etid.cli.main` in one line (``--debug`` shows the
  traceback).

Exit codes: 0 ok; 1 a batch item failed (the rest was done) or an unexpected error;
2 bad input (a file, option or value etid cannot use, including a full disk or an unreadable
folder); 130 interrupted (Ctrl-C; what was saved is said).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from etid.constants import DEMO_TRIAL, ENV_DATA_DIR
from etid.errors import EtidError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

LOGGER = "etid"
log = logging.getLogger(LOGGER)

DASK_EXTRA = "pip install 'etid[dask]'"
SCHEDULER_SCHEMES = ("tcp://", "tls://")
SCHEDULER_TRUST = (
    "the scheduler and its workers must be trusted: Dask's protocol unpickles what they send, "
    "so only connect to a cluster you control (tls:// with certificates from the Dask config "
    "on shared networks)"
)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (with where to find the usage), exit 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"etid: error: {message} (see `{self.prog} --help`)\n")


# ---- the formatter: defaults and examples in every help --------------------------------------
class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown beside each option; descriptions and examples kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "%(default)" in text:
            return text
        return super()._get_help_string(action)


def add_command(
    subparsers: Any,
    name: str,
    func: Callable[[argparse.Namespace], int],
    *,
    help: str,
    description: str | None = None,
    examples: Sequence[str] = (),
) -> argparse.ArgumentParser:
    """A subcommand with its help, description, examples (epilog) and the common
    ``--quiet``/``--verbose``/``--debug`` options; ``func(args) -> exit code`` runs it."""
    epilog = None
    if examples:
        epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
    p = subparsers.add_parser(
        name,
        help=help,
        description=description or help[:1].upper() + help[1:] + ".",
        epilog=epilog,
        formatter_class=HelpFormatter,
    )
    add_verbosity(p, suppress=True)
    p.set_defaults(func=func)
    return p


# ---- options ---------------------------------------------------------------------------------
def add_verbosity(p: argparse.ArgumentParser, suppress: bool = False) -> None:
    """``-q/--quiet``, ``-v/--verbose`` (repeatable) and ``--debug``; accepted before and after
    the subcommand (``suppress``: a subcommand's copy leaves the main parser's value alone)."""
    default = {"default": argparse.SUPPRESS} if suppress else {}
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "-q", "--quiet", action="store_true", help="only warnings and errors on stderr", **default
    )
    g.add_argument(
        "-v",
        "--verbose",
        action="count",
        help="more on stderr (-vv: also IPOPT's iterations)",
        **({"default": argparse.SUPPRESS} if suppress else {"default": 0}),
    )
    p.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of an unexpected error",
        **default,
    )


def add_data_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data-dir",
        metavar="DIR",
        help=f"folder with the lab's recordings (default: ${ENV_DATA_DIR}, else "
        "../shared/data/evtmod beside the project)",
    )


def add_trial_source(p: argparse.ArgumentParser, required: bool = False) -> None:
    """``--trial ID`` or ``--data FILE`` (one of them), and ``--rig FILE`` for a file."""
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument(
        "--trial", metavar="ID", help=f"trial id, hash or alias (etid trials), or '{DEMO_TRIAL}'"
    )
    g.add_argument("--data", metavar="FILE", help="a recording in the lab's CSV format")
    p.add_argument(
        "--rig",
        metavar="FILE",
        help="rig description (.toml/.json, [known] name = value) for --data",
    )


def add_params(p: argparse.ArgumentParser, help: str) -> None:
    """``--params NAME|FILE`` and repeatable ``--param NAME=VALUE``."""
    p.add_argument("--params", metavar="NAME|FILE", help=help)
    p.add_argument(
        "--param",
        metavar="NAME=VALUE",
        action="append",
        type=name_value,
        default=[],
        help="set one parameter (SI units) over the set; repeatable",
    )


def add_json(p: argparse.ArgumentParser, markdown: bool = False) -> None:
    """``--json`` (and, for tables, ``--markdown``): the result's format on stdout."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    if markdown:
        g.add_argument("--markdown", action="store_true", help="print tables as Markdown")


def add_out(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--out", metavar="FILE", help=help)


def add_out_dir(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--out-dir", metavar="DIR", help=help)


def add_fits_dir(p: argparse.ArgumentParser, help: str = "folder of saved fits") -> None:
    p.add_argument("--fits-dir", metavar="DIR", help=f"{help} (default: fits/)")
    p.add_argument("--dir", dest="fits_dir", help=argparse.SUPPRESS)  # the old spelling


def add_batch(p: argparse.ArgumentParser) -> None:
    """``--jobs N`` (of a batch, or of a single fit) and ``--scheduler ADDRESS`` (of a
    batch)."""
    p.add_argument(
        "--jobs",
        metavar="N",
        type=positive_int,
        help="parallel local processes: of a batch, one trial each (default: one per core); "
        "of a single fit, its independent starts and runs (default: one per core, at most 4; "
        "--fast: 1); the result is the same",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        type=scheduler_address,
        help="run the batch on a Dask cluster (tcp://host:8786 or tls://...; needs "
        f"{DASK_EXTRA}); {SCHEDULER_TRUST}",
    )


# ---- argument types: refused in one line, never replaced by a default ------------------------
def _int_at_least(text: str, lowest: int) -> int:
    """``text`` as an integer ≥ ``lowest``, else an argparse error naming both."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer ≥ {lowest}") from None
    if v < lowest:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer ≥ {lowest}")
    return v


def positive_int(text: str) -> int:
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    return _int_at_least(text, 0)


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number > 0")
    return v


def name_value(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` → (name, value); the value's domain is checked by the registry."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=VALUE (e.g. Psource=130000)")
    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number after '='") from None
    return name.strip(), v


def scheduler_address(text: str) -> str:
    """A Dask scheduler address: ``tcp://`` or ``tls://`` only."""
    if not text.startswith(SCHEDULER_SCHEMES) or len(text) <= len("tcp://"):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a Dask scheduler address tcp://HOST:PORT or tls://HOST:PORT"
        )
    return text


def require_dask() -> None:
    """Refuse ``--scheduler`` in one line when the [dask] extra is not installed."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise EtidError(f"--scheduler needs Dask's distributed scheduler: {DASK_EXTRA}") from None


# ---- logging: stderr -------------------------------------------------------------------------
class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        text = " ".join(record.getMessage().split()) if record.levelno >= 30 else None
        msg = text if text is not None else record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"etid: warning: {msg}"
        return f"etid: {msg}"


class _StderrHandler(logging.StreamHandler):
    """Writes to the current ``sys.stderr`` (so that redirected or captured stderr works)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def configure_logging(quiet: bool = False, verbose: int = 0) -> None:
    """One handler on the ``etid`` logger, to stderr: INFO by default, WARNING with
    ``quiet``, DEBUG with ``verbose``."""
    logger = logging.getLogger(LOGGER)
    for h in [h for h in logger.handlers if isinstance(h, _StderrHandler)]:
        logger.removeHandler(h)
    handler = _StderrHandler()
    handler.setFormatter(_Formatter())
    logger.addHandler(handler)
    logger.propagate = False
    logger.setLevel(logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO)


def progress_enabled() -> bool:
    """Whether progress bars belong on stderr (INFO shown and stderr a terminal)."""
    return log.isEnabledFor(logging.INFO) and sys.stderr.isatty()


# ---- results: stdout -------------------------------------------------------------------------
def emit(args: argparse.Namespace, *, text: str | None = None, data: Any = None) -> None:
    """Print a result on stdout: ``data`` as JSON with ``--json``, else ``text``."""
    if getattr(args, "json", False):
        from etid._io import jsonable

        print(json.dumps(jsonable(data), indent=1, ensure_ascii=False))
    elif text is not None:
        print(text)


def terminal_width() -> int:
    """Columns for tables: the terminal's (``$COLUMNS``), kept between 80 and 120; 120 when
    stdout is not a terminal and ``$COLUMNS`` is not set."""
    return max(80, min(120, shutil.get_terminal_size((120, 24)).columns))


def sig(value: Any, digits: int = 4) -> str:
    """A value for a report: numbers to 4 significant figures, NaN/None empty."""
    if value is None or value is getattr(sys.modules.get("pandas"), "NA", None):
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return f"{value:.{digits}g}"
    try:
        import numpy as np

        if isinstance(value, np.integer):
            return str(int(value))
        if isinstance(value, np.floating):
            return sig(float(value), digits)
    except ImportError:  # pragma: no cover
        pass
    return str(value)


def format_table(
    rows: Iterable[dict[str, Any]] | Any,
    *,
    width: int | None = None,
    shrink: Sequence[str] = (),
    optional: Sequence[str] = (),
) -> str:
    """A plain-text table (a DataFrame or dict rows) that fits ``width`` columns: numbers to 4
    significant figures and right-aligned, text left-aligned; the ``shrink`` columns (long
    text) are cut with "…" until the table fits, and the ``optional`` ones left out (in
    order) if it still does not."""
    if hasattr(rows, "to_dict"):
        rows = rows.to_dict("records")
    rows = list(rows)
    if not rows:
        return "(none)"
    width = width or terminal_width()
    cols = list(rows[0])
    for name in optional:
        if _natural_width(rows, cols) <= width:
            break
        if name in cols:
            cols.remove(name)
    rows = [{c: r.get(c) for c in cols} for r in rows]
    cells = [[sig(r.get(c)) for c in cols] for r in rows]
    numeric = [
        all(isinstance(r.get(c), int | float) or r.get(c) is None for r in rows)
        and not all(isinstance(r.get(c), bool) for r in rows)
        for c in cols
    ]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    total = sum(widths) + 2 * (len(cols) - 1)
    for name in shrink:
        if total <= width or name not in cols:
            continue
        i = cols.index(name)
        keep = max(len(name), widths[i] - (total - width), 8)
        total -= widths[i] - keep
        widths[i] = keep
        for row in cells:
            if len(row[i]) > keep:
                row[i] = row[i][: keep - 1] + "…"

    def line(values: Sequence[str]) -> str:
        parts = [
            v.rjust(w) if num else v.ljust(w)
            for v, w, num in zip(values, widths, numeric, strict=True)
        ]
        return "  ".join(parts).rstrip()

    return "\n".join([line(cols), *(line(row) for row in cells)])


def _natural_width(rows: list[dict[str, Any]], cols: list[str]) -> int:
    """Width of the table of ``cols`` with every ``shrink`` column at its header's width."""
    widths = [max(len(c), *(min(len(sig(r.get(c))), 12) for r in rows)) for c in cols]
    return sum(widths) + 2 * (len(cols) - 1)


def print_table(args: argparse.Namespace, df: Any, *, shrink: Sequence[str] = ()) -> None:
    """A table on stdout: JSON records with ``--json``, Markdown with ``--markdown``, else
    :func:`format_table`."""
    if getattr(args, "json", False):
        emit(args, data=df.to_dict("records") if hasattr(df, "to_dict") else list(df))
    elif getattr(args, "markdown", False):
        print(markdown_table(df))
    else:
        print(format_table(df, shrink=shrink))


def markdown_table(df: Any) -> str:
    rows = df.to_dict("records") if hasattr(df, "to_dict") else list(df)
    if not rows:
        return ""
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(sig(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def env_flag(name: str) -> bool:
    """An environment switch (``ETID_FAST=1``): set and not 0/false/no."""
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no")
