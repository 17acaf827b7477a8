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
# # Tuning by hand, live, in the notebook
#
# The page of `etid tune` displays in a cell: the seed's six panels with the data, one slider
# per free and nuisance parameter, the RMSE read-out and the §5 guide. Every slider move
# re-runs the exact simulator. It needs the `tune` extra (`pip install -e '.[tune]'`) and a
# live kernel: the panels talk to the kernel, so they stay live only while it runs.
#
# The trial is `tube1_t4` (the seed's "Tube 1, Trial 2") when the lab's data are found, else
# the built-in `demo`.

# %%
import panel as pn

from etid.tune import EtidError, TuneApp

pn.extension()
try:
    app = TuneApp.open(trial="tube1_t4")
except EtidError:  # the lab's data are not here
    app = TuneApp.open(trial="demo")
app.view()

# %% [markdown]
# The same object answers from code, as the sliders would: move a parameter, read the
# RMSE (as `etid fit` scores it: pressure kPa, flow L/min, length mm, speed mm/s).

# %%
before = dict(app.run.rmse)
app.set_values(PBA_static=app.values["PBA_static"] + 1500.0)
{k: (round(before[k], 3), round(v, 3)) for k, v in app.run.rmse.items()}

# %% [markdown]
# "Save" writes the values as an etid parameter set, which `--params` loads back:
# `app.save("my_tuned.toml")`, then `etid tune --trial tube1_t4 --params my_tuned.toml`.
