"""``etid tune``: the seed's manual procedure (§5), live, on the seed's six panels.

A local web page (Panel on Bokeh) with one slider per free parameter and per nuisance
parameter; every move re-runs the exact simulator and redraws the six panels with the data
overlaid, and the RMSE read-out follows. The §5 steps guide the tuning; "Fit from here" runs
etid's fit from the slider values; "Save" writes a parameter file for ``--params``.

Modules: :mod:`~etid.tune._etid` (the one adapter to the rest of etid), :mod:`~etid.tune.steps`
(§5), :mod:`~etid.tune.scales` (slider positions and labels), :mod:`~etid.tune.panels` (the six
Bokeh figures), :mod:`~etid.tune.fitjob` (fits in a worker process), :mod:`~etid.tune.app` (the
page), :mod:`~etid.tune.cli` (``etid tune``).

In Jupyter::

    import panel as pn
    pn.extension()
    from etid.tune import TuneApp
    TuneApp.open(trial="tube1_t4").view()

The browser-app libraries come with the ``tune`` extra (``pip install -e '.[tune]'``); this
package imports them only when a page is made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from etid.tune.app import TuneApp

__all__ = ["EtidError", "TuneApp", "open_backend"]


def __getattr__(name: str) -> Any:
    if name == "TuneApp":
        from etid.tune.app import TuneApp

        return TuneApp
    if name in ("open_backend", "EtidError"):
        from etid.tune import _etid

        return getattr(_etid, name)
    raise AttributeError(f"module 'etid.tune' has no attribute {name!r}")
