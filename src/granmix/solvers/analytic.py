r"""Closed-form solutions for ν = 0 and λ ∈ {0, 1} (Eqs. 28-33 of McCoy & Madras 2005).

With ν = 0, Eq. 23 is the logistic equation, independent of λ and of :math:`C^{(1)}`. With
:math:`b = (N-1)\beta` (0 without breakage; ``breakage_cluster_gain`` of
:mod:`granmix.rates`, where every rate law of the model is defined) and :math:`\alpha`
(0 without aggregation), its
solution (Eq. 30) is written as

.. math::

   C^{(0)}(\theta) = \frac{C^{(0)}_0}{e^{-b\theta} + \alpha C^{(0)}_0\,\varphi(b,\theta)},
   \qquad \varphi(b, \theta) = \frac{1 - e^{-b\theta}}{b} \;(\to \theta \text{ as } b\to 0),

which never overflows and stays finite as α → 0 or β → 0. Its integral is

.. math::

   I(\theta) = \int_0^\theta C^{(0)} = \frac{1}{\alpha}\ln\bigl(1 + \alpha E\bigr),\qquad
   E = C^{(0)}_0\,\frac{e^{b\theta}-1}{b},

evaluated in log space for large bθ and as E for α → 0.

Eq. 24 with the mass balance :math:`S = C^{(1)}_0 - C^{(1)}` (Eq. 26) reads
:math:`dC^{(1)}/d\theta = (a - C^{(1)})\,C^{(\lambda)}`, :math:`a = C^{(1)}_0 - 1`.

* λ = 0: :math:`C^{(1)} = a + e^{-I(\theta)}`; for :math:`C^{(1)}_0 = 1` this is Eq. 32,
  :math:`C^{(1)} = [1 + \alpha C^{(0)}_0(e^{b\theta}-1)/b]^{-1/\alpha}`. For
  :math:`C^{(1)}_0 < 1` the mass reaches zero at the finite dispersal time where
  :math:`I = -\ln(1 - C^{(1)}_0)`; for :math:`C^{(1)}_0 > 1` it levels off at a.
* λ = 1: the logistic equation :math:`dC^{(1)}/d\theta = (a - C^{(1)})C^{(1)}`, so

  .. math::

     C^{(1)}(\theta) = \frac{C^{(1)}_0}{e^{-a\theta} + C^{(1)}_0\,\varphi(a,\theta)},

  which is Eq. 28, :math:`1/(1+\theta)`, for :math:`C^{(1)}_0 = 1`, and Eq. 29 gives S.

With attachment switched off, :math:`dC^{(1)}/d\theta = -C^{(\lambda)}`:
:math:`C^{(1)} = C^{(1)}_0 - I` (λ = 0) or :math:`C^{(1)}_0 e^{-\theta}` (λ = 1). With
detachment off, :math:`C^{(1)}` stays at :math:`C^{(1)}_0`.

:math:`C^{(2)}` has no closed form; where requested it is integrated from its linear
equation (NOTES.md) with these closed-form coefficients, in log variables.
"""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np

from ..model import MixingModel
from ..numerics.linear_ode import ORDERS, integrate_linear_log
from ..numerics.log_moments import (  # noqa: F401 - re-exported: they were defined here
    dispersal_integral,
    log_mass_from_integral,
    mass_from_integral,
    negligible_span,
    phi,
    second_moment_log_rate,
    second_moment_terms,
)
from ..rates import breakage_cluster_gain
from ..result import DISPERSED, SUCCESS, MixingResult
from .base import Option, Solver, truncate_overflow


def log_cluster_number(model: MixingModel, theta) -> np.ndarray:
    r""":math:`\ln C^{(0)}(\theta)` for ν = 0: Eq. 30 in overflow-free form."""
    theta = np.asarray(theta, dtype=float)
    r = model.rates()
    gain, alpha, c00 = breakage_cluster_gain(r), r.alpha, r.c00
    if alpha == 0:  # C0 = c00 e^{bθ}: no aggregation balances breakage
        return math.log(c00) + gain * theta
    return math.log(c00) - np.log(np.exp(-gain * theta) + alpha * c00 * phi(gain, theta))


def cluster_number(model: MixingModel, theta) -> np.ndarray:
    r""":math:`C^{(0)}(\theta)` for ν = 0 (Eq. 30); inf past the float range when α = 0."""
    with np.errstate(over="ignore"):
        return np.exp(log_cluster_number(model, theta))


def cluster_number_integral(model: MixingModel, theta) -> np.ndarray:
    r""":math:`I(\theta) = \int_0^\theta C^{(0)}\,d\theta'` for ν = 0 (log of Eq. 32)."""
    theta = np.asarray(theta, dtype=float)
    r = model.rates()
    gain, alpha, c00 = breakage_cluster_gain(r), r.alpha, r.c00
    # log E = log c00 + log((e^{bθ} - 1)/b), computed without overflow
    with np.errstate(divide="ignore"):
        if gain == 0:
            log_e = np.log(c00) + np.log(theta)
        else:
            bt = gain * theta
            log_e = np.log(c00) - np.log(gain) + np.where(
                bt > 30, bt + np.log(-np.expm1(-np.maximum(bt, 30))),
                np.log(np.expm1(np.minimum(bt, 30))))
    if alpha == 0:  # I = E, inf past the float range
        with np.errstate(over="ignore"):
            return np.exp(log_e)
    log_ae = np.log(alpha) + log_e
    small = log_ae < 30
    ae = np.exp(np.minimum(log_ae, 30))
    # log1p(αE)/α, accurate for tiny αE (then ~ E) and for huge αE (log form)
    out = np.where(small, np.log1p(ae) / alpha,
                   (log_ae + np.log1p(np.exp(-np.maximum(log_ae, 30)))) / alpha)
    return np.where(theta == 0, 0.0, out)


def log_mass_logistic(model: MixingModel, theta) -> np.ndarray:
    r""":math:`\ln C^{(1)}(\theta)` for λ = 1 (Eq. 28 generalised to any :math:`C^{(1)}_0`)."""
    theta = np.asarray(theta, dtype=float)
    y0 = model.c10
    r = model.rates()
    if not r.detachment:
        return np.full_like(theta, math.log(y0))
    if not r.attachment:
        return math.log(y0) - theta
    c1_final = y0 - 1.0
    if c1_final >= 0:
        return math.log(y0) - np.log(np.exp(-c1_final * theta) + y0 * phi(c1_final, theta))
    # a < 0: C1 = y0 e^{aθ} / (1 + (y0/|a|)(1 - e^{aθ})), no overflow
    decay = -c1_final
    return math.log(y0) - decay * theta - np.log1p((y0 / decay) * (-np.expm1(-decay * theta)))


def mass_logistic(model: MixingModel, theta) -> np.ndarray:
    r""":math:`C^{(1)}(\theta)` for λ = 1 (Eqs. 28, 29 for :math:`C^{(1)}_0 = 1`)."""
    return np.exp(log_mass_logistic(model, theta))


def log_mass(model: MixingModel, theta) -> np.ndarray:
    r""":math:`\ln C^{(1)}(\theta)` for ν = 0, λ ∈ {0, 1}: Eq. 32 or Eq. 28, generalised."""
    if model.lam == 1:
        return log_mass_logistic(model, theta)
    return log_mass_from_integral(model, cluster_number_integral(model, theta))


def dispersal_time(model: MixingModel) -> float | None:
    r"""Finite θ where :math:`C^{(1)} = 0` (ν = 0, λ = 0), inverting :math:`I(\theta) = I_d`."""
    i_d = dispersal_integral(model)
    if i_d is None:
        return None
    r = model.rates()
    alpha, gain, c00 = r.alpha, breakage_cluster_gain(r), r.c00
    try:
        e = math.expm1(alpha * i_d) / alpha if alpha > 0 else i_d  # E at dispersal
    except OverflowError:  # e^{α I_d} beyond the float range: dispersal never comes
        return math.inf
    if math.isinf(e):
        return math.inf
    x = e / c00  # (e^{bθ} - 1)/b
    return math.log1p(gain * x) / gain if gain > 0 else x


class AnalyticSolver(Solver):
    """Closed forms of Eqs. 28-32 for ν = 0, λ ∈ {0, 1}, with C2 from its linear equation."""

    name = "analytic"
    options = {
        "second_moment": Option(True, "also compute C2 (no closed form: integrated from its "
                                      "linear equation with the closed-form C0, C1)",
                                kind="bool"),
        "rtol": Option(1e-13, "relative tolerance of the C2 integration", kind="float",
                       low=2.3e-14, high=1e-2),
    }

    def supports(self, model: MixingModel) -> str | None:
        if model.nu != 0:
            return f"closed forms need nu = 0 (got nu = {model.nu:g}); use moments or qmom"
        if model.lam not in (0.0, 1.0):
            return (f"closed forms need lam in {{0, 1}} (got lam = {model.lam:g}); "
                    "use qmom for fractional exponents")
        return None

    def _solve(self, model, theta, second_moment, rtol):
        C0 = cluster_number(model, theta)
        status, message = SUCCESS, "closed form (Eqs. 28-32)"
        C1 = np.exp(log_mass(model, theta))
        t_disp = dispersal_time(model) if model.lam == 0 else None
        if t_disp is not None and math.isfinite(t_disp):
            gone = theta >= t_disp
            C0, C1 = np.where(gone, 0.0, C0), np.where(gone, 0.0, C1)
            if np.any(gone):
                status = DISPERSED
                message = f"cluster mass reached zero at theta = {t_disp:.12g}"
        else:
            t_disp = None
        fields = truncate_overflow(dict(theta=theta, C0=C0, C1=C1, status=status,
                                        message=message))
        counters = {}
        if second_moment:
            fields["C2"], counters = second_moment_linear(model, fields["theta"], t_disp, rtol)
        horizon = horizon_closed_form(model, fields["theta"], t_disp)
        if horizon is not None:  # else: from the rows, as for every result
            fields["validity_horizon"] = horizon
        return MixingResult(**fields, model=model, method=self.name, dispersal_time=t_disp,
                            settings={"second_moment": second_moment, "rtol": rtol},
                            counters=counters)


def second_moment_linear(model, theta, t_disp, rtol):
    """Integrate ln C2 (Eq. 19 made dimensionless, NOTES.md) with the closed-form C0, C1 of
    Eqs. 28-32 (ν = 0); zero after dispersal. The equation is linear in C2 given C0 and C1:
    :func:`granmix.numerics.linear_ode.integrate_linear_log` solves it by pieces, and LSODA
    only where those cannot vouch for ``rtol``."""
    t_end = float(theta[-1]) if t_disp is None else min(float(theta[-1]), t_disp)
    log_c20 = 2.0 * math.log(model.c10) - math.log(model.c00)  # C1_0^2 may underflow
    c20 = math.exp(log_c20) if log_c20 < 709.0 else math.inf
    out = np.zeros_like(theta)
    if t_end <= 0:
        out[theta == 0] = c20
        return out, {"nfev_C2": 0}

    def rhs(t, w):
        return [second_moment_log_rate(model, log_cluster_number(model, t),
                                       log_mass(model, t), w[0])]

    def terms(t, log_c2):
        return second_moment_terms(model, log_cluster_number(model, t), log_mass(model, t),
                                   log_c2)

    inside = theta <= t_end
    if negligible_span(t_end, rhs(0.0, [log_c20])):
        out[inside] = c20  # C2 is constant to rounding over a span of θ ~ 1e-300
        return out, {"nfev_C2": 1}
    # C2 is linear given the closed-form C0, C1: by pieces with numpy alone, and with LSODA
    # (scipy.integrate) only where the pieces cannot vouch for rtol
    log_c2, pieces = integrate_linear_log(terms, log_c20, theta[inside], rtol)
    nfev = pieces * sum(ORDERS)
    if log_c2 is None:
        log_c2, nfev = bounded_lsoda(rhs, t_end, log_c20, theta[inside], rtol)
    with np.errstate(over="ignore", under="ignore"):
        out[inside] = np.exp(log_c2)
    out[theta == 0] = c20
    if np.isnan(out).any():
        reached = float(theta[inside][np.isnan(out[inside])][0])
        warnings.warn(f"C2 left out: its integration stopped after {C2_MAX_STEPS} steps "
                      f"before theta = {reached:.6g} (a grid reaching far past the dynamics)",
                      UserWarning, stacklevel=2)
        return None, {"nfev_C2": nfev}
    if t_disp is not None:
        out[theta >= t_disp] = 0.0
    return out, {"nfev_C2": nfev}


#: Most LSODA steps of the C2 integration; beyond them C2 is reported missing (NaN).
C2_MAX_STEPS = 5_000


def bounded_lsoda(rhs, t_end: float, y0: float, t_eval, rtol: float):
    """Integrate the scalar ``rhs`` with LSODA for at most :data:`C2_MAX_STEPS` steps.

    Returns (values at ``t_eval``, NaN past where it stopped; number of evaluations). A
    stationary solution far in θ (θ ~ 1e50) costs too many steps at rtol ~ 1e-13; the
    bound turns that hang into missing values with a warning.
    """
    from scipy.integrate import LSODA

    t_eval = np.asarray(t_eval, dtype=float)
    out = np.full(t_eval.size, np.nan)
    solver = LSODA(rhs, 0.0, [y0], t_end, rtol=rtol, atol=rtol)
    j = 0
    while j < t_eval.size and t_eval[j] <= 0.0:
        out[j] = y0
        j += 1
    for _ in range(C2_MAX_STEPS):
        if solver.status != "running" or j >= t_eval.size:
            break
        solver.step()
        if solver.status == "failed":
            break
        dense = solver.dense_output()
        k = j + int(np.searchsorted(t_eval[j:], solver.t, side="right"))
        if k > j:
            out[j:k] = dense(t_eval[j:k])[0]
            j = k
    return out, int(solver.nfev)


#: Cavg = 1 counts as crossed once ln(C1/C0) is below -HORIZON_SLACK: a start at C1 = C0 to
#: rounding is not yet below one particle per cluster (the moment ODEs' event has the margin).
HORIZON_SLACK = 1e-12
#: Points per decade of the horizon's own search grid (see :func:`horizon_closed_form`).
HORIZON_POINTS_PER_DECADE = 40


def horizon_closed_form(model: MixingModel, theta, t_disp) -> float | None:
    """First θ where C^avg = C1/C0 falls below one (the validity horizon, C1 = C0 of
    Eqs. 28-30), refined by Brent's method.

    The sign of ln(C1/C0) is checked at the grid's points and on a geometric grid of its own
    (:data:`HORIZON_POINTS_PER_DECADE`, from 1e-15 of the grid's end, or 1e-12 if that is
    smaller), so that the horizon does not depend on the grid: a dip below one between two
    grid points, or a start at C^avg_0 = 1 that rises first, is found as the moment ODEs'
    event detection finds it.
    """
    def gap(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return log_mass(model, t) - log_cluster_number(model, t) + HORIZON_SLACK

    def mass_at(t):
        return float(np.exp(log_mass(model, np.atleast_1d(float(t)))[0]))

    t_hi = float(theta[-1]) if t_disp is None else min(float(theta[-1]), t_disp)
    own = np.empty(0)
    lo = max(min(t_hi * 1e-15, 1e-12), sys.float_info.min)
    if lo < t_hi:
        own = np.geomspace(lo, t_hi, int(HORIZON_POINTS_PER_DECADE * math.log10(t_hi / lo)) + 2)
    pts = np.unique(np.concatenate([[0.0], theta[theta < t_hi], own[own < t_hi], [t_hi]]))
    with np.errstate(invalid="ignore"):
        vals = gap(pts)
    neg = np.nonzero(vals < 0)[0]
    if neg.size == 0:
        return None
    k = int(neg[0])
    if k == 0:
        return 0.0
    from scipy.optimize import brentq  # only where there is a crossing to refine

    lo, hi = pts[k - 1], pts[k]
    if not np.isfinite(vals[k]):  # mass gone at hi (dispersal): C1 - C0 changes sign
        return float(brentq(lambda t: float(mass_at(t) - np.exp(log_cluster_number(model, t))),
                            lo, hi, xtol=1e-13, rtol=1e-14))
    return float(brentq(lambda t: gap(t)[0], lo, hi, xtol=1e-13, rtol=1e-14))
