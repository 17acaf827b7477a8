# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 01 — The lab's recordings
#
# The fifteen runs of `experiments/trials.toml`: nine eversion trials of May 2024 (three
# tubes, high reel inertia), three eversion trials of 23 July 2024 (tube 1, low inertia,
# medium friction) and three fills of the closed vessel (no eversion). Each is read with
# `etid.trials.load_trial` and validated on loading; the data are tidy SI columns.
#
# The flow is shown **as logged**: the May files read about ten times low (the author's
# "10x flow rate hack"); the fits estimate the sensor gain instead of rescaling.
#
# Run it as a notebook (`jupytext --to ipynb --execute notebooks/01_trials.py`, or open it in
# JupyterLab with jupytext) or as a script (`python notebooks/01_trials.py`, which writes the
# figure to `01_trials.png` in the working directory). It needs the lab's data
# (`etid data fetch`).

# %%
import sys

import matplotlib.pyplot as plt
import numpy as np

from etid import trials
from etid.constants import FLOW, L_REEL, M3_S_PER_LPM, P_GAUGE, T

table = trials.trials_table()
print(table.to_string(index=False))

# %%
loaded = {tid: trials.load_trial(tid) for tid in table["id"]}
for trial in loaded.values():
    t = trial.data[T]
    print(
        f"{trial.id:14s} {trial.info.hash}  {len(t):5d} samples  {trial.t_end_s:6.2f} s  "
        f"P max {trial.data[P_GAUGE].max() / 1e3:5.1f} kPa  "
        f"flow max {trial.data[FLOW].max() / M3_S_PER_LPM:6.2f} L/min (as logged)"
    )

# %%
print(loaded["tube1_t4"].summary())

# %% [markdown]
# Pressure (kPa gauge), flow (L/min as logged) and reel length (mm) against time, all
# trials overlaid: May 2024 in blue shades, July 2024 eversion in orange shades, July
# fixed-volume fills dotted in green shades.

# %%
groups = {
    "May 2024 eversion": (
        [tr for tr in loaded.values() if tr.info.campaign == "2024-05"],
        plt.cm.Blues,
        "-",
    ),
    "Jul 2024 eversion": (
        [
            tr
            for tr in loaded.values()
            if tr.info.campaign == "2024-07-23" and tr.info.kind == "eversion"
        ],
        plt.cm.Oranges,
        "-",
    ),
    "Jul 2024 fixed volume": (
        [tr for tr in loaded.values() if tr.info.kind == "fixed-volume"],
        plt.cm.Greens,
        ":",
    ),
}

fig, axes = plt.subplots(3, 1, figsize=(10, 11), sharex=True, layout="constrained")
for label, (members, cmap, style) in groups.items():
    shades = cmap(np.linspace(0.45, 0.95, len(members)))
    for trial, color in zip(members, shades, strict=True):
        d = trial.data
        name = f"{trial.id} ({label})"
        axes[0].plot(d[T], d[P_GAUGE] / 1e3, style, color=color, lw=1.2, label=name)
        axes[1].plot(d[T], d[FLOW] / M3_S_PER_LPM, style, color=color, lw=1.2)
        axes[2].plot(d[T], d[L_REEL] * 1e3, style, color=color, lw=1.2)
axes[0].set_ylabel("pressure [kPa gauge]")
axes[1].set_ylabel("flow [L/min, as logged]")
axes[1].set_yscale("symlog", linthresh=1.0)
axes[2].set_ylabel("reel length [mm]")
axes[2].set_xlabel("t [s]")
for ax in axes:
    ax.grid(True, alpha=0.3)
fig.legend(fontsize=7, ncol=3, loc="outside lower center")
_title = fig.suptitle("The lab's 15 recordings (flow as logged: May reads ~10x low)")
if "ipykernel" not in sys.modules:  # run as a script: nothing is shown, so save it
    fig.savefig("01_trials.png", dpi=100)
    print("wrote 01_trials.png")
