"""Synthetic measured curves from the model, for checking a fit's design and the fitter.

The noise is multiplicative (log-normal): :math:`z_\\mathrm{obs} = z\\,e^{\\sigma\\epsilon}`
with :math:`\\epsilon \\sim N(0, 1)`, i.e. a relative error of size σ on the intensity
1 − S, the scale of segregation and the cluster number, the space the fit works in.
"""

from __future__ import annotations

import numpy as np

from ..model import MixingModel
from ..solvers import solve
from .cases import method_for
from .data import model_value, series_from_arrays


def synthetic_series(nu: float, lam: float, *, tau: float, alpha: float, beta_eff: float,
                     c00: float, t, quantities=("S",), noise: float = 0.0, seed=None,
                     rtol: float = 1e-12):
    """A :class:`~granmix.fit.data.MeasuredSeries` of the model with relative noise ``noise``.

    Parameters
    ----------
    nu, lam, tau, alpha, beta_eff, c00 : float
        The generating case and its parameters (N = 2, beta = beta_eff, C1_0 = 1).
    t : array_like
        Measurement times (θ = t/τ).
    quantities : sequence of str
        Among S, intensity, scale, clusters.
    noise : float
        Relative (log-normal) noise level; 0 for exact data.
    seed : int or numpy Generator, optional
    rtol : float
        Tolerance of the solver (moment ODEs, QMOM) generating the data.
    """
    model = MixingModel(alpha=alpha, beta=beta_eff, daughters=2, nu=nu, lam=lam, c00=c00,
                        c10=1.0)
    method = method_for(nu, lam)
    opts = {"second_moment": False} if method == "analytic" else {"rtol": rtol, "atol": rtol}
    t = np.asarray(t, dtype=float)
    res = solve(model, t / tau, method=method, **opts)
    if len(res.theta) < t.size:
        raise ValueError(f"the solver stopped at theta = {res.stopped_at}; shorten t")
    rng = np.random.default_rng(seed)
    values = {}
    for q in quantities:
        z = np.asarray(model_value(q, res), dtype=float)
        if noise:
            z = z * np.exp(noise * rng.standard_normal(z.size))
        values[q] = 1.0 - z if q == "S" else z
    return series_from_arrays(t, values, source=f"synthetic {nu:g}:{lam:g}")
