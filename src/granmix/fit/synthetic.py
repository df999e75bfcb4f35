"""Synthetic measured curves from the model, for checking a fit's design and the fitter.

Two noise models:

* ``noise``: multiplicative (log-normal), :math:`z_\\mathrm{obs} = z\\,e^{s\\epsilon}`, a
  relative error of size s (for the log objective);
* ``sigma`` (with ``rho``): additive Gaussian noise of standard deviation σ per quantity,
  correlated in time as an AR(1) process of lag-1 correlation ρ (unit marginal variance,
  :math:`\\epsilon_i = \\rho\\epsilon_{i-1} + \\sqrt{1-\\rho^2}\\eta_i`), the σ written as the
  series' sigma columns: the noise of a DEM series (:data:`DRUM_NOISE`).
"""

from __future__ import annotations

import numpy as np

from ..model import MixingModel
from ..solvers import solve
from .cases import method_for, solver_options
from .data import model_value, series_from_arrays

#: Noise of a drum series at a lump of 400: the example drum (examples/drum, 4 revolutions,
#: 82 tracers, 12 relabellings) has median sigma_S 0.14 and sigma_scale 0.0045 in the
#: columns of ``granmix particles``; sigma_S is scaled to 400 tracers by sqrt(82/400)
#: (binomial-like sampling) and sigma_scale by (82/400)^1.5 (the mean cluster size's
#: scatter over the lump size m0 = n); rho is the lag-1 correlation of the residuals of the
#: best fit of S (``granmix fit series.csv --quantity S``).
DRUM_NOISE = {"sigma": {"S": 0.063, "intensity": 0.063, "scale": 0.0004}, "rho": 0.42}


def ar1_noise(rng, n: int, rho: float) -> np.ndarray:
    """n standard normal values correlated as AR(1) with lag-1 correlation ``rho``."""
    e = rng.standard_normal(n)
    out = np.empty(n)
    out[0] = e[0]
    c = np.sqrt(1.0 - rho * rho)
    for i in range(1, n):
        out[i] = rho * out[i - 1] + c * e[i]
    return out


def synthetic_series(nu: float, lam: float, *, tau: float, alpha: float, beta_eff: float,
                     c00: float, t, quantities=("S",), noise: float = 0.0, seed=None,
                     rtol: float = 1e-12, sigma: dict | None = None, rho: float = 0.0,
                     t0: float = 0.0):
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
    sigma : dict, optional
        Absolute standard deviation per quantity: additive AR(1) noise of lag-1 ``rho``,
        and the series carries these σ.
    t0 : float
        Onset: the model starts at t0 (t = t0 + τθ).
    """
    model = MixingModel(alpha=alpha, beta=beta_eff, daughters=2, nu=nu, lam=lam, c00=c00,
                        c10=1.0)
    method = method_for(nu, lam)
    opts = solver_options(method, rtol)
    t = np.asarray(t, dtype=float)
    res = solve(model, np.maximum(t - t0, 0.0) / tau, method=method, **opts)
    if len(res.theta) < t.size:
        raise ValueError(f"the solver stopped at theta = {res.stopped_at}; shorten t")
    rng = np.random.default_rng(seed)
    values, sig = {}, {}
    for q in quantities:
        z = np.asarray(model_value(q, res), dtype=float)
        if noise:
            z = z * np.exp(noise * rng.standard_normal(z.size))
        if sigma is not None:
            sig[q] = np.full(z.size, float(sigma[q]))
            z = z + sig[q] * ar1_noise(rng, z.size, rho)
        values[q] = 1.0 - z if q == "S" else z
    return series_from_arrays(t, values, sig or None, source=f"synthetic {nu:g}:{lam:g}",
                              objective="linear" if sigma is not None else "log")


#: The paper's base case (α = 10, N = 2, β = 0.05, C0_0 = 1e-4), with τ = 2 time units.
BASE_TRUTH = {"tau": 2.0, "alpha": 10.0, "beta_eff": 0.05, "c00": 1e-4}
#: Default design: 100 times from θ = 0.5 to 500, before the validity horizon.
BASE_TIMES = np.geomspace(1.0, 1000.0, 100)


def coverage_study(nu: float, lam: float, *, trials: int = 50, noise: float = 0.05,
                   quantities=("S", "scale"), truth=None, t=None, seed: int = 0,
                   rtol: float = 1e-9, progress: bool | None = None) -> dict:
    """How often the true values lie within 2 standard errors, over seeded noisy trials.

    Each trial draws :func:`synthetic_series` with relative noise ``noise`` and fits the
    generating case alone (:func:`granmix.fit.fit_case`).

    Returns
    -------
    dict
        ``coverage`` (fraction of trials within 2 se, per parameter), ``trials``,
        ``z_scores`` (per parameter, (estimate - truth)/se per trial) and ``seconds``.
    """
    import time

    from tqdm.auto import tqdm

    from .core import fit_case

    truth = dict(BASE_TRUTH if truth is None else truth)
    t = BASE_TIMES if t is None else np.asarray(t, dtype=float)
    inside: dict[str, list[bool]] = {}
    zs: dict[str, list[float]] = {}
    t0 = time.perf_counter()
    bar = tqdm(range(trials), desc=f"coverage {nu:g}:{lam:g}", leave=False,
               disable=None if progress is None else not progress)
    for k in bar:
        s = synthetic_series(nu, lam, t=t, quantities=quantities, noise=noise,
                             seed=seed + k, **truth)
        f = fit_case(s, nu, lam, c00=truth["c00"], rtol=rtol)
        for name, est in f.params.items():
            z = (est.value - truth[name]) / est.stderr if est.stderr > 0 else np.inf
            zs.setdefault(name, []).append(float(z))
            inside.setdefault(name, []).append(bool(abs(z) <= 2.0))
    return {"coverage": {n: float(np.mean(v)) for n, v in inside.items()}, "trials": trials,
            "z_scores": zs, "seconds": time.perf_counter() - t0}
