"""User-facing errors.

Every problem with a user's input (a file, a column, a parameter, a trial id) is raised as an
:class:`EtidError` whose message is one line naming what is wrong and what was expected. The
CLI prints that line and exits with status 2; it never shows a traceback for these.
"""

from __future__ import annotations


class EtidError(Exception):
    """A problem with the user's input, described in one line."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


class DataNotFoundError(EtidError):
    """The lab's recordings are not where etid looked for them."""
