# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Diagnosing the sim-to-real gap
#
# The question a user asks after a fit: *where* does the best model still miss, *which*
# unmodelled effect causes it, and *how far* does adding it shrink the gap? This walk-through
# withholds an effect on purpose: a synthetic trial in the lab's CSV format whose housing
# leaks (the fills measured such a leak on the July rig), read back as a user's file and
# diagnosed without being told. With `ETID_FAST=1` (the test suite) the search is small and
# only a few candidates are tried.

# %%
import os
import tempfile
from pathlib import Path

import matplotlib
import pandas as pd

matplotlib.use("Agg")

from etid.data import read_recording
from etid.diagnose.benchmark import Case, write_case
from etid.diagnose.effects import LIBRARY
from etid.diagnose.run import Settings, diagnose
from etid.report.figures.diagnose import diagnose_figure

FAST = bool(os.environ.get("ETID_FAST"))
folder = Path(tempfile.mkdtemp(prefix="etid-diagnose-"))
csv, rig, record = write_case(Case("withheld", "library", "leak", {}, seed=3), folder)
trial = read_recording(csv, rig=rig)
print(trial.summary())
print("withheld (not told to the diagnosis):", record["truth"])

# %% [markdown]
# ## The candidate effects
#
# Each is a nested extension of the baseline with an "off" value that gives the baseline back
# exactly, in the exact simulator and the smooth model alike.

# %%
for e in LIBRARY.values():
    print(f"{e.id:24s} {', '.join(e.parameter_names) or '(option switch)':28s} {e.signature}")

# %% [markdown]
# ## The diagnosis
#
# The baseline (one compartment, every effect off, only the start time and the length zero
# free) is fitted globally; every candidate is refitted from it and scored by a likelihood
# ratio with the effective sample size, on the held-out time segments, and by how well the
# residual matches its predicted signature; the best significant one is selected and the
# search repeats.

# %%
settings = Settings.fast(t_end_s=6.0, jobs=1) if FAST else Settings(t_end_s=6.0)
candidates = ["leak", "flow_gain", "sensor_lag_flow"] if FAST else None
result = diagnose(trial, settings, candidates=candidates, progress=print)
print(result.text())

# %% [markdown]
# ## Where the gap lay, and how far it shrank
#
# Per signal and phase, root-mean-square error of the baseline and of the final model, on the
# fitted samples and on the held-out time segments.

# %%
phases = pd.DataFrame(result.phases)
print(phases.round(4).to_string(index=False))

# %%
paths = diagnose_figure(result, trial, folder / "withheld.diagnose")
print([p.name for p in paths])
assert result.verdict == "leak", result.verdict
