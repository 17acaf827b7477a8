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
# # Identifiability of one trial
#
# Which parameters does a trial pin down, to what interval, and which trade off against
# which? From a saved fit: the likelihood on the exact simulator (Gaussian, one noise level
# per signal), the correction for residuals correlated in time (effective sample size), the
# local picture (Fisher information, correlations, sloppy directions) and the profile
# likelihoods with their 95 % intervals and verdicts. With `ETID_FAST=1` (the test suite) the
# demo trial is fitted on a short window and two parameters are profiled with few points.

# %%
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from etid import paths
from etid.errors import DataNotFoundError
from etid.fitting.fit import fit
from etid.fitting.options import FitOptions
from etid.fitting.problem import make_problem, problem_from_result
from etid.fitting.result import FitResult
from etid.identify import noise
from etid.identify.likelihood import Likelihood
from etid.identify.result import IdentifyOptions
from etid.identify.run import identify, summary, trade_offs
from etid.report.figures.identify import correlation_figure, profiles_figure
from etid.trials import load_trial

FAST = bool(os.environ.get("ETID_FAST"))
try:
    paths.data_dir()
    TRIAL = "demo" if FAST else "tube1_t4"
except DataNotFoundError:
    TRIAL = "demo"  # no lab data on this machine: the built-in synthetic trial
trial = load_trial(TRIAL)
saved = paths.fits_dir() / f"{TRIAL}.json"
if saved.is_file() and not FAST:
    result = FitResult.load(saved)
else:
    options = (
        FitOptions.quick(t_end_s=3.0, n_screen=16, n_starts=1, polish=False, n_burst_starts=0)
        if FAST
        else FitOptions()
    )
    result = fit(make_problem(trial, options))
print(result.summary())

# %% [markdown]
# ## The residuals are correlated in time
#
# The χ² of the fit counts every sample as independent. Its residuals (in units of each
# signal's noise level) drift slowly: their integrated autocorrelation time τ says how many
# samples make one independent piece of information.

# %%
problem = problem_from_result(result, trial)
lik = Likelihood(problem)
blocks = lik.blocks(result.values)
nc = noise.correction(blocks)
fig, ax = plt.subplots(figsize=(7, 3))
for s, r in blocks.items():
    r = r - r.mean()
    acf = np.correlate(r, r, "full")[len(r) - 1 :] / np.dot(r, r)
    ax.plot(acf[:60], label=f"{s}: τ = {nc.tau[s]:.1f}")
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("lag [samples]")
ax.set_ylabel("autocorrelation")
ax.legend()
display(fig)  # noqa: F821 - provided by IPython
print(nc.to_dict())

# %% [markdown]
# ## Profiles, intervals and verdicts

# %%
if FAST:
    id_options = IdentifyOptions.quick(params=("Psource", "Lmax"), max_points=2)
else:
    id_options = IdentifyOptions()
res = identify(result, trial, id_options, jobs=1 if FAST else None, progress=False, say=print)
print(summary(res))

# %%
paths_written = profiles_figure(res, "profiles") + correlation_figure(res, "correlation")
print(paths_written)

# %% [markdown]
# The trade-offs: what moves most along each profile (in fractions of its bound range).

# %%
for name, moves in trade_offs(res).items():
    print(name, ", ".join(f"{o} {m:.2f}" for o, m in moves))

# %% [markdown]
# In the demo's 3 s window the tip never reaches the end stop, so Lmax is not identified:
# the data cannot say where the stop is.

# %%
print({row["name"]: row["verdict"] for row in res.parameters()})
