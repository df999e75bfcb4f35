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
# # Tutorial 3: DEM to rate law
#
# granmix ships 41 snapshots of a LIGGGHTS run of the rotating drum in `examples/drum`
# (about 540 cohesive spheres of radius 2 mm, 82 of them a tracer lump, drum turning once a
# second, a snapshot every 0.1 s for 4 s). This tutorial measures the tracer clusters in
# them with `granmix particles`, fits the model's rate laws with `granmix fit`, and reads
# the verdict. No DEM code is needed.
#
# ## Copy the example data

# %%
import tempfile
from pathlib import Path

from granmix import example_data
from granmix.cli import main

work = Path(tempfile.mkdtemp())
rc = main(["example", "copy", "all", str(work)])
rc = main(["example", "list"])

# %% [markdown]
# ## From snapshots to the paper's measures
#
# For each snapshot `particles` finds the tracer clusters (touching tracers: centre distance
# below 1.05 × the sum of the radii), and the same for random relabellings of as many
# particles (a random mixture still has clusters: that is the baseline S is measured
# against). `--dt` converts timesteps to seconds.

# %%
import os

os.chdir(work)
rc = main(["particles", "drum/dump*.liggghts.gz", "--tracer-type", "2", "--dt", "2e-5",
           "-R", "10", "--seed", "1", "-o", "series.csv", "--figure", "particles.png",
           "--no-progress"])

import pandas as pd

series = pd.read_csv("series.csv", comment="#")  # line 1: the metadata that fit reads
series[["t", "n_clusters", "mean_cluster_size", "S", "scale", "lacey"]].iloc[::5]

# %%
from IPython.display import Image

Image(filename="particles.png", width=900)

# %% [markdown]
# The first snapshot is the model's θ = 0: one compact lump of 82 tracers, so
# C^(0)_0 = 1/82 (`--lump-size 82`). S rises from 0 as tracers become single, the scale of
# segregation falls as the lump breaks up. The noise is real: 82 tracers are few.
#
# ## From the measures to a rate law
#
# `fit` fits each candidate (ν, λ) of Table 1 — the time scale τ (t = τθ, in seconds
# here), α and (N−1)β — to S and the scale jointly, and ranks them by AIC and BIC next to
# a plain exponential mixing curve.

# %%
rc = main(["fit", "series.csv", "--quantity", "S,scale", "--lump-size", "82",
           "--json", "fit.json", "--plot", "fit.png"])

# %%
Image(filename="fit.png", width=900)

# %% [markdown]
# Read the table as the data say it, no more: the best case has the lowest AIC, and a case
# within ΔAIC < 2 would be *indistinguishable*. The warnings name the parameters the data
# do not determine (a relative standard error above 50 %, or a parameter at its bound), and
# the note recalls that N and β are never separately identifiable. A single DEM run of 82
# tracers tells the rate laws apart only as far as the ΔAIC column says.
#
# The same from Python: `read_series` and `fit` return a `FitReport`.

# %%
from granmix import fit as gf

report = gf.fit(gf.read_series("series.csv", "S,scale"), c00=1 / 82)
best = report.best
print(f"best: nu = {best.nu:g}, lam = {best.lam:g}")
for other in report.indistinguishable:
    print(f"indistinguishable from it: nu = {other['nu']:g}, lam = {other['lam']:g} "
          f"(dAIC = {other['delta_aic']:.2f})")
for name, est in best.params.items():
    print(f"  {name} = {est.value:.4g} ± {est.stderr:.2g}")

# %% [markdown]
# ## A curve of known truth
#
# `curve.csv` is a synthetic measurement: the model with ν = 1, λ = 0, α = 10, β = 0.05,
# N = 2, a lump of 1000 particles and τ = 2 s, with 5 % log-normal noise (the manifest says
# exactly how it was made). A fit should find the generating case and its parameters
# within their standard errors:

# %%
truth = example_data.manifest()["curve"]["truth"]
print("truth:", truth)
rep = gf.fit(gf.read_series("curve.csv", "S,scale"), c00=truth["c00"])
print(rep.to_text())

# %% [markdown]
# ## Coming: `compare`
#
# A `granmix compare` command, which will put a measured series and a fitted (or given)
# model side by side with the particle-resolved and stochastic solvers, is planned and does
# not exist yet.
