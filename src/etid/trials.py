"""Trials by name: a recording of the manifest (:mod:`etid.data`) or the built-in ``demo``.

>>> from etid.trials import load_trial
>>> load_trial("demo").info.kind
'synthetic'

The names of :mod:`etid.data` are re-exported here, so that ``etid.trials`` is the one place a
user looks for trials.
"""

from __future__ import annotations

from pathlib import Path

from etid.constants import DEMO_TRIAL
from etid.data import *  # noqa: F403  (the data layer's public names)
from etid.data import Trial, load_recorded_trial, resolve_trial_id
from etid.data import __all__ as _data_names


def load_trial(name: str, data_dir: str | Path | None = None) -> Trial:
    """A trial of the manifest (by id, alias or hash) read from the data folder, or ``demo``.

    Args:
        name: trial id, hash or alias (see :func:`etid.data.resolve_trial_id`), or ``demo`` for
            the built-in synthetic trial.
        data_dir: the data folder (``--data-dir``); default ``$ETID_DATA_DIR`` or
            ``../shared/data/evtmod`` (see :func:`etid.paths.data_dir`).

    Raises:
        EtidError: unknown name, data folder or file missing, or an invalid file.
    """
    if resolve_trial_id(name) == DEMO_TRIAL:
        from etid.demo import demo_trial

        return demo_trial()
    return load_recorded_trial(name, data_dir)


__all__ = [*_data_names, "load_trial"]
