r"""Moment variables in log space, shared by the closed forms and the moment ODEs.

The moments of McCoy & Madras (2005) span hundreds of decades (C0 grows as e^{bθ} without
aggregation; C1 decays as e^{-I}), so :mod:`granmix.solvers.analytic` and
:mod:`granmix.solvers.moments` carry them as logarithms, or — for λ = 0 — through the
integral :math:`I = \int_0^\theta C^{(0)}\,d\theta'`, of which :math:`C^{(1)}` is an exact
function (Eq. 24 with Eq. 26: :math:`d\ln(C^{(1)} - a)/d\theta = -C^{(0)}`,
:math:`a = C^{(1)}_0 - 1`; Eq. 32 for :math:`C^{(1)}_0 = 1`). This module holds those
variables and the log-space rate of :math:`C^{(2)}` (Eq. 19 made dimensionless, NOTES.md),
written once for both.
"""

from __future__ import annotations

import math

import numpy as np

from .. import rates
from ..model import MixingModel
from ..rates import aggregation_rate, attachment_rate, detachment_rate


def phi(rate: float, theta: np.ndarray) -> np.ndarray:
    r""":math:`\varphi(r,\theta) = (1 - e^{-r\theta})/r`, equal to θ at r = 0."""
    theta = np.asarray(theta, dtype=float)
    if rate == 0:
        return theta.copy()
    return -np.expm1(-rate * theta) / rate


def dispersal_integral(model: MixingModel) -> float | None:
    r"""Value of :math:`I = \int C^{(0)}` at which :math:`C^{(1)}` reaches 0 (λ = 0), or None
    (:func:`granmix.rates.dispersal_integral`)."""
    return rates.dispersal_integral(model.rates())


def log_mass_from_integral(model: MixingModel, integral) -> np.ndarray:
    r""":math:`\ln C^{(1)}` for λ = 0 as a function of :math:`I = \int C^{(0)}`.

    :math:`C^{(1)} = a + e^{-I}` with attachment, :math:`a = C^{(1)}_0 - 1` (so
    :math:`\ln C^{(1)} = -I` exactly for :math:`C^{(1)}_0 = 1`), written near dispersal
    (a < 0) as
    :math:`(1 - C^{(1)}_0)\,\mathrm{expm1}(I_d - I)` to keep its accuracy;
    :math:`C^{(1)}_0 - I` without attachment; :math:`C^{(1)}_0` without detachment.
    -inf once the mass is gone.
    """
    integral = np.asarray(integral, dtype=float)
    r = model.rates()
    with np.errstate(divide="ignore"):
        if not r.detachment:
            return np.full_like(integral, math.log(model.c10))
        if not r.attachment:
            return np.log(np.maximum(model.c10 - integral, 0.0))
        c1_final = model.c10 - 1.0
        if c1_final == 0:
            return -integral
        if c1_final < 0:
            i_d = dispersal_integral(model)
            return math.log1p(-model.c10) + np.log(np.expm1(np.maximum(i_d - integral, 0.0)))
        return np.log(c1_final + np.exp(-integral))


def mass_from_integral(model: MixingModel, integral) -> np.ndarray:
    r""":math:`C^{(1)}` for λ = 0 from :math:`I = \int C^{(0)}` (:func:`log_mass_from_integral`)."""
    return np.exp(log_mass_from_integral(model, integral))


def second_moment_terms(model: MixingModel, log_c0, log_c1, log_c2):
    r"""The ν = 0 equation of :math:`C^{(2)}` as :math:`dC^{(2)}/d\theta = k\,C^{(2)} + s`:
    returns :math:`k` and :math:`s/C^{(2)}`, from the logs of the moments.

    .. math::

       \frac{dC^{(2)}}{d\theta} = a_t S\,(2C^{(1+\lambda)} + C^{(\lambda)})
         + d_t (C^{(\lambda)} - 2C^{(1+\lambda)}) + 2\alpha (C^{(1)})^2
         + \beta (g(2) - 1) C^{(2)}

    (Eq. 19 made dimensionless, NOTES.md; :math:`a_t`, :math:`d_t` are 1 or 0 as attachment
    and detachment are on). For λ = 0 every transfer term is a source and
    :math:`k = \beta(g(2) - 1)`; for λ = 1, :math:`C^{(1+\lambda)} = C^{(2)}` and
    :math:`k = \beta(g(2) - 1) + 2(a_t S - d_t)`. Each source term is divided by
    :math:`C^{(2)}` in log space, so that it stays finite when the moments underflow.
    """
    r = model.rates()
    kb = r.beta * (model.g(2) - 1.0)
    with np.errstate(over="ignore", under="ignore"):
        S = model.c10 - np.exp(log_c1)
        att = attachment_rate(r, 1.0, S)  # S C^(λ) per unit C^(λ)
        det = detachment_rate(r, 1.0)
        agg = aggregation_rate(r) * np.exp(2 * log_c1 - log_c2)
        if model.lam == 0:  # C^(λ) = C0, C^(1+λ) = C1
            k = np.full(np.shape(S), kb)
            s = ((att + det) * np.exp(log_c0 - log_c2) + 2 * (att - det) * np.exp(log_c1 - log_c2)
                 + agg)
        else:  # λ = 1: C^(λ) = C1, C^(1+λ) = C2
            k = 2 * (att - det) + kb
            s = (att + det) * np.exp(log_c1 - log_c2) + agg
    return k, s


def second_moment_log_rate(model: MixingModel, log_c0, log_c1, log_c2):
    r""":math:`d\ln C^{(2)}/d\theta` for ν = 0, from the logs of the moments: :math:`k + s/C^{(2)}`
    of :func:`second_moment_terms` (Eq. 19 made dimensionless, NOTES.md)."""
    k, s = second_moment_terms(model, log_c0, log_c1, log_c2)
    return s + k


def negligible_span(t_end: float, rates) -> bool:
    """Whether a span ``[0, t_end]`` is too short for log-moments changing at ``rates`` to
    move off their initial values (θ below 1e-250 and a change under 1e-30)."""
    rate = float(np.max(np.abs(np.asarray(rates, dtype=float)), initial=0.0))
    return t_end < 1e-250 and not t_end * rate >= 1e-30
