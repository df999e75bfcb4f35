r"""The run-to-run (kinetic) scatter of a finite batch, as a noise term of a fit.

A DEM lump of :math:`n_0` tracers is one realisation of a finite batch. Its measured series
scatters about the mean-field (discrete) model for two independent reasons:

* the **measurement's own noise**, the ``sigma_*`` columns of ``granmix particles``: the
  scatter of a random configuration on the same packing (:mod:`granmix.particles.noise`);
* the **kinetic scatter**: another run of the same batch breaks, erodes and re-attaches at
  other moments, so its S and its mean cluster size follow another path. For the scale of
  segregation it is by far the larger (10-700 times ``sigma_scale`` at 400 tracers; at
  ν = 0 a lump that has broken once or twice has a mean size that differs by a factor
  between runs).

Estimator
---------
The kinetic term at time t is the standard deviation over independent realisations of the
finite batch, at the data's tracer count, of the quantity as measured,

.. math::

    \sigma_\mathrm{kin}^2(t) = \mathrm{Var}_\mathrm{runs}\bigl[z(t)\bigr],\qquad
    z = 1 - S \ \text{(S)},\quad
    z = \frac{C^{(1)} + S(1-f_r)}{C^{(0)} + S(1-f_r)/m_r}\Big/ m_0 \ \text{(scale)},

with :math:`C^{(0)}`, :math:`C^{(1)}` and S of one run (counts over Ω = P, Eq. 26 holding
in every run) and the series' random baseline :math:`f_r`, :math:`m_r` where it has one
(:func:`granmix.fit.discrete_case.observed`; without one :math:`f_r = 1`, :math:`m_0 = n_0`,
and the scale is the run's mean cluster size over :math:`n_0`, the definition of
:math:`C^{avg}/C^{avg}_0`). The variance is that of the exact stochastic process whose mean
the discrete candidate fits (``method="kmc"``, :mod:`granmix.solvers.kmc`: Eqs. 3-4 and 9 of
McCoy & Madras 2005 in whole particles, one lump of :math:`n_0` at t = 0, Eq. 13), taken at
the fitted τ, α, β_eff and onset (a plug-in, or parametric-bootstrap, estimate), and
estimated from :data:`RUNS` runs with a fixed seed (common random numbers: the same
parameters give the same σ). A sample standard deviation of R runs has a relative error
of :math:`1/\sqrt{2(R-1)}`, 5 % at R = 200. A run whose clusters have all dissolved by t
has no mean cluster size and is left out of the scale's variance there (its series would
have no scale). This needs no closure: a linear-noise or compound-Poisson formula
(:math:`\mathrm{Var}(x)/N` for the mean of N cluster sizes) fails for the few clusters of a
lump that has broken once, the very case where the scatter is largest.

The two terms are independent (the relabellings of one configuration do not change its
kinetics), so each point's σ is :math:`\sqrt{\sigma_\mathrm{meas}^2 +
\sigma_\mathrm{kin}^2}`. Since :math:`\sigma_\mathrm{kin}` depends on the parameters, the
fit is two-stage (feasible weighted least squares, :func:`with_kinetic_noise`): fit with the
measurement's σ, compute the kinetic term at those estimates, fit again with the total σ.

A run's kinetic deviation persists in time (a lump that broke early stays smaller), so
those residuals are correlated over many points; the fit's covariance scale from the
residuals' lag-1 correlation (:func:`granmix.fit.uncertainty.noise_lag1`) carries part of
that, not all: see the coverage study of :mod:`granmix.fit.finite_batch`.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..model import MixingModel

#: Runs of the finite batch per kinetic term (relative error of σ_kin 1/sqrt(2(R-1)) = 5 %).
RUNS = 200
#: Seed of those runs: common random numbers, so that σ_kin is a smooth-enough,
#: reproducible function of the parameters.
SEED = 12_400


def batch_runs(nu: float, lam: float, values: dict, theta, n0: int, *, runs: int = RUNS,
               seed: int = SEED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S, C0, C1) of ``runs`` kmc runs of one lump of ``n0`` tracers at the sorted θ,
    each of shape (runs, θ)."""
    from ..solvers import solve

    model = MixingModel(alpha=values["alpha"], beta=values["beta_eff"], daughters=2, nu=nu,
                        lam=lam, c00=1.0 / n0, c10=1.0)
    r = solve(model, np.asarray(theta, dtype=float), method="kmc", particles=n0, runs=runs,
              seed=seed, workers=1, trajectories=True, progress=False)
    ds = r.trajectories
    C0, C1 = ds["C0"].values, ds["C1"].values
    return 1.0 - C1, C0, C1


def kinetic_deviations(series, nu: float, lam: float, values: dict, n0: int, *,
                       runs: int = RUNS, seed: int = SEED) -> dict[str, np.ndarray]:
    """Each of ``runs`` kmc runs' deviation from their mean, per quantity of ``series`` at
    its times, of shape (runs, times); NaN where a run has no value (a scale after its
    last cluster dissolved), so NaN for every run where none has one (module docstring).

    ``values``: tau, alpha, beta_eff and, if any, t0 (:math:`t = t_0 + \\tau\\theta`; the
    times before the onset are the initial lump, with no scatter).
    """
    from .discrete_case import observed, random_baseline

    t0 = float(values.get("t0", 0.0) or 0.0)
    theta = np.maximum(series.t - t0, 0.0) / values["tau"]
    theta_u, inv = np.unique(theta, return_inverse=True)
    if theta_u[0] > 0.0:  # the runs start at the lump (θ = 0)
        theta_u, inv = np.concatenate([[0.0], theta_u]), inv + 1
    S, C0, C1 = batch_runs(nu, lam, values, theta_u, n0, runs=runs, seed=seed)
    baseline = random_baseline(series)
    z = observed(series.quantities, S, C0, C1, n0, baseline, series.t,
                 theta_u * values["tau"] + t0)
    out = {}
    for q, v in z.items():
        if baseline is None and q == "scale":
            v = np.where(C0 > 0, v, np.nan)
        ok = np.isfinite(v)
        n_ok = ok.sum(axis=0)
        mean = np.where(ok, v, 0.0).sum(axis=0) / np.maximum(n_ok, 1)
        out[q] = (v - mean)[:, inv]
    return out


def kinetic_sd(series, nu: float, lam: float, values: dict, n0: int, *, runs: int = RUNS,
               seed: int = SEED) -> dict[str, np.ndarray]:
    """σ_kin of each quantity of ``series`` at its times (module docstring): the sample
    standard deviation of :func:`kinetic_deviations` over the runs that have a value (0
    where fewer than two have)."""
    out = {}
    for q, dev in kinetic_deviations(series, nu, lam, values, n0, runs=runs,
                                     seed=seed).items():
        ok = np.isfinite(dev)
        n_ok = ok.sum(axis=0)
        dev2 = np.where(ok, dev, 0.0) ** 2
        out[q] = np.where(n_ok >= 2, np.sqrt(dev2.sum(axis=0) / np.maximum(n_ok - 1, 1)), 0.0)
    return out


def with_kinetic_noise(series, nu: float, lam: float, values: dict, n0: int, *,
                       runs: int = RUNS, seed: int = SEED):
    """A copy of ``series`` whose σ are :math:`\\sqrt{\\sigma^2 + \\sigma_\\mathrm{kin}^2}`,
    with σ_kin of :func:`kinetic_sd` at ``values``; and the kinetic term itself.

    Returns ``(series, sd)``. The series must carry σ columns (the measurement's noise).
    """
    from .data import with_sigma

    if not series.has_sigma:
        raise ParameterError("the finite batch's kinetic noise adds to the measurement's "
                             "sigma columns; this series has none")
    sd = kinetic_sd(series, nu, lam, values, n0, runs=runs, seed=seed)
    sigma = {c.quantity: np.sqrt(c.sigma ** 2 + sd[c.quantity] ** 2) for c in series.channels}
    return with_sigma(series, sigma, f"sigma columns and the kinetic scatter of {runs} runs "
                      f"of {n0} tracers"), sd
