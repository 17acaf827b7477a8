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
from etid.data import Trial, load_recorded_trial, read_recording, resolve_trial_id
from etid.data import __all__ as _data_names
from etid.errors import EtidError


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


def trial_from(
    trial: str | None = None,
    data: str | Path | None = None,
    rig: str | Path | None = None,
    data_dir: str | Path | None = None,
) -> Trial | None:
    """The trial the command-line options name: ``--trial ID`` (a manifest trial or ``demo``)
    or ``--data FILE`` (a user's recording, with ``--rig FILE``); None when neither is given.

    Raises:
        EtidError: both or ``--rig`` without ``--data`` given, or as :func:`load_trial` and
            :func:`etid.data.read_recording`.
    """
    if trial and data:
        raise EtidError("--trial and --data name two trials: expected one of them")
    if rig is not None and not data:
        raise EtidError(
            "--rig describes the rig of a --data FILE (a recorded trial's rig is "
            "experiments/rig.toml): expected --data FILE with it"
        )
    if data:
        return read_recording(data, rig=rig, data_dir=data_dir)
    if trial:
        return load_trial(trial, data_dir)
    return None


__all__ = [*_data_names, "load_trial", "trial_from"]
