"""etid: identify everting-tube eversion models from lab trials.

>>> import etid
>>> trial = etid.load_trial("demo")
>>> traj = etid.simulate(etid.parameter_set("baseline"), t_end=1.0, preset="seed")
>>> float(traj["L"].iloc[-1]) >= 0.0
True

The fitting API (``fit_trial``, ``FitOptions``, ``FitResult``) is imported on first use, so
that ``import etid`` stays light.
"""

from __future__ import annotations

from typing import Any

from etid._version import __version__
from etid.model.options import ModelOptions
from etid.parameter_sets import ParameterSet, parameter_set, read_parameter_file
from etid.simulate import simulate, simulate_batch
from etid.trials import load_trial, read_recording

_FITTING = {
    "fit_trial": ("etid.fitting.fit", "fit_trial"),
    "FitOptions": ("etid.fitting.options", "FitOptions"),
    "FitResult": ("etid.fitting.result", "FitResult"),
}


def __getattr__(name: str) -> Any:
    if name in _FITTING:
        import importlib

        module, attr = _FITTING[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'etid' has no attribute {name!r}")


__all__ = [
    "FitOptions",
    "FitResult",
    "ModelOptions",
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
