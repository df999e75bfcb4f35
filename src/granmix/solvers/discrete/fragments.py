r"""The fragment operator of the discrete solver: where the parts of a broken cluster go.

A cluster of i particles that breaks (rate :math:`\beta i^\nu`) gives, on average,
:math:`p_j(i)` parts of j particles (:func:`granmix.kernels.part_counts` of the part marginals
:func:`granmix.rates.part_marginals`, the integer counterpart of the kernel Ω of Eqs. 5a,
5b). Parts of one particle are free particles; the
others are placed on the grid's pivots with the fixed-pivot rule
(:func:`granmix.numerics.fixed_pivot.fixed_pivot_split`), which keeps their number and mass.

The build costs O(classes^2): a parent's column sums the pmf exactly only near both ends of
its fragment sizes and integrates it on graded pieces between them (Gauss-Legendre with the
Euler-Maclaurin end term), so a lump of 10^6 particles no longer costs 10^6 terms per
column (0.13 s for the 318 classes of C^avg_0 = 10^6, against 18 s before).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ... import rates
from ...kernels import part_counts
from ...model import MixingModel
from ...numerics.fixed_pivot import fixed_pivot_split
from .grid import SizeGrid

#: Parents up to this size have every fragment size summed (O(i) each, the same numbers as
#: the compiled loop). Above it the column costs O(classes): see :func:`_large_column`.
EXACT_PARENT = 4096
#: Fragment sizes within this distance of either end (1 or the parent) are summed exactly,
#: times :func:`_peakedness` of the kernel.
EXACT_END = 256
#: Between the exact ends, pieces are at most this share of their distance to the nearer end,
#: over :func:`_peakedness`.
GRADING = 0.5
#: Gauss-Legendre rule of each piece.
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(8)


def _log_pmf(j, i, a, b, weight):
    """log BetaBinomial(j; i, a, b) at real j (Binomial(i, 1/weight) for a = inf) and its
    j-derivative."""
    from scipy.special import betaln, digamma, gammaln

    base = gammaln(i + 1.0) - gammaln(j + 1.0) - gammaln(i - j + 1.0)
    slope = digamma(i - j + 1.0) - digamma(j + 1.0)
    if math.isinf(a):
        lp, lq = -math.log(weight), math.log1p(-1.0 / weight)
        return base + j * lp + (i - j) * lq, slope + lp - lq
    return (base + gammaln(j + a) + gammaln(i - j + b) - gammaln(i + a + b) - betaln(a, b),
            slope + digamma(j + a) - digamma(i - j + b))


def _piece_sums(u, v, i, a, b, weight):
    r"""Sums of p(j) and j p(j) over the integers u..v of each piece (arrays u <= v).

    The sum is the integral over [u - 1/2, v + 1/2] (8-point Gauss-Legendre) minus the
    Euler-Maclaurin end term :math:`(f'(v+1/2) - f'(u-1/2))/24`; the next term, of the
    third derivative, is below 1e-12 of the piece for pieces at least EXACT_END from either
    end and at most GRADING of that distance wide.
    """
    lo, hi = u - 0.5, v + 0.5
    half, mid = (hi - lo) / 2.0, (hi + lo) / 2.0
    t = mid[:, None] + half[:, None] * _NODES[None, :]
    f = np.exp(_log_pmf(t, i, a, b, weight)[0])
    sum0 = half * (f @ _WEIGHTS)
    sum1 = half * ((t * f) @ _WEIGHTS)
    for end, sign in ((hi, -1.0), (lo, 1.0)):
        lf, dlf = _log_pmf(end, i, a, b, weight)
        fe = np.exp(lf)
        sum0 += sign * fe * dlf / 24.0
        sum1 += sign * (fe + end * fe * dlf) / 24.0
    return sum0, sum1


def _peakedness(marginals) -> float:
    """How sharply the part-count pmf varies: max(1, a/4, b/4) over the Beta marginals.

    The pmf behaves as :math:`j^{a-1}(i-j)^{b-1}`, whose derivatives grow with a and b: the
    exact ends widen and the pieces narrow in proportion, so that the quadrature error stays
    below 1e-9 of each entry.
    """
    shapes = [v for v in (marginals[1], marginals[2], marginals[4], marginals[5])
              if math.isfinite(v)]
    return max([1.0] + [v / 4.0 for v in shapes])


def _graded_pieces(i, pivots, end, grading):
    """Pieces (u, v, l) of the fragment sizes end < j < i - end: integer ranges u..v inside
    pivot interval l, graded towards both ends."""
    m0, m1 = end + 1, i - end - 1
    n = int(math.ceil(math.log(max(i, 2) / end) / math.log1p(grading))) + 1
    grade = end * (1.0 + grading) ** np.arange(n)
    cuts = np.concatenate([pivots[(pivots > m0) & (pivots <= m1)], np.rint(grade),
                           i - np.rint(grade), [m0, m1 + 1]]).astype(np.int64)
    cuts = np.unique(cuts[(cuts >= m0) & (cuts <= m1 + 1)])
    u, v = cuts[:-1], cuts[1:] - 1
    l = np.searchsorted(pivots, u, side="right") - 1
    return u, v, l


def _component_sizes(i, a, weight, end):
    """The fragment sizes of one component summed exactly, and whether pieces fill the gap."""
    if math.isinf(a):  # equal fragments: a binomial, negligible beyond 40 sd of its mean
        mu, sd = i / weight, math.sqrt(i * (1.0 - 1.0 / weight) / weight)
        return np.arange(max(1, int(mu - 40 * sd) - 1), min(i, int(mu + 40 * sd) + 2) + 1), \
            False
    return np.concatenate([np.arange(1, end + 1), np.arange(i - end, i + 1)]), True


def _end_and_grading(marginals):
    peak = _peakedness(marginals)
    return int(EXACT_END * peak), GRADING / peak


def _large_column(i, pivots, marginals):
    r"""Fixed-pivot fragments of one parent of i > EXACT_PARENT particles, in O(classes).

    Fragment sizes within EXACT_END of 1 or of i are summed exactly (the pmf from log-gamma
    functions). Between them, each pivot interval from :math:`x_l` to :math:`x_{l+1}` is
    cut into pieces graded towards both ends (at most GRADING of their distance to the
    nearer end), and each piece's :math:`\sum p_j` and :math:`\sum j\,p_j` come from
    :func:`_piece_sums`: they give the interval's fixed-pivot shares to :math:`x_l` and
    :math:`x_{l+1}` exactly. The pmf is smooth there (log-gamma functions far from their
    poles), so the column costs O(classes + log i) evaluations instead of O(i). Equal
    fragments (a binomial of width :math:`\sigma`) are summed exactly over
    :math:`\pm 40\sigma`, beyond which the pmf is below 1e-300.
    """
    x = pivots.astype(float)
    K = x.size
    col = np.zeros(K)
    free = 0.0
    end, grading = _end_and_grading(marginals)
    for weight, a, b in (marginals[:3], marginals[3:]):
        if weight == 0.0:
            continue
        j, graded = _component_sizes(i, a, weight, end)
        p = weight * np.exp(_log_pmf(j.astype(float), i, a, b, weight)[0])
        free += float(p[0]) if j[0] == 1 else 0.0
        keep = j >= 2
        lo, hi, w = fixed_pivot_split(pivots, j[keep])
        col += (np.bincount(lo, p[keep] * w, minlength=K)
                + np.bincount(hi, p[keep] * (1.0 - w), minlength=K))
        if graded:
            u, v, l = _graded_pieces(i, pivots, end, grading)
            s0, s1 = _piece_sums(u.astype(float), v.astype(float), i, a, b, weight)
            width = x[l + 1] - x[l]
            col += weight * (np.bincount(l, (x[l + 1] * s0 - s1) / width, minlength=K)
                             + np.bincount(l + 1, (s1 - x[l] * s0) / width, minlength=K))
    scale = i / (free + float(x @ col))  # the fragments hold exactly i particles
    return col * scale, free * scale


def fragment_matrix_numpy(pivots: np.ndarray, marginals: tuple):
    """The fragment matrix and free particles per break (see :func:`fragment_operator`).

    Parents up to EXACT_PARENT particles (more for a peaked kernel): every fragment size
    (the numbers of :func:`granmix.solvers.discrete._numba.fragment_matrix`); larger ones:
    O(classes) each
    (:func:`_large_column`), so the whole matrix costs O(classes^2).
    """
    top = int(pivots[-1])
    K = pivots.size
    large = max(EXACT_PARENT, 4 * _end_and_grading(marginals)[0])
    lo, hi, w = fixed_pivot_split(pivots, np.arange(2, min(top, large) + 1))
    F = np.zeros((K, K))
    free = np.zeros(K)
    for k, i in enumerate(pivots):
        if i > large:
            F[:, k], free[k] = _large_column(int(i), pivots, marginals)
            continue
        p = part_counts(int(i), *marginals)
        free[k] = p[1]
        pj = p[2:]
        n = pj.size
        F[:, k] = (np.bincount(lo[:n], pj * w[:n], minlength=K)
                   + np.bincount(hi[:n], pj * (1.0 - w[:n]), minlength=K))
    return F, free


@lru_cache(maxsize=16)
def _fragments_cached(pivots_bytes: bytes, marginals: tuple):
    pivots = np.frombuffer(pivots_bytes, dtype=np.int64)
    F, free = fragment_matrix_numpy(pivots, marginals)
    F.setflags(write=False)
    free.setflags(write=False)
    return F, free


def fragment_operator(grid: SizeGrid, model: MixingModel, compiled: bool = False):
    """Fragments placed on the grid per break of a cluster at each pivot, and free particles.

    Returns ``(F, free)``: ``F[l, k]`` is the expected number of fragments put on pivot l
    (fixed-pivot rule) when a cluster at pivot k breaks, including the unchanged outcome on
    the diagonal; ``free[k]`` the expected number of single particles. For every k,
    :math:`\\sum_l x_l F_{lk} + free_k = x_k` (mass). Cached per grid and kernel; built in
    O(classes^2) (:func:`fragment_matrix_numpy`), within 1e-9 of the sum over every fragment
    size (:func:`granmix.solvers.discrete._numba.fragment_matrix`, tested). ``compiled`` is
    accepted for symmetry with the other operators: the numpy build is already the faster.
    """
    marginals = tuple(float(v) for v in rates.part_marginals(rates.rates_of(model)))
    return _fragments_cached(np.ascontiguousarray(grid.pivots, dtype=np.int64).tobytes(),
                             marginals)
