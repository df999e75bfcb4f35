r"""The fragment operator of the discrete solver: where the parts of a broken cluster go.

A cluster of i particles that breaks (rate :math:`\beta i^\nu`) gives, on average,
:math:`p_j(i)` parts of j particles (:func:`granmix.kernels.part_counts` of the part marginals
:func:`granmix.rates.part_marginals`, the integer counterpart of the kernel Ω of Eqs. 5a,
5b). Parts of one particle are free particles; the
others are placed on the grid's pivots with the fixed-pivot rule
(:func:`granmix.numerics.fixed_pivot.fixed_pivot_split`), which keeps their number and mass.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ... import rates
from ...kernels import part_counts
from ...model import MixingModel
from ...numerics.fixed_pivot import fixed_pivot_split
from .grid import SizeGrid


def fragment_matrix_numpy(pivots: np.ndarray, marginals: tuple):
    """The numpy twin of :func:`granmix.solvers.discrete._numba.fragment_matrix`."""
    top = int(pivots[-1])
    K = pivots.size
    lo, hi, w = fixed_pivot_split(pivots, np.arange(2, top + 1))
    F = np.zeros((K, K))
    free = np.zeros(K)
    for k, i in enumerate(pivots):
        p = part_counts(int(i), *marginals)
        free[k] = p[1]
        pj = p[2:]
        n = pj.size
        F[:, k] = (np.bincount(lo[:n], pj * w[:n], minlength=K)
                   + np.bincount(hi[:n], pj * (1.0 - w[:n]), minlength=K))
    return F, free


@lru_cache(maxsize=16)
def _fragments_cached(pivots_bytes: bytes, marginals: tuple, compiled: bool):
    pivots = np.frombuffer(pivots_bytes, dtype=np.int64)
    if compiled:
        from ._numba import fragment_matrix

        F, free = fragment_matrix(pivots, *marginals)
    else:
        F, free = fragment_matrix_numpy(pivots, marginals)
    F.setflags(write=False)
    free.setflags(write=False)
    return F, free


def fragment_operator(grid: SizeGrid, model: MixingModel, compiled: bool = False):
    """Fragments placed on the grid per break of a cluster at each pivot, and free particles.

    Returns ``(F, free)``: ``F[l, k]`` is the expected number of fragments put on pivot l
    (fixed-pivot rule) when a cluster at pivot k breaks, including the unchanged outcome on
    the diagonal; ``free[k]`` the expected number of single particles. For every k,
    :math:`\\sum_l x_l F_{lk} + free_k = x_k` (mass). Cached per grid and kernel.
    ``compiled`` uses the numba loop instead of numpy (same numbers).
    """
    marginals = tuple(float(v) for v in rates.part_marginals(rates.rates_of(model)))
    return _fragments_cached(np.ascontiguousarray(grid.pivots, dtype=np.int64).tobytes(),
                             marginals, bool(compiled))
