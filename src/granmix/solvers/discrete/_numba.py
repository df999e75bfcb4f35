r"""Compiled loops of the discrete solver: fragment counts of integer breakage on a size grid.

A cluster of i particles that breaks splits its particles multinomially over N parts with
Dirichlet probabilities, so each part's count is beta-binomial (binomial for N equal
fragments). :func:`fragment_column` computes, for one parent size, the expected number of
fragments of every size j and places them on the grid pivots with the fixed-pivot rule
(a fragment of size j between pivots x_l <= j <= x_{l+1} goes to x_l with weight
(x_{l+1} - j)/(x_{l+1} - x_l) and to x_{l+1} with the rest), which conserves fragment number
and mass. The loop over j is the one place where a compiled loop is needed: a parent of
10^6 particles has 10^6 possible fragment sizes.

The probabilities are computed from the mean by the ratio recurrence of the beta-binomial
(no under- or overflow of factorials), normalised, and rescaled so that the fragments of a
parent of i particles hold exactly i particles.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...kernels import part_counts as _part_counts

#: :func:`granmix.kernels.part_counts` (the one definition), compiled.
part_counts = njit(cache=True)(_part_counts)


@njit(cache=True)
def fragment_column(i, pivots, w1, a1, b1, w2, a2, b2, col):
    """Fixed-pivot fragment numbers of one parent of i particles, added into ``col``.

    ``pivots`` are the grid's integer sizes (increasing, starting at 2). Returns the
    expected number of free particles (parts of one particle). Empty parts vanish.
    """
    p = part_counts(i, w1, a1, b1, w2, a2, b2)
    free = p[1] if i >= 1 else 0.0
    K = pivots.shape[0]
    lo = 0
    for j in range(2, i + 1):
        while lo + 1 < K and pivots[lo + 1] <= j:
            lo += 1
        pj = p[j]
        if pivots[lo] == j or lo + 1 >= K:
            col[lo] += pj
        else:
            w = (pivots[lo + 1] - j) / (pivots[lo + 1] - pivots[lo])
            col[lo] += pj * w
            col[lo + 1] += pj * (1.0 - w)
    return free


@njit(cache=True)
def fragment_matrix(pivots, w1, a1, b1, w2, a2, b2):
    """Fragment matrix F[l, k] (fragments placed at pivot l per break of a cluster at pivot k)
    and the free particles per break, for every pivot of the grid."""
    K = pivots.shape[0]
    F = np.zeros((K, K))
    free = np.zeros(K)
    col = np.zeros(K)
    for k in range(K):
        col[:] = 0.0
        free[k] = fragment_column(pivots[k], pivots, w1, a1, b1, w2, a2, b2, col)
        F[:, k] = col
    return F, free


@njit(cache=True)
def pair_rates(C, pl, pcoef, row_start, floor, r):
    """Rates of the listed pairs into ``r`` (0 for a skipped pair).

    Pair p joins pivots pk[p] <= pl[p] at rate pcoef[p] C_k C_l (2α for distinct pivots,
    α for a pivot with itself). Pairs are sorted by k; ``row_start[k]`` is the first pair of
    row k. Pairs whose rate is below ``floor`` are skipped whole (gain and both losses),
    which keeps number and mass exact; the caller picks ``floor`` far below the integration
    tolerance. A row whose largest possible rate 2α C_k max(C) is below it is skipped
    without a look at its pairs.
    """
    cmax = np.max(C) if C.shape[0] else 0.0
    for k in range(row_start.shape[0] - 1):
        ck = C[k]
        skip = row_start[k] == row_start[k + 1] or 2.0 * ck * cmax * pcoef[row_start[k]] < floor
        for p in range(row_start[k], row_start[k + 1]):
            rp = 0.0 if skip else pcoef[p] * ck * C[pl[p]]
            r[p] = 0.0 if rp < floor and rp > -floor else rp


@njit(cache=True)
def aggregation_rate(C, pk, pl, pt, pt1, pw, pcoef, row_start, floor, out):
    """Fixed-pivot aggregation rates of the listed pairs (:func:`pair_rates`), added into
    ``out``: the aggregate of pair p goes to pivots pt[p] and pt1[p] with weights pw[p] and
    1 - pw[p]."""
    r = np.empty(pk.shape[0])
    pair_rates(C, pl, pcoef, row_start, floor, r)
    for p in range(pk.shape[0]):
        rp = r[p]
        if rp != 0.0:
            out[pt[p]] += rp * pw[p]
            out[pt1[p]] += rp * (1.0 - pw[p])
            out[pk[p]] -= rp
            out[pl[p]] -= rp


@njit(cache=True)
def _moves(k, S, G_att, G_det, lo, hi):
    """The moves of pivot k of :func:`drift_rate`: (m, up, down, a_dn, a_up)."""
    K = G_att.shape[0]
    m = S * G_att[k] - G_det[k]
    V = S * G_att[k] + G_det[k]
    top = k == K - 1
    if top:
        up = 0.0
        down = -m / lo[k]
    else:
        up = (V + m * lo[k]) / (hi[k] * (hi[k] + lo[k]))
        down = (V - m * hi[k]) / (lo[k] * (hi[k] + lo[k]))
    a_dn = 0.0
    a_up = 0.0
    if up < 0.0:
        a_dn = -up
        up = 0.0
        down = -m / lo[k]
    if down < 0.0:
        if not top:
            a_up = -down
            up = m / hi[k]
        else:
            up = 0.0
        down = 0.0
    return m, up, down, a_dn, a_up


@njit(cache=True)
def _free_per_cluster(k, up, down, lo, hi):
    """Free particles made per unit C_k by the moves of pivot k (a pair that moves down
    dissolves: both its particles become free)."""
    K = lo.shape[0]
    free = down * lo[k] - (0.0 if k == K - 1 else up * hi[k])
    if k == 0:
        free += down
    return free


@njit(cache=True)
def drift_free(S, G_att, G_det, lo, hi, out):
    """dS/dC_k of the drift, for every pivot k, into ``out`` (the drift's dS is linear in C)."""
    for k in range(G_att.shape[0]):
        _, up, down, _, _ = _moves(k, S, G_att, G_det, lo, hi)
        out[k] = _free_per_cluster(k, up, down, lo, hi)


@njit(cache=True)
def drift_rate(C, S, G_att, G_det, lo, hi, anti, dC):
    """Detachment and attachment on the pivots, added into ``dC``; returns dS/dθ of them.

    The same rule as :meth:`granmix.solvers.discrete.system.DiscreteSystem.drift_weights` and
    ``_antidiffusion`` (three-point moves matching the mean and, where possible, the
    variance of the ±1 shifts; upwind with a limited anti-diffusive transfer elsewhere),
    fused into one loop. ``G_att`` (per unit S) and ``G_det`` are the attachment and
    detachment rates per cluster at each pivot (:mod:`granmix.rates`). ``hi[K-1]`` is
    ignored (no pivot above the top).
    """
    K = C.shape[0]
    dS = 0.0
    for k in range(K):
        m, up, down, a_dn, a_up = _moves(k, S, G_att, G_det, lo, hi)
        top = k == K - 1
        c = C[k]
        dC[k] -= (up + down) * c
        if not top:
            dC[k + 1] += up * c
        if k >= 1:
            dC[k - 1] += down * c
        dS += _free_per_cluster(k, up, down, lo, hi) * c
        if anti:
            if a_dn > 0.0 and not top:
                c0 = max(c, 0.0)
                c1 = max(C[k + 1], 0.0)
                ell = -m / (hi[k] * a_dn)  # largest positivity-preserving limiter weight
                if c1 + ell * c0 > 0.0:
                    T = a_dn * ell * c0 * c1 / (c1 + ell * c0)
                    rho = hi[k] / lo[k]
                    dC[k] += (1.0 + rho) * T
                    dC[k + 1] -= T
                    if k >= 1:
                        dC[k - 1] -= rho * T
            if a_up > 0.0 and k >= 1:
                c0 = max(C[k - 1], 0.0)
                c1 = max(c, 0.0)
                ell = m / (lo[k] * a_up)
                if c0 + ell * c1 > 0.0:
                    T = a_up * ell * c0 * c1 / (c0 + ell * c1)
                    rho = lo[k] / hi[k]
                    dC[k] += (1.0 + rho) * T
                    dC[k - 1] -= T
                    dC[k + 1] -= rho * T
    return dS
