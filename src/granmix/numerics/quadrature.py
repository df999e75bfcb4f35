r"""Gauss quadrature from moments: Wheeler's algorithm with a noise-aware node count.

Given the moments :math:`m_0, \dots, m_{2K-1}` of a non-negative measure, Wheeler's
algorithm (Wheeler 1974; Marchisio & Fox 2005, J. Aerosol Sci. 36:43) computes the
recurrence coefficients :math:`a_0..a_{K-1}` and :math:`b_1..b_{K-1}` of the measure's
orthogonal polynomials, :math:`p_{k+1}(x) = (x - a_k)p_k(x) - b_k p_{k-1}(x)`. The K Gauss
nodes are the eigenvalues of the Jacobi matrix (diagonal :math:`a_k`, off-diagonal
:math:`\sqrt{b_k}`) and the weights :math:`m_0 v_{0i}^2` come from its first eigenvector
components (Golub & Welsch 1969).

Realizability
-------------
The moments belong to a measure on :math:`[0, \infty)` with at least K points of support
exactly when every :math:`b_k > 0` and every Gauss node is > 0 (the Hankel matrices of
:math:`m_{i+j}` and :math:`m_{i+j+1}` are then positive definite). Two things can go wrong:

* **degenerate**: :math:`b_k` is zero to within the noise of the moments (a measure with
  fewer than K points, such as the single cluster size of Eq. 13). Then only the first k
  nodes are used: they reproduce :math:`m_0..m_{2k-1}` exactly. The noise is bounded by a
  running error bound: the same recursion run on absolute values, times the relative
  error ``delta`` of the moments;
* **unrealizable**: some :math:`b_k` is clearly negative (beyond 100 times that noise and
  beyond 1e-6 of its scale), or a node is negative
  (or within 10 ``delta`` times the mean of zero, where the moments cannot tell it from a
  negative one). No distribution on sizes >= 0 has these moments.

The moments passed in should be scaled to O(1) (mean size 1): the caller divides by
:math:`m_0 s^n` with s the mean size, so moments spanning :math:`10^{\pm 40}` are handled.

The compiled right side of the QMOM equations (:func:`qmom_rates`, documented in
:mod:`granmix.solvers.qmom`) lives here too: numba's cache keys each function on its own
file's contents, so a compiled caller in another module would keep a stale copy of these
functions after they change. All functions are compiled with numba (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..rates import attachment_rate, detachment_rate, enable_numba, from_array

enable_numba()

#: Largest |ln C^(n)| of a QMOM state before it counts as overflowing.
LOG_LIMIT = 690.0
#: A quadrature node lighter than this many particles has reached zero size. The continuous
#: model lets detachment push mass to sizes <= 0; a node approaching 0 does so
#: asymptotically in the moment representation, and without this floor the integrator would
#: crawl towards the boundary of realizability instead of stopping there.
ZERO_SIZE = 1e-6

#: ``flag`` values returned by :func:`gauss_from_moments`.
REALIZABLE = 0
NEGATIVE_B = 1
NEGATIVE_NODE = 2
NOT_FINITE = 3


@numba.njit(cache=True)
def wheeler(m, k_max, delta, k_trusted=1):
    """Recurrence coefficients of the moments ``m[0..2*k_max-1]``.

    Parameters
    ----------
    m : ndarray
        Moments, ``len(m) >= 2 * k_max``, m[0] > 0.
    k_max : int
        Largest number of nodes wanted.
    delta : float
        Relative error of the moments; :math:`b_k` within the propagated noise counts as 0.
    k_trusted : int
        Node count already established: for k < k_trusted any :math:`b_k > 0` is kept; the
        noise threshold decides only whether more nodes are supported (see
        :mod:`granmix.solvers.qmom`).

    Returns
    -------
    a, b : ndarray
        ``a[0..k-1]``, ``b[1..k-1]`` (``b[0]`` is m[0]).
    k : int
        Number of nodes the moments support (<= k_max).
    flag : int
        :data:`REALIZABLE` or :data:`NEGATIVE_B`.
    """
    n = 2 * k_max
    a = np.zeros(k_max)
    b = np.zeros(k_max)
    sig = np.zeros((k_max + 1, n))
    err = np.zeros((k_max + 1, n))
    for col in range(n):
        sig[1, col] = m[col]
        err[1, col] = abs(m[col])
    a[0] = m[1] / m[0]
    b[0] = m[0]
    for k in range(1, k_max):
        for col in range(k, n - k):
            sig[k + 1, col] = (sig[k, col + 1] - a[k - 1] * sig[k, col]
                               - (b[k - 1] * sig[k - 1, col] if k > 1 else 0.0))
            err[k + 1, col] = (err[k, col + 1] + abs(a[k - 1]) * err[k, col]
                               + (b[k - 1] * err[k - 1, col] if k > 1 else 0.0))
        noise = delta * err[k + 1, k]
        skk = sig[k + 1, k]
        # clearly negative: beyond the noise with a wide margin, and beyond 1e-6 of the
        # scale (a near-degenerate set evolved with fewer nodes can dip just below zero)
        if skk < -max(100.0 * noise, 1e-6 * err[k + 1, k]):
            return a, b, k, NEGATIVE_B
        if skk <= (noise if k >= k_trusted else 0.0):
            return a, b, k, REALIZABLE
        a[k] = sig[k + 1, k + 1] / skk - sig[k, k] / sig[k, k - 1]
        b[k] = skk / sig[k, k - 1]
    return a, b, k_max, REALIZABLE


@numba.njit(cache=True)
def golub_welsch(a, b, k):
    """Eigenvalues and squared first eigenvector components of the k x k Jacobi matrix.

    The Jacobi matrix has diagonal ``a[0..k-1]`` and off-diagonal ``sqrt(b[1..k-1])``.
    Implicit QL with Wilkinson shifts (tqli of Numerical Recipes), tracking only the first
    row of the eigenvector matrix (Golub & Welsch 1969). Returns (nodes, v0^2, ok).
    """
    d = np.empty(k)
    e = np.zeros(k)
    z = np.zeros(k)
    for i in range(k):
        d[i] = a[i]
    for i in range(k - 1):
        e[i] = np.sqrt(b[i + 1])
    z[0] = 1.0
    for l in range(k):
        iters = 0
        while True:
            m = l
            while m < k - 1:
                dd = abs(d[m]) + abs(d[m + 1])
                if abs(e[m]) <= 2.2e-16 * dd:
                    break
                m += 1
            if m == l:
                break
            iters += 1
            if iters > 60:
                return d, z * z, False
            g = (d[l + 1] - d[l]) / (2.0 * e[l])
            r = np.hypot(g, 1.0)
            g = d[m] - d[l] + e[l] / (g + (r if g >= 0.0 else -r))
            s = 1.0
            c = 1.0
            p = 0.0
            i = m - 1
            early = False
            while i >= l:
                f = s * e[i]
                bb = c * e[i]
                r = np.hypot(f, g)
                e[i + 1] = r
                if r == 0.0:
                    d[i + 1] -= p
                    e[m] = 0.0
                    early = True
                    break
                s = f / r
                c = g / r
                g = d[i + 1] - p
                r = (d[i] - g) * s + 2.0 * c * bb
                p = s * r
                d[i + 1] = g + p
                g = c * r - bb
                f = z[i + 1]
                z[i + 1] = s * z[i] + c * f
                z[i] = c * z[i] - s * f
                i -= 1
            if early:
                continue
            d[l] -= p
            e[l] = g
            e[m] = 0.0
    return d, z * z, True


@numba.njit(cache=True)
def gauss_from_moments(m, k_max, delta, k_trusted=1):
    """Gauss nodes and weights of the moments ``m`` (scaled to O(1)), at most ``k_max`` nodes.

    Returns
    -------
    nodes, weights : ndarray
        Length ``k``: the nodes supported by the moments (see :func:`wheeler`).
    flag : int
        :data:`REALIZABLE`, :data:`NEGATIVE_B`, :data:`NEGATIVE_NODE` or :data:`NOT_FINITE`.
    """
    for i in range(2 * k_max):
        if not np.isfinite(m[i]):
            return np.array([1.0]), np.array([max(m[0], 0.0)]), NOT_FINITE
    a, b, k, flag = wheeler(m, k_max, delta, k_trusted)
    ok = True
    if k == 1:
        nodes = np.array([a[0]])
        weights = np.array([m[0]])
    else:
        nodes, v0sq, ok = golub_welsch(a, b, k)
        weights = m[0] * v0sq
    if k > 1 and not ok:
        jac = np.zeros((k, k))
        for i in range(k):
            jac[i, i] = a[i]
        for i in range(1, k):
            r = np.sqrt(b[i])
            jac[i, i - 1] = r
            jac[i - 1, i] = r
        vals, vecs = np.linalg.eigh(jac)
        nodes = vals
        weights = m[0] * vecs[0, :] ** 2
    if flag == REALIZABLE:
        for i in range(k):
            if not np.isfinite(nodes[i]) or not np.isfinite(weights[i]):
                return nodes, weights, NOT_FINITE
        # a node within the moments' noise of zero size is on the boundary: count it as lost
        if nodes.min() < 10.0 * delta * abs(a[0]):
            flag = NEGATIVE_NODE
    return nodes, weights, flag


@numba.njit(cache=True)
def _scaled_moments(z):
    r""":math:`\mu_n = C^{(n)}/(C^{(0)} s^n)` from the QMOM state z.

    The state is :math:`z_0 = \ln C^{(0)}`, :math:`z_1 = \ln C^{(1)}` and
    :math:`z_n = \ln\mu_n` for n >= 2, so :math:`\mu_0 = \mu_1 = 1`.
    """
    mu = np.ones(z.size)
    for n in range(2, z.size):
        mu[n] = math.exp(min(max(z[n], -LOG_LIMIT), LOG_LIMIT))
    return mu


@numba.njit(cache=True)
def moment_noise(z, delta):
    """Relative noise of the μ_n: the integrator's error on ln μ_n, delta (1 + max |z_n|)."""
    big = 0.0
    for n in range(2, z.size):
        big = max(big, abs(z[n]))
    return delta * (1.0 + big)


@numba.njit(cache=True)
def _shifted_moments(p, mu, nodes, weights, count):
    r"""Normalised moments of orders p, p+1, ..., p+count-1.

    Orders that are integers below 2K are the tracked moments (which the Gauss rule
    reproduces exactly); the others are quadrature sums :math:`\sum_i w_i u_i^{p+j}`.
    """
    out = np.empty(count)
    integer = p == int(p)
    base = np.empty(nodes.size)
    for i in range(nodes.size):
        u = nodes[i] if nodes[i] > 0.0 else 0.0
        base[i] = weights[i] * u ** p
    for j in range(count):
        order = int(p) + j
        if integer and order < mu.size:
            out[j] = mu[order]
        else:
            total = 0.0
            for i in range(nodes.size):
                total += base[i]
            out[j] = total
        for i in range(nodes.size):
            u = nodes[i] if nodes[i] > 0.0 else 0.0
            base[i] *= u
    return out


@numba.njit(cache=True)
def qmom_inversion(z, k_max, delta, k_trusted):
    """Nodes (in units of the mean size), weights (sum 1) and flag of the state z.

    A node lighter than :data:`ZERO_SIZE` particles counts as having reached zero size
    (flag :data:`NEGATIVE_NODE`).
    """
    mu = _scaled_moments(z)
    nodes, weights, flag = gauss_from_moments(mu, k_max, moment_noise(z, delta), k_trusted)
    if flag == REALIZABLE and nodes.min() * math.exp(z[1] - z[0]) < ZERO_SIZE:
        flag = NEGATIVE_NODE
    return mu, nodes, weights, flag


@numba.njit(cache=True)
def qmom_rates(y, k_max, rates_array, delta, k_trusted, breakage, binom):
    r"""Right side of the QMOM system (see :mod:`granmix.solvers.qmom`) for the state z of
    :func:`_scaled_moments`: :math:`d\ln C^{(n)}/d\theta` is computed first, then
    :math:`dz_n/d\theta = d\ln C^{(n)}/d\theta - d\ln C^{(0)}/d\theta
    - n\,(d\ln C^{(1)}/d\theta - d\ln C^{(0)}/d\theta)` for n >= 2.

    ``rates_array`` is the model's :class:`~granmix.rates.Rates` record as an array
    (:func:`granmix.rates.as_array`: cheaper to pass per call), ``delta`` the relative
    noise of the moments, ``k_trusted`` the node count established so far, and
    ``breakage[n]`` is :math:`\beta(g(n)-1)`.
    """
    rates = from_array(rates_array)
    lam, nu, alpha, c10 = rates.lam, rates.nu, rates.alpha, rates.c10
    detach = detachment_rate(rates, 1.0)  # per unit C^(j+λ): the factor i^λ is in m_lam
    out = np.empty(y.size)
    n_track = y.size
    # the right side uses the trusted node count: it changes only between steps
    mu, nodes, weights, flag = qmom_inversion(y, min(k_trusted, k_max), delta, k_trusted)
    ls = y[1] - y[0]
    c0 = math.exp(min(max(y[0], -LOG_LIMIT), LOG_LIMIT))
    c1 = math.exp(min(max(y[1], -LOG_LIMIT), LOG_LIMIT))
    h = math.exp(-min(max(ls, -LOG_LIMIT), LOG_LIMIT))  # 1/s: one particle in mean sizes
    s_lam = math.exp(lam * min(max(ls, -LOG_LIMIT), LOG_LIMIT))
    s_nu = math.exp(nu * min(max(ls, -LOG_LIMIT), LOG_LIMIT))
    att = attachment_rate(rates, 1.0, c10 - c1)
    m_lam = _shifted_moments(lam, mu, nodes, weights, n_track)  # mu_(j+lam)
    m_nu = _shifted_moments(nu, mu, nodes, weights, n_track)  # mu_(n+nu)
    # n = 0: Eq. 23
    out[0] = breakage[0] * s_nu * m_nu[0] - alpha * c0
    for n in range(1, n_track):
        shift = 0.0
        hp = 1.0
        for j in range(n - 1, -1, -1):
            hp *= h
            sign = 1.0 if (n - j) % 2 == 0 else -1.0
            shift += binom[n, j] * hp * (att + detach * sign) * m_lam[j]
        agg = 0.0
        for j in range(1, n):
            agg += binom[n, j] * mu[j] * mu[n - j]
        rate = s_lam * shift + alpha * c0 * agg
        rate += breakage[n] * s_nu * m_nu[n]
        out[n] = rate / mu[n]
    d_ls = out[1] - out[0]
    for n in range(2, n_track):
        out[n] -= out[0] + n * d_ls
    return out



def gauss_quadrature(moments, k_max: int | None = None, delta: float = 1e-13):
    """Python entry: Gauss nodes, weights and flag of raw (unscaled) moments.

    The moments are scaled by :math:`m_0` and the mean :math:`s = m_1/m_0` before the
    inversion, and the nodes scaled back. Used by tests and diagnostics.
    """
    m = np.asarray(moments, dtype=float)
    if k_max is None:
        k_max = m.size // 2
    s = m[1] / m[0]
    scaled = m[: 2 * k_max] / (m[0] * s ** np.arange(2 * k_max))
    nodes, weights, flag = gauss_from_moments(scaled, int(k_max), float(delta))
    order = np.argsort(nodes)
    return nodes[order] * s, weights[order] * m[0], int(flag)
