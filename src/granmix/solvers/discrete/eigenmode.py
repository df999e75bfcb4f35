r"""The late decay of a dispersing system: its leading eigenmode, followed in closed form.

Once the clusters have nearly all broken up, the cluster number :math:`C^{(0)}` is so small
that aggregation no longer acts (its rate per cluster is :math:`2\alpha C^{(0)}`) and the
free particles hold nearly all the mass, :math:`S \to C^{(1)}_0` (Eq. 26). The right side of
the discrete Eqs. 3-4 and 9 is then :math:`dC/d\theta = L\,C`, with :math:`L` the operator of
detachment, attachment at :math:`S = C^{(1)}_0` and breakage (degree-one homogeneous in C:
the limited transfers of wide sections scale with C). After the faster modes have died out
the distribution is the leading eigenvector :math:`v_1` of :math:`L`:

.. math::

   C(\theta) = c_1\,v_1\,e^{\lambda_1(\theta - \theta_*)},

an exponential decay at :math:`\lambda_1 < 0` with a plateau in :math:`C^{avg}`. Following it
with the stiff integrator would take hundreds of steps per decade of :math:`C^{(0)}` at a
tolerance that must shrink with it; this closed form is exact for the discretised operator.

:func:`leading_mode` switches only when the state itself shows that it may: the rates it
has now are those of :math:`L` (aggregation and the missing free particles are negligible)
and the state is :math:`c_1 v_1` up to a small remainder, both to ``tol`` in the weighted
sums :math:`\sum_k x_k^p\,|\cdot|` for p = 0 and 2 (which bound the errors of C0, C1, C2).
The eigenpair comes from inverse iteration with the LU of :math:`L - \sigma I`, shifted to
the decay rate the state shows; the amplitude :math:`c_1` from the left eigenvector. A
leading mode that carries mass to the top of the grid is not isolated (ν = 0, λ = 1: it
moves with the top) and is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Share of the eigenvector's mass in the top octave of the grid above which the mode is
#: taken as not isolated (it would move with the top of the grid).
TOP_SHARE = 1e-9
#: Inverse iterations at most, and their convergence (relative, max norm).
ITERATIONS = 40
CONVERGED = 1e-13


@dataclass(frozen=True)
class Eigenmode:
    """The decay :math:`C(\\theta) = C_* e^{\\lambda_1(\\theta - \\theta_*)}` from θ* on."""

    theta0: float
    rate: float
    C: np.ndarray
    S: float

    def at(self, theta: float, pivots: np.ndarray):
        """(C, S) at ``theta`` >= θ*; S by the mass balance (Eq. 26)."""
        C = self.C * np.exp(self.rate * (theta - self.theta0))
        return C, self.S + float((self.C - C) @ pivots)


def _weighted(v, weights):
    return [float(w @ np.abs(v)) for w in weights]


def _small(residual, C, weights, scale):
    """True when sum w |residual| <= scale * sum w C for every weight."""
    return all(r <= scale * c for r, c in zip(_weighted(residual, weights),
                                               _weighted(C, weights), strict=True))


def _inverse_iteration(lu, start, trans=0):
    from scipy import linalg  # here, not at import: the CLI starts without scipy

    v = start / np.abs(start).max()
    for _ in range(ITERATIONS):
        new = linalg.lu_solve(lu, v, trans=trans, check_finite=False)
        new /= new[np.argmax(np.abs(new))]
        if np.max(np.abs(new - v)) <= CONVERGED:
            return new
        v = new
    return None


def leading_mode(system, t: float, y: np.ndarray, tol: float) -> Eigenmode | None:
    """The leading eigenmode that the state ``y`` at θ = ``t`` has reached, or None.

    ``tol`` bounds, relative to each of :math:`\\sum_k x_k^p C_k` (p = 0, 2), both the
    rates the closed form leaves out (aggregation, S below C1_0) over the decay rate, and
    the part of the state outside the leading mode.
    """
    C, S = y[:-1], float(y[-1])
    x = system.x
    weights = (np.ones_like(x), x * x)
    # values below zero are integration noise at the absolute tolerance: they must be small
    if not _small(np.minimum(C, 0.0), np.maximum(C, 0.0), weights, tol):
        return None
    C = np.maximum(C, 0.0)
    C0 = float(C.sum())
    if not C0 > 0.0:
        return None
    y = np.append(C, S)
    f = system.rhs(t, y)[:-1]
    rate = float(f.sum()) / C0
    # cheap first look: the state already decays as one exponential (to 10 tol)
    if not rate < 0.0 or not _small(f - rate * C, C, weights, 10.0 * tol * -rate):
        return None
    S_inf = S + float(C @ x)
    L = system.jac(t, np.append(C, S_inf), aggregation=False)[:-1, :-1]
    if not _small(f - L @ C, C, weights, tol * -rate):
        return None  # aggregation or the missing free particles still matter
    from scipy import linalg

    lu = linalg.lu_factor(L - rate * np.eye(x.size), check_finite=False)
    v = _inverse_iteration(lu, C)
    u = _inverse_iteration(lu, np.ones_like(C), trans=1)
    if v is None or u is None or v.min() < -1e-12:
        return None
    v = np.maximum(v, 0.0)
    lam = float((L @ v).sum() / v.sum())
    if not lam < 0.0 or np.max(np.abs(L @ v - lam * v)) > 1e-9 * -lam:
        return None
    top = x > x[-1] / 2.0
    if float(v[top] @ x[top]) > TOP_SHARE * float(v @ x):
        return None  # the mode sits at the top of the grid: not isolated
    c1 = float(u @ C) / float(u @ v)
    if not c1 > 0.0 or not _small(C - c1 * v, C, weights, tol):
        return None
    return Eigenmode(float(t), lam, c1 * v, S)
