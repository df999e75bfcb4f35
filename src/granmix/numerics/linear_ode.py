r"""A positive solution of a scalar linear ODE, :math:`y' = k(t)\,y + s(t)`, by pieces.

Over each piece :math:`[a, b]` the solution is exact in structure (variation of constants):

.. math::

   \frac{y(b)}{y(a)} = e^{K(a, b)} + \int_a^b e^{K(t, b)}\,\frac{s(t)}{y(a)}\,dt,
   \qquad K(t, b) = \int_t^b k,

with both integrals taken by a Gauss-Legendre rule on the piece (:math:`K(t_i, b)` at the
rule's nodes by the rule's own integration matrix, which is exact for polynomials of its
degree). Two rules of different order give each piece's error estimate; a piece is shortened
until they agree to ``rtol`` and rounding cannot spoil that, and lengthened after a piece that
passes. The solution is carried as :math:`\ln y`, so that it may span hundreds of decades.
Only numpy is needed, which keeps the closed-form solve with C2 (``granmix solve``) quick to
start. A piece must also resolve what it integrates (:math:`|k|h` at most
:data:`MAX_KH`, the source changing little between nodes), else both rules could miss a
boundary layer alike. Where the rules cannot vouch for ``rtol`` (a stiff problem, a piece that
never passes, a non-finite or non-positive value, too many pieces) the result is ``None`` and
the caller integrates otherwise.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

#: Orders of the two Gauss-Legendre rules whose difference estimates a piece's error.
ORDERS = (14, 22)
#: Largest :math:`|k|\,h` of a piece, and largest change of the source between neighbouring
#: nodes of the finer rule relative to its largest value: a piece must resolve what it
#: integrates, or the two rules could agree on the same wrong value.
MAX_KH = 4.0
MAX_SOURCE_STEP = 0.1
#: Pieces (accepted or not) allowed per output time, besides a fixed number.
PIECES_PER_POINT, PIECES_FIXED = 10, 100


@cache
def rule(m: int):
    r"""Nodes and weights of the ``m``-point Gauss-Legendre rule on [0, 1], and its integration
    matrix ``B``: :math:`\int_{x_i}^1 p = \sum_j B_{ij}\,p(x_j)` for polynomials p of degree
    below m."""
    from numpy.polynomial import legendre

    u, w = legendre.leggauss(m)
    coeff = np.linalg.inv(legendre.legvander(u, m - 1))  # column j: the Lagrange basis L_j
    anti = legendre.legint(coeff, axis=0)  # antiderivatives in u = 2x - 1
    at_one = legendre.legval(1.0, anti)
    at_nodes = legendre.legval(u, anti).T  # [i, j]: the antiderivative of L_j at u_i
    return (u + 1) / 2, w / 2, (at_one[None, :] - at_nodes) / 2


def _piece(terms, a: float, h: float, log_y: float, m: int):
    """y(a + h)/y(a) by the m-point rule, the sum of the magnitudes that made it, and whether
    the piece resolves k and s (:data:`MAX_KH`, :data:`MAX_SOURCE_STEP`)."""
    x, w, integ = rule(m)
    k, s = terms(a + h * x, log_y)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        k_tb = h * (integ @ k)
        k_ab = h * float(w @ k)
        parts = h * w * np.exp(k_tb) * s
        first = math.exp(k_ab) if k_ab < 709.0 else math.inf
        top = float(np.max(np.abs(s)))
        resolved = (h * float(np.max(np.abs(k))) <= MAX_KH
                    and float(np.max(np.abs(np.diff(s)), initial=0.0)) <= MAX_SOURCE_STEP * top)
        return first + float(parts.sum()), first + float(np.abs(parts).sum()), resolved


def integrate_linear_log(terms, log_y0: float, t_eval, rtol: float):
    r""":math:`\ln y` at ``t_eval`` (ascending, from t = 0) of :math:`y' = k y + s`,
    :math:`y(0) = e^{\text{log\_y0}}`, or None if the rules cannot vouch for ``rtol``
    within :data:`PIECES_PER_POINT` pieces per output time (a stiff problem: LSODA's).

    ``terms(t, log_y)`` returns the arrays :math:`k(t)` and :math:`s(t)/e^{\text{log\_y}}`
    over the times ``t``. Also returns the number of pieces tried.
    """
    t_eval = np.asarray(t_eval, dtype=float)
    out = np.empty(t_eval.size)
    budget = PIECES_FIXED + PIECES_PER_POINT * t_eval.size
    t_end = float(t_eval[-1]) if t_eval.size else 0.0
    if t_end > 0:  # |k| h <= MAX_KH alone would take more pieces than allowed
        probe = np.concatenate([[0.0], np.geomspace(min(1e-12, t_end), t_end, 32)])
        k, _ = terms(probe, log_y0)
        k = np.abs(k)
        if not float(np.sum((k[1:] + k[:-1]) / 2 * np.diff(probe))) / MAX_KH < budget / 2:
            return None, 0
    low, high = ORDERS
    t, log_y, h, tried = 0.0, float(log_y0), math.inf, 0
    for j, target in enumerate(t_eval):
        while t < target:
            step = min(h, target - t)
            tried += 1
            if tried > budget or not step > 1e-300 * max(target, 1.0):
                return None, tried
            coarse, _, _ = _piece(terms, t, step, log_y, low)
            fine, scale, resolved = _piece(terms, t, step, log_y, high)
            ok = (resolved and math.isfinite(fine) and fine > 0 and math.isfinite(scale)
                  and abs(fine - coarse) <= rtol * fine
                  and 64 * np.finfo(float).eps * scale <= rtol * fine)
            if not ok:
                h = step / 4
                continue
            log_y += math.log(fine)
            t = t + step if step < target - t else float(target)
            h = step * (4.0 if abs(fine - coarse) <= 1e-3 * rtol * fine else 2.0)
        out[j] = log_y
    return out, tried
