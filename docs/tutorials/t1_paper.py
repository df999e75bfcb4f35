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
# # Tutorial 1: the paper in 10 minutes
#
# McCoy & Madras (2005) describe a lump of tracer particles mixing into a bulk of identical
# particles. Clusters lose single particles (detachment, rate $\propto x^\lambda$), take them
# up again (attachment), break into $N$ fragments (rate $\propto x^\nu$) and aggregate. In
# dimensionless form (Eq. 22) the model has five parameters: $\alpha$ (aggregation),
# $\beta$ (breakage), $N$, and the mass exponents $\nu$ and $\lambda$, plus the initial
# cluster number $C^{(0)}_0 = 1/(\text{tracer particles in the lump})$.
#
# This tutorial solves the paper's base case, plots it, and checks the four cases of
# Table 1 against the equations. Everything below runs in a few seconds.

# %%
import numpy as np

import granmix
from granmix.metrics import TABLE1, measure_law

model = granmix.MixingModel(nu=0, lam=0, alpha=10, beta=0.05, daughters=2, c00=1e-4)
theta = granmix.theta_grid(1e4, 80, log=True, theta_min=1e-3)
result = granmix.solve(model, theta)
print("method:", result.method, "| status:", result.status)
print(f"validity horizon: theta = {result.horizon:.4g}")
result.to_dataframe().iloc[::10]

# %% [markdown]
# `method="auto"` took the closed forms, Eqs. 30 and 32. The **validity horizon** is where
# the mean cluster size $C^{avg}$ falls below one particle: past it the continuous model
# describes clusters lighter than a particle (see [Theory](../theory.md#the-validity-horizon)).
#
# Check the closed form against the equation it solves: Eq. 32 for $C^{(1)}$ when
# $\nu = \lambda = 0$, written out by hand here.

# %%
b = (model.daughters - 1) * model.beta
eq32 = (model.c00 * (np.expm1(b * theta)) * model.alpha / b + 1) ** (-1 / model.alpha)
print("largest relative difference from Eq. 32:",
      f"{np.max(np.abs(result.C1 - eq32) / eq32):.2e}")

# %% [markdown]
# `plot()` returns a matplotlib Figure: $C^{(0)}$, $C^{avg}/C^{avg}_0$ and $C^{(1)}$ on log
# axes, with a dot at the horizon.

# %%
fig = result.plot(label="ν = λ = 0")

# %% [markdown]
# ## The four cases of Table 1
#
# Table 1 gives the long-time laws for $\nu, \lambda \in \{0, 1\}$. We solve each case by
# the moment ODEs far past its horizon and measure the law's exponent, rate or limit over
# $\theta \in [10^4, 10^5]$ — the same measurement `granmix paper` makes (with a longer
# window for the power laws).

# %%
rows = []
window = (1e4, 1e5)
grid = np.concatenate([[0.0], np.geomspace(1e-2, 1e5, 300)])
for (nu, lam), laws in TABLE1.items():
    case = granmix.MixingModel(nu=nu, lam=lam, alpha=10, beta=0.05, daughters=2, c00=1e-4)
    res = granmix.solve(case, grid, method="moments")
    cols = res.columns()
    for q, law in laws.items():
        measured = measure_law(law, res.theta, cols[q], *window)
        rows.append((f"ν={nu:g}, λ={lam:g}", q, law.text, law.kind, law.value, measured,
                     res.horizon))

import pandas as pd

table = pd.DataFrame(rows, columns=["case", "quantity", "Table 1", "kind", "theory",
                                    "measured", "horizon θ"])
table

# %% [markdown]
# The exponents and rates agree with Table 1 (to a few thousandths for the power laws over
# this one decade; `granmix paper` fits $[10^4, 10^6]$ and gets within 0.002). Note the
# horizon column: every law is reached only **far past** the validity horizon, where the
# continuous model no longer describes whole particles. Table 1 is a property of the
# equations, not necessarily of a real mixer.
#
# ## λ = 1: mixing independent of everything but time
#
# Eq. 28 says $C^{(1)} = 1/(1+\theta)$ whatever $\nu$, $\alpha$, $\beta$ and $N$:

# %%
for nu, alpha, beta, n in [(0, 10, 0.05, 2), (1, 1000, 0.25, 8), (1, 0.01, 0.01, 3)]:
    m = granmix.MixingModel(nu=nu, lam=1, alpha=alpha, beta=beta, daughters=n)
    r = granmix.solve(m, [0, 1, 10, 100])
    print(f"ν={nu}, α={alpha}, β={beta}, N={n}: C1 =", np.round(r.C1, 10),
          " 1/(1+θ) =", np.round(1 / (1 + r.theta), 10))

# %% [markdown]
# ## All the paper's figures
#
# `granmix paper --out results/paper` recomputes every panel of Figures 2-6, Table 1 and
# the checks of the text's claims (about 10 s); the [Paper reproduction](../paper.md) page
# shows what this site's build computed. One figure, without the claims checks:

# %%
import tempfile
from pathlib import Path

from IPython.display import Image

from granmix.cli import main

out = Path(tempfile.mkdtemp())
main(["paper", "--out", str(out), "--figures", "fig4", "--no-checks", "--no-svg", "--quiet"])
Image(filename=str(out / "fig4.png"))
