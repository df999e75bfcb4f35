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
# # Tutorial 2: from a real mixer to the model, in physical units
#
# The model's dimensionless numbers hide the units a process engineer works in. Eq. 22
# (corrected, see [Theory](../theory.md#dimensionless-form)) links them:
#
# $$\theta = t\,\kappa_d x_m^\lambda,\quad \alpha = \frac{k_a}{\kappa_g x_m^\lambda},\quad
# \beta = \frac{\kappa_b x_m^{\nu-\lambda}}{\kappa_d},\quad
# C^{(n)} = \frac{c^{(n)}}{m^{(0)}_f x_m^n},\quad m^{(0)}_f = \kappa_d/\kappa_g.$$
#
# `granmix.physical.mixer` takes the quantities one measures — particle size and density,
# the tracer lump, the bed volume and the four rate coefficients, all in SI units — and
# builds a `DimensionalModel`; `granmix.solve(model, t=seconds)` solves it against seconds.
#
# ## A drum of glass beads
#
# 2 mm glass beads (2500 kg/m³) fill 20 litres; a lump of 10⁴ coloured beads is added.
# With λ = 0 (loose particles) a cluster sheds particles at κ_d = 0.3 per second, breaks
# at κ_b = 0.015 per second (ν = 0) and clusters meet at k_a = 6·10⁻⁶ m³/s per cluster
# concentration.

# %%
import numpy as np

import granmix
from granmix import physical

drum = physical.mixer(particle_diameter=2e-3, particle_density=2500, lump_size=1e4,
                      bulk_volume=0.02, kappa_d=0.3, kappa_b=0.015, k_a=6e-6, nu=0, lam=0)
print(f"particle mass x_m = {drum.x_m:.4g} kg")
print(f"kappa_g (from the bed volume, so that C1_0 = 1) = {drum.kappa_g:.4g} m^3/s")
print("dimensionless:", drum.to_dimensionless().describe())
print(f"one unit of theta is {1 / drum.rate_scale:.4g} s")

# %% [markdown]
# These inputs give the paper's base case: α = 10, β = 0.05, C^(0)_0 = 10⁻⁴. `kappa_g` was
# not given: `mixer` sets it so that the final free-particle concentration κ_d/κ_g equals
# the tracer concentration (every tracer free at full mixing, C^(1)_0 = 1 as in the paper).
#
# Now solve on a grid of seconds. The result carries `t` [s], the cluster number
# concentration `c0` [1/m³], the cluster mass concentration `c1` [kg/m³] and the free
# tracer particles `m0` [1/m³] beside the
# dimensionless columns.

# %%
t = physical.time_grid(6000, 60, log=True, t_min=1)
res = granmix.solve(drum, t=t)
df = res.to_dataframe()
df[["t", "theta", "S", "Cavg", "c0", "c1"]].iloc[::8]

# %%
from granmix.metrics import mixing_time

theta99 = mixing_time(res, S=0.99)
print(f"S reaches 0.99 at theta = {theta99:.4g}, t = {drum.time(theta99):.4g} s "
      f"({drum.time(theta99) / 60:.3g} min)")
print(f"validity horizon (mean cluster below one bead): t = {drum.time(res.horizon):.4g} s")

# %%
import matplotlib.pyplot as plt

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
ax1.semilogx(df["t"], df["S"])
ax1.axvline(drum.time(res.horizon), color="0.5", ls=":", label="validity horizon")
ax1.set_xlabel("time t [s]")
ax1.set_ylabel("mixing effectiveness S")
ax1.legend()
ax2.loglog(df["t"], df["Cavg"])
ax2.axhline(1, color="0.5", ls=":")
ax2.set_xlabel("time t [s]")
ax2.set_ylabel("mean tracer cluster size [beads]")
fig.suptitle("A 20-litre drum of 2 mm glass beads, lump of 10⁴ tracers");

# %% [markdown]
# Mixing is almost complete (S = 0.99) within the validity horizon here; past the horizon
# the continuous model would describe clusters lighter than one bead.
#
# ## Check: the SI solve is the dimensionless solve
#
# Solving the dimensionless model on θ = t κ_d x_m^λ gives the same numbers.

# %%
ref = granmix.solve(drum.to_dimensionless(), t * drum.rate_scale)
print("largest relative difference in C1:",
      f"{np.max(np.abs(res.C1 - ref.C1) / np.maximum(ref.C1, 1e-300)):.1e}")

# %% [markdown]
# ## The trap: inputs that make S meaningless
#
# Give κ_g by hand, inconsistent with the bed: say κ_g = 2.4·10⁻¹⁰ m³/s. Then
# κ_d/κ_g is 2500 times the tracer concentration, C^(1)_0 = 4·10⁻⁴, and
# S = C^(1)_0 − C^(1) can never exceed 4·10⁻⁴. granmix warns and says why:

# %%
import warnings

bad = physical.mixer(particle_diameter=2e-3, particle_density=2500, lump_size=1e4,
                     bulk_volume=0.02, kappa_d=0.3, kappa_b=0.015, k_a=6e-6, kappa_g=2.4e-10)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    r_bad = granmix.solve(bad, t=t)
for w in caught:
    print(f"{w.category.__name__}: {w.message}")
print("largest S:", r_bad.S.max())

# %% [markdown]
# ## The same from the command line
#
# `granmix solve --physical` takes the SI inputs and a grid of seconds (`--t` or
# `--t-max`); the CSV starts with `t`:

# %%
from granmix.cli import main

rc = main(["solve", "--physical", "--particle-diameter", "2e-3", "--particle-density", "2500",
      "--lump-size", "1e4", "--bulk-volume", "0.02", "--kappa-d", "0.3", "--kappa-b", "0.015",
      "--k-a", "6e-6", "--t", "0,60,600,3000"])

# %% [markdown]
# ## And back: physical coefficients for a dimensionless case
#
# `dimensional_from` inverts Eq. 22: choose the bead mass, the detachment coefficient (the
# time scale) and the final free-particle concentration; it returns the coefficients that
# give a dimensionless model — here λ = 2/3, detachment at the cluster surface, whose κ_d
# is in 1/(s kg^{2/3}).

# %%
surface = granmix.MixingModel(nu=0, lam=2 / 3, alpha=10, beta=0.05, c00=1e-4)
coeffs = physical.dimensional_from(surface, x_m=drum.x_m, kappa_d=50.0,
                                   free_particles_final=5e5)
print(coeffs)
r23 = granmix.solve(coeffs, t=[0, 1, 10, 100])
print("t [s]:", r23.extra["t"], " S:", np.round(r23.S, 4), " method:", r23.method)
