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
# `fit` fits each candidate rate law — the four integer cases (ν, λ) of Table 1, in the
# paper's moment model and in the particle-resolved (discrete) model — to the measured S,
# with the time scale τ (t = t0 + τθ, in seconds here), α, (N−1)β and an onset t0, and ranks
# them by QAIC (AIC allowing for the noise's correlation in time) next to a plain
# exponential mixing curve. A series of `granmix particles`
# needs no option: the lump size (82) and the noise of S (the `sigma_S` column) come from
# the file. This fit takes about half a minute.

# %%
rc = main(["fit", "series.csv", "--json", "fit.json", "--plot", "fit.png"])

# %%
Image(filename="fit.png", width=900)

# %% [markdown]
# ## Reading the verdict
#
# The `verdict` line answers the first question — does the best candidate describe the data
# within their noise? — from χ² against the `sigma_S` of the series (p ≥ 0.01). The second
# question, *which* rate law, is answered only as far as the ΔQAIC column allows: every case
# within ΔQAIC ≤ 2 of the best is listed as indistinguishable from it, and the warnings name
# the parameters the data do not determine. The JSON holds the same, for a script:

# %%
import json

report = json.loads(Path("fit.json").read_text())
print("best:", report["best"]["label"], "| within its noise:", report["within_noise"])
print("verdict:", report["verdict"])
print("indistinguishable from it:", [c["label"] for c in report["indistinguishable"]])
print("chi2/dof of each candidate:",
      {c["label"]: round(c["chi2_dof"], 3) for c in report["cases"]})

# %% [markdown]
# Two caveats come with these numbers. First, a χ²/dof well below 1 means `sigma_S` is
# generous for this lump (before full mixing the sampling noise of S is overestimated), so
# "within its noise" is then a weak statement. Second, S alone from one run of 82 tracers
# cannot separate the λ = 1 cases from each other (Eq. 28: C^(1) = 1/(1 + θ) whatever ν)
# nor from a delayed exponential. Adding the scale of segregation (`--quantity S,scale`)
# does not rescue it: `sigma_scale` is the scatter of one random configuration, far below
# the run-to-run scatter of a real drum, and no candidate then fits within the noise (the
# README's `granmix fit` section shows that output). Replicate runs measure the real
# scatter: that is what `compare`, below, works with.
#
# ## A curve of known truth
#
# `curve.csv` is a synthetic measurement: the model with ν = 1, λ = 0, α = 10, β = 0.05,
# N = 2, a lump of 1000 particles and τ = 2 s, with 5 % log-normal noise on 1 − S and on
# the scale (the manifest says exactly how it was made). Log-normal noise is Gaussian in
# ln(1 − S) and ln(scale), so the log-space objective is its likelihood. The fit should find
# the generating case, and its 95 % intervals should hold the truth:

# %%
from granmix import fit as gf

truth = example_data.manifest()["curve"]["truth"]
rep = gf.fit(gf.read_series("curve.csv", "S,scale", objective="log"), c00=truth["c00"],
             progress=False)
runner_up = rep.ranked[1]
print(f"best: nu = {rep.best.nu:g}, lam = {rep.best.lam:g} (truth: nu = {truth['nu']:g}, "
      f"lam = {truth['lam']:g}); next: {runner_up.label}, "
      f"dQAIC = {rep.delta_aic(runner_up):.1f}")
true_values = {"tau": truth["tau"], "alpha": truth["alpha"],
               "beta_eff": (truth["daughters"] - 1) * truth["beta"]}
for name, est in rep.best.params.items():
    lo, hi = (float("nan") if v is None else v for v in est.ci95)
    inside = lo <= true_values[name] <= hi
    print(f"  {name:8s} = {est.value:.4g} ± {est.stderr:.2g}, 95 % [{lo:.4g}, {hi:.4g}]; "
          f"truth {true_values[name]:g} is {'inside' if inside else 'OUTSIDE'}")

# %% [markdown]
# With the default linear objective, which weights S and the scale by one noise level
# each, the same data give the same case and τ, but intervals several times wider: the late,
# small values of 1 − S then carry little weight. Without σ columns the noise is estimated
# from the residuals, and the verdict says that no goodness-of-fit test is then possible: a
# measured curve should come with its σ.
#
# ## Two conditions: `compare`
#
# Does cohesion change how fast the lump mixes? The example data hold the `granmix
# particles` series of four drums of `examples/drum/run_replicates.py`: two cohesive
# (cohesion energy density 6e4 J/m³) and two dry, each pair differing only in the seed with
# which the bulk was poured, 4 revolutions each. `compare` fits each group jointly over its
# replicates (shared rates, an onset and a lump per series), then all four with shared
# rates, and reports the likelihood-ratio `p_same`, the ratios of τ, α and β_eff with 95 %
# intervals, and the model-free mixing times t50 and t90 of each group (isotonic
# regression). With replicates, the test and every interval take the replicate run as the
# unit: how much one condition's drums differ from each other is the yardstick for how much
# the two conditions differ.

# %%
reps = sorted(Path("replicates").glob("*.csv"))
cohesive = [str(p) for p in reps if p.name.startswith("cohesive")]
dry = [str(p) for p in reps if p.name.startswith("dry")]
rc = main(["compare", "--group", "cohesive", *cohesive, "--group", "dry", *dry,
           "--quantity", "S", "--cases", "0:0,0:1", "--bootstrap", "200", "--seed", "1",
           "--json", "compare.json", "--plot", "compare.png"])

# %%
Image(filename="compare.png", width=900)

# %% [markdown]
# Read `p_same` first: a small value (below 0.05) says the two conditions do not share one
# set of rates; a large one says these replicates cannot tell them apart, which with two
# drums per condition is not the same as "they mix alike". With the onsets fixed the test
# keeps its 5 % level (94 % of same-rate trials of simulated 400-tracer runs gave p ≥ 0.05);
# with each series' onset fitted, as here, it takes a conservative correction (96 %). With
# few replicates it has little power: a 30 % difference in τ was found in about a third of
# the trials with three drums per condition (28 % with the onsets fitted; the warning on
# stderr says so when p_same does not reject). The ratios' intervals say how large a
# difference the data still allow, and t50 and t90 say it without any rate law.
#
# Where the onsets are fixed (`--onset 0`: the lump starts each run at t = 0) and the lump
# size is known, `p_same` is instead the test with the finite batch's own kinetic
# covariance: the kmc model of a lump of that many tracers says how much one run scatters
# and for how long, so three replicates no longer have to estimate their noise themselves
# (the table's second line keeps the replicate test beside it). It has more power: with
# three simulated 400-tracer runs per condition its test of τ alone found a 30 % difference
# in 84 % of trials at both cases 0:0 and 0:1 where a run's noise is its own kinetic
# scatter, and in 68 % with the drum's larger measurement noise (90 % with five drums per
# condition). Below its tests it
# prints the τ ratio it would find in 80 % of such experiments with your series' noise:
# smaller differences can hide behind a p above 0.05. Here the onsets are fitted (these
# drums' lumps start to break 0.6-0.9 s in), so the table says why it was not run.
