"""etid: identify everting-tube eversion models from lab trials.

>>> import etid
>>> trial = etid.load_trial("demo")
>>> traj = etid.simulate(etid.parameter_set("baseline"), t_end=1.0, preset="seed")
>>> float(traj["L"].iloc[-1]) >= 0.0
True
"""

from __future__ import annotations

__version__ = "0.1.0"

from etid.data import read_recording
from etid.parameter_sets import ParameterSet, parameter_set, read_parameter_file
from etid.simulate import simulate, simulate_batch
from etid.trials import load_trial


def fit_trial(*args, **kwargs):
    """Fit a trial (``etid fit --trial ID``); see :func:`etid.fit.fit_trial`."""
    from etid.fitting.fit import fit_trial as _fit_trial

    return _fit_trial(*args, **kwargs)


__all__ = [
    "ParameterSet",
    "__version__",
    "fit_trial",
    "load_trial",
    "parameter_set",
    "read_parameter_file",
    "read_recording",
    "simulate",
    "simulate_batch",
]
