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
# # Tutorial 5: a parameter map, locally and on a Dask cluster
#
# How does the mixing time depend on breakage and aggregation? `parameter_map` evaluates a
# set of measures — the mixing time (θ where S reaches 0.99), the validity horizon, the
# final intensity and scale of segregation, the maximum of C^(0), the tail slope of
# C^(1) — at every point of a grid of any model parameters, and returns an
# `xarray.Dataset`.

# %%
import warnings

import numpy as np
from tqdm import TqdmWarning

import granmix

# progress bars: text ones on this page (a notebook with ipywidgets draws widgets)
warnings.filterwarnings("ignore", category=TqdmWarning)
from granmix.sweep import parameter_map

base = granmix.MixingModel(nu=0, lam=0, alpha=10, beta=0.05, daughters=2, c00=1e-4)
axes = {"beta": np.geomspace(0.01, 0.25, 6), "alpha": np.geomspace(1, 1000, 5)}
ds = parameter_map(base, axes, theta_max=1e5, points=200, scheduler="serial",
                   progress=False)
ds

# %%
ds["mixing_time"].to_pandas().round(1)

# %% [markdown]
# NaN marks a mixing time not reached within θ_max. For ν = λ = 0, once C^(0) has settled,
# the intensity of segregation decays exponentially with rate (N−1)β/α (Table 1), so for
# large α the mixing time should scale as α/β. Check it on the map: the ratio of
# neighbouring cells against the ratio of α/β.

# %%
mt = ds["mixing_time"]
a_ratio = float(axes["alpha"][3] / axes["alpha"][2])
print(f"alpha x {a_ratio:.3g}: mixing time x",
      np.round((mt.isel(alpha=3) / mt.isel(alpha=2)).values, 2))
b_ratio = float(axes["beta"][1] / axes["beta"][0])
print(f"beta x {b_ratio:.3g}: mixing time x",
      np.round((mt.isel(beta=0) / mt.isel(beta=1)).values, 2))

# %% [markdown]
# For α ≥ 30 the mixing time follows α/β closely; at α = 1 it grows more slowly, because
# the lump's own break-up, not the exponential tail, sets the time there.

# %%
from granmix.plotting.sweep import plot_map

fig = plot_map(ds, measures=("mixing_time", "horizon"))

# %% [markdown]
# ## The same map on a Dask cluster
#
# `scheduler` picks where the points run: `"serial"`, `"processes"` (all local cores, the
# default), `"dask"` (a local Dask cluster), or the address of a running Dask scheduler.
# The numbers do not depend on where they ran. Here a small local cluster stands in for a
# remote one — give its address exactly as you would a remote scheduler's:

# %%
from distributed import LocalCluster

with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                  dashboard_address=None) as cluster:
    on_dask = parameter_map(base, axes, theta_max=1e5, points=200,
                            scheduler=cluster.scheduler_address, progress=False)
print("scheduler address was", cluster.scheduler_address)
print("identical to the serial map:",
      bool(np.array_equal(on_dask["mixing_time"].values, ds["mixing_time"].values,
                          equal_nan=True)))

# %% [markdown]
# On a real cluster: start `dask scheduler` on one machine and `dask worker
# tcp://scheduler-host:8786` on each of the others (with granmix installed), then
#
# ```python
# ds = parameter_map(base, axes, scheduler="tcp://scheduler-host:8786")
# ```
#
# or from the shell `granmix map --axis beta=0.01:0.25:6:log --axis alpha=1:1000:5:log
# --scheduler tcp://scheduler-host:8786 -o map.nc`.
