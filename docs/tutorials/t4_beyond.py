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
# # Tutorial 4: beyond the paper
#
# The paper's moment equations close only for ν, λ ∈ {0, 1}, treat cluster mass as
# continuous, and describe an infinite batch. granmix lifts each restriction with a solver
# of its own. All four share `granmix.solve(model, theta, method=...)` and return the same
# `MixingResult`.
#
# ## λ = 2/3 by the quadrature method of moments
#
# Detachment at the cluster surface (λ = 2/3) needs the fractional moment C^(2/3), which the
# integer moments do not determine. `method="qmom"` (chosen by `auto`) rebuilds a K-node
# Gauss quadrature from 2K moments at every step.

# %%
import warnings

import numpy as np
from tqdm import TqdmWarning

import granmix

# progress bars: text ones on this page (a notebook with ipywidgets draws widgets)
warnings.filterwarnings("ignore", category=TqdmWarning)

theta = granmix.theta_grid(1e4, 60, log=True, theta_min=1e-2)
surface = granmix.MixingModel(nu=0, lam=2 / 3, alpha=10, beta=0.05, c00=1e-4)
q = granmix.solve(surface, theta)
print("method:", q.method, "| status:", q.status)
print(q.message)
print(f"stopped at theta = {q.stopped_at}, horizon = {q.horizon}")
q.to_dataframe()[["theta", "C0", "C1", "Cavg", "C1_err"]].iloc[::8]

# %% [markdown]
# The solve stops at its horizon (the message says which limit came first), and `C1_err`
# — the difference from a K+1-node solve — tells the size of the quadrature error. λ = 2/3
# lies between λ = 0 and λ = 1, as it should:

# %%
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(5.5, 3.6), constrained_layout=True)
for lam, style in ((0, "-"), (2 / 3, "--"), (1, ":")):
    r = granmix.solve(granmix.MixingModel(nu=0, lam=lam, alpha=10, beta=0.05), theta)
    pos = r.theta > 0
    ax.loglog(r.theta[pos], r.C1[pos], style, label=f"λ = {lam:.3g} ({r.method})")
ax.set_xlabel("θ")
ax.set_ylabel("intensity of segregation $C^{(1)}$")
ax.set_ylim(1e-6, 2)
ax.legend();

# %% [markdown]
# ## Whole particles: the particle-resolved model
#
# `method="discrete"` solves the integer-size counterpart of Eqs. 3-4: clusters of i ≥ 2
# whole particles. A smaller lump (100 particles, C^(0)_0 = 0.01) keeps it quick.

# %%
lump100 = granmix.MixingModel(nu=1, lam=0, alpha=10, beta=0.05, c00=0.01)
grid = granmix.theta_grid(1e3, 40, log=True, theta_min=1e-2)
mom = granmix.solve(lump100, grid, method="moments")
disc = granmix.solve(lump100, grid, method="discrete")
print(f"moment model: horizon theta = {mom.horizon:.4g}; "
      f"discrete: mass defect {disc.counters['mass_defect']:.1e}")
i = np.searchsorted(grid, [1, 10, 100, 1000])
import pandas as pd

pd.DataFrame({"theta": grid[i], "C0 moments": mom.C0[i], "C0 discrete": disc.C0[i],
              "Cavg moments": mom.Cavg[i], "Cavg discrete": disc.Cavg[i]})

# %% [markdown]
# The two agree early, part while clusters are still large (breakage into parts of one
# particle, which are free particles, not clusters; and pairs that dissolve), and
# the discrete mean cluster size never falls below two particles, where the moment
# model's falls below one.
#
# ## A finite batch: exact stochastic simulation
#
# `method="kmc"` simulates P tracer particles event by event (Gillespie). The ensemble mean
# approaches the particle-resolved model as the batch grows; one run's spread falls as
# P^(-1/2). (The first call compiles the event loop with numba, a few seconds.)

# %%
batch = granmix.solve(lump100, grid, method="kmc", particles=2000, runs=20, seed=1,
                      trajectories=True)
from granmix.plotting.kmc import plot_ensemble

fig = plot_ensemble(batch, reference=disc)

# %% [markdown]
# ## Where the moment model stops being valid
#
# Every result carries its **validity horizon** (C^avg < 1 particle). For the paper's four
# integer cases at the base parameters:

# %%
for nu in (0, 1):
    for lam in (0, 1):
        m = granmix.MixingModel(nu=nu, lam=lam, alpha=10, beta=0.05)
        r = granmix.solve(m, granmix.theta_grid(1e4, 200, log=True, theta_min=1e-2))
        print(f"ν = {nu}, λ = {lam}: horizon θ = {r.horizon:.4g}, S there = "
              f"{np.interp(r.horizon, r.theta, r.S):.4f}")

# %% [markdown]
# The horizon is an upper bound on where to trust the moment model, not the whole story:
# the particle-resolved model parts from it (1 % in C^(0)) far earlier, while clusters
# still hold tens to thousands of particles — see the study `python -m
# granmix.studies.discrete_vs_moments` and the table in the
# [distribution command's page](../commands/distribution.md). Use the moment model for S
# and C^(1) while clusters are large, and the discrete or kmc solvers when the number of
# clusters matters or the lump is small.
