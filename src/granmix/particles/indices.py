r"""Classical grid-based mixing indices: Lacey's index and Danckwerts' intensity of segregation.

Space is cut into cubic cells of edge ``cell``; in cell k with :math:`n_k` particles of which
:math:`t_k` are tracers the tracer concentration is :math:`c_k = t_k/n_k`. With
:math:`N = \sum n_k` particles in the cells used, the overall tracer fraction
:math:`p = \sum t_k / N` and the number-weighted variance

.. math:: \sigma^2 = \frac{1}{N} \sum_k n_k (c_k - p)^2 ,

* Danckwerts (1952) intensity of segregation :math:`I = \sigma^2 / [p(1-p)]`: 1 when every
  cell is pure, near 0 for a random mixture;
* Lacey (1954) mixing index :math:`M = (\sigma_0^2 - \sigma^2)/(\sigma_0^2 - \sigma_r^2)`
  with :math:`\sigma_0^2 = p(1-p)` (fully segregated) and :math:`\sigma_r^2` the expected
  variance of a random mixture: 0 when segregated, about 1 when random.

Notes
-----
For :math:`\sigma_r^2` the usual :math:`p(1-p)/\bar n` assumes sampling with replacement and
equal cells. granmix uses the exact expectation of :math:`\sigma^2` above when the same
number of tracers is placed at random on the same occupied cells (hypergeometric sampling
without replacement), :math:`\sigma_r^2 = p(1-p)(K-1)/(N-1)` with K cells, so that the
expected Lacey index of a random relabelling is exactly 1, whatever the cell occupancies.
(Derivation: :math:`E[(c_k-p)^2] = p(1-p)(N-n_k)/[n_k(N-1)]`, summed with weights
:math:`n_k/N`.) Danckwerts' intensity of segregation is the classical index of that name; it
is not the model's intensity of segregation :math:`C^{(1)}` of McCoy & Madras (2005), Eq. 16,
which the cluster analysis measures (``frac_in_clusters``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .clusters import wrap_positions

#: Default cell edge, in mean particle diameters: a dense bed then holds about 30
#: particles per cell (27 d^3 at a solid fraction of 0.6).
CELL_DIAMETERS = 3.0


@dataclass(frozen=True)
class GridIndices:
    """Lacey's index, Danckwerts' intensity of segregation and the grid they used."""

    lacey: float
    danckwerts: float
    variance: float
    n_cells: int
    cell: float


def default_cell(radius) -> float:
    """:data:`CELL_DIAMETERS` times the mean particle diameter."""
    return CELL_DIAMETERS * 2.0 * float(np.mean(radius))


def cell_counts(positions, is_tracer, cell: float, box_lo=None, box_length=None,
                periodic=None) -> tuple[np.ndarray, np.ndarray]:
    """Particles and tracers per occupied cell of a cubic grid of edge ``cell``.

    Along periodic directions the grid spans the box with ``round(L / cell)`` equal cells
    (so that cells wrap); elsewhere it starts at the lowest particle centre.
    """
    if not (np.isfinite(cell) and cell > 0):
        raise ParameterError(f"cell size must be > 0, got {cell!r}")
    pos = np.asarray(positions, dtype=np.float64)
    tr = np.asarray(is_tracer, dtype=bool)
    per = np.zeros(3, dtype=bool) if periodic is None else np.asarray(periodic, dtype=bool)
    if per.any():
        length = np.asarray(box_length, dtype=np.float64)
        if not (np.isfinite(length[per]).all() and (length[per] > 0).all()):
            raise ParameterError(f"periodic box lengths must be > 0, got {length.tolist()}")
        x = wrap_positions(pos, box_lo, box_length, per)
    else:
        x = pos
    if not np.isfinite(pos).all():
        raise ParameterError("particle positions must be finite for the grid indices")
    idx = np.empty(pos.shape, dtype=np.int64)
    dims = np.empty(3, dtype=np.int64)
    too_many = ParameterError(f"cell size {cell:g} too small for the extent of the particles "
                              "(more than 2^62 grid cells)")
    for d in range(3):
        if per[d]:
            length = float(box_length[d])
            if not (np.isfinite(length) and length > 0):
                raise ParameterError(f"periodic box length along {'xyz'[d]} must be > 0, "
                                     f"got {length!r}")
            with np.errstate(over="ignore"):
                ratio = length / cell
            if not ratio < 2**62:
                raise too_many
            nc = max(1, int(round(ratio)))
            k = np.floor(x[:, d] * (nc / length)).astype(np.int64)
            idx[:, d] = np.clip(k, 0, nc - 1)
        else:
            lo = x[:, d].min() if x.shape[0] else 0.0
            with np.errstate(over="ignore"):
                span = (x[:, d].max() - lo) / cell if x.shape[0] else 0.0
            if not span < 2**62:
                raise too_many
            idx[:, d] = np.floor((x[:, d] - lo) / cell).astype(np.int64)
            nc = int(idx[:, d].max()) + 1 if x.shape[0] else 1
        dims[d] = nc
    if np.prod(dims.astype(float)) > 2**62:
        raise too_many
    key = np.ravel_multi_index(idx.T, dims)
    uniq, inv = np.unique(key, return_inverse=True)
    n_k = np.bincount(inv, minlength=uniq.size)
    t_k = np.bincount(inv, weights=tr.astype(np.float64), minlength=uniq.size)
    return n_k, t_k.astype(np.int64)


def grid_indices(positions, is_tracer, cell: float, box_lo=None, box_length=None,
                 periodic=None, min_count: int = 1) -> GridIndices:
    """Lacey's index and Danckwerts' intensity of segregation on a grid (module docstring).

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        Particle centres [length].
    is_tracer : array_like of bool, shape (n,)
        Tracer mask.
    cell : float
        Cell edge [length] (see :func:`default_cell`).
    box_lo, box_length, periodic : optional
        Box, for periodic directions.
    min_count : int
        Cells with fewer particles are left out (their concentration is mostly noise).
    """
    n_k, t_k = cell_counts(positions, is_tracer, cell, box_lo, box_length, periodic)
    use = n_k >= max(int(min_count), 1)
    n_k, t_k = n_k[use], t_k[use]
    N = int(n_k.sum())
    K = int(n_k.size)
    if K < 2 or N < 2:
        raise ParameterError(f"only {K} grid cell(s) with at least {min_count} particles; "
                             "use a smaller cell size")
    p = float(t_k.sum()) / N
    s0 = p * (1.0 - p)
    if s0 == 0:
        raise ParameterError("the cells used hold no tracer (or only tracers)")
    c = t_k / n_k
    var = float(np.sum(n_k * (c - p) ** 2)) / N
    if K == N:
        raise ParameterError(f"every grid cell holds a single particle (cell {cell:g}); "
                             "use a larger cell size")
    var_random = s0 * (K - 1) / (N - 1)
    lacey = (s0 - var) / (s0 - var_random)
    return GridIndices(lacey=float(lacey), danckwerts=var / s0, variance=var, n_cells=K,
                       cell=float(cell))
