"""etid: identify everting-tube eversion models from lab trials.

>>> import etid
>>> trial = etid.load_trial("demo")
>>> traj = etid.simulate(etid.parameter_set("baseline"), t_end=1.0, preset="evtmod")
"""

from __future__ import annotations

__version__ = "0.1.0"
