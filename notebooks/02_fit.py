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
# # Fitting one trial, end to end
#
# A trial, a fit problem (which parameters are free, their bounds, the weights), the fit
# (screening on the exact simulator, multiple shooting with IPOPT under continuation, a
# Nelder–Mead polish on the exact simulator), and the exact simulator's verdict against the
# author's hand-tuned set. With `ETID_FAST=1` (the test suite) the window is short and the
# fit is a quick look.
#
# Run it as a notebook (`jupytext --to ipynb --execute notebooks/02_fit.py`, or open it in
# JupyterLab with jupytext) or as a script (`python notebooks/02_fit.py`, which writes the
# figure to `02_fit.png` in the working directory). Without the lab's data (`etid data
# fetch`) it fits the built-in synthetic trial.

# %%
import io
import os
import sys
from pathlib import Path

from etid import paths
from etid.errors import DataNotFoundError
from etid.fitting.fit import fit
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem
from etid.report.figures.fit import fit_panels
from etid.trials import load_trial

FAST = bool(os.environ.get("ETID_FAST"))
try:
    paths.data_dir()
    TRIAL = "tube1_t2"
except DataNotFoundError:
    TRIAL = "demo"  # no lab data on this machine: the built-in synthetic trial
trial = load_trial(TRIAL)
print(trial.summary())

# %% [markdown]
# ## The problem: free parameters within Table 1's bounds, rig values known

# %%
options = FitOptions.quick(t_end_s=2.5) if FAST else FitOptions()
problem = make_problem(trial, options)
for name in problem.decision_names:
    print(f"{name:16s} bounds {problem.bounds(name)}")
print("noise levels (floors):", problem.sigma)

# %% [markdown]
# ## Fit, validated on the exact simulator

# %%
result = fit(problem, progress=print)
print(result.summary())

# %% [markdown]
# The fit's figure, as `etid fit` writes it to `fits/<trial>.png`: the data against the fit in
# the exact simulator (and the author's hand-tuned set, for a lab trial), with the residuals.

# %%
png = io.BytesIO()
fit_panels(result, trial).savefig(png, format="png", dpi=100)
if "ipykernel" in sys.modules:  # in a notebook: shown below the cell
    from IPython.display import Image, display

    display(Image(png.getvalue()))
else:  # run as a script: written beside it
    Path("02_fit.png").write_bytes(png.getvalue())
    print("wrote 02_fit.png")

# %% [markdown]
# Parameters that ended on a bound are evidence of a model gap (or of bounds that are too
# tight); the report names them:

# %%
print(result.at_bounds or "no parameter on a bound")
