r"""Tracer clusters: connected components of the tracer-tracer contact graph.

Two particles *touch* when their centre distance is below :math:`F (r_i + r_j)`, with the
contact factor :math:`F` slightly above 1 (default 1.05) so that particles resting on each
other count as touching despite the small gaps of a DEM snapshot. A *cluster* is a connected
component of the contact graph restricted to tracer particles; a component of one particle
is a *single* (a free monomer of McCoy & Madras (2005), Eq. 1).

Contacts are found with :class:`scipy.spatial.cKDTree` (``boxsize`` makes periodic
directions toroidal), queried at the largest cutoff :math:`2 F r_{max}` and filtered pair by
pair by :math:`F (r_i + r_j)` when the radii differ. The components come from a numba
union-find on the edge list (:mod:`._union_find`; the tests check it against
:func:`scipy.sparse.csgraph.connected_components`, which needs a sparse matrix first and is
slower). With many random relabellings the graph of all particles is built once and masked
per labelling; with few, a tree of each labelling's tracers alone is cheaper
(:data:`STRATEGIES`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import ParameterError
from ..metrics import scale_of_segregation
from ._union_find import component_labels


def wrap_positions(positions, box_lo, box_length, periodic) -> np.ndarray:
    """Positions shifted by ``box_lo`` and wrapped into ``[0, L)`` along periodic directions."""
    x = np.asarray(positions, dtype=np.float64) - np.asarray(box_lo, dtype=np.float64)
    per = np.asarray(periodic, dtype=bool)
    if per.any():
        x = x.copy()
        L = np.asarray(box_length, dtype=np.float64)
        for d in np.nonzero(per)[0]:
            col = np.mod(x[:, d], L[d])
            col[col >= L[d]] = 0.0   # np.mod(-tiny, L) can round to L
            x[:, d] = col
    return x


def contact_pairs(x, radius, contact_factor: float, box_length=None, periodic=None
                  ) -> np.ndarray:
    """Pairs (i, j), i != j, each once, with :math:`|x_i - x_j| < F (r_i + r_j)` (minimum
    image where periodic).

    ``x`` must already be wrapped into ``[0, L)`` along the periodic directions
    (:func:`wrap_positions`). Queries a KD-tree at the largest cutoff :math:`2 F r_{max}`,
    then keeps the pairs within their own cutoff when the radii differ.
    """
    x = np.asarray(x, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    if x.shape[0] < 2:
        return np.empty((0, 2), dtype=np.int64)
    per = np.zeros(3, dtype=bool) if periodic is None else np.asarray(periodic, dtype=bool)
    boxsize = np.where(per, box_length, 0.0) if per.any() else None
    rmax = float(r.max())
    cutoff = 2.0 * contact_factor * rmax
    # visit the points in a coarse spatial order: the tree walk then touches memory in
    # order (about 30 % faster for 10^6 particles)
    cells = np.minimum(np.floor((x - x.min(axis=0)) / (4.0 * cutoff)), 2**20).astype(np.int64)
    ncell = cells.max(axis=0) + 1
    order = np.argsort((cells[:, 0] * ncell[1] + cells[:, 1]) * ncell[2] + cells[:, 2],
                       kind="stable")
    tree = cKDTree(x[order], boxsize=boxsize, balanced_tree=False, compact_nodes=False)
    pairs = order[tree.query_pairs(cutoff, output_type="ndarray")]
    if pairs.size and float(r.min()) != rmax:
        i, j = pairs[:, 0], pairs[:, 1]
        d = x[i] - x[j]
        for k in np.nonzero(per)[0]:
            d[:, k] -= box_length[k] * np.round(d[:, k] / box_length[k])
        dist2 = np.einsum("ij,ij->i", d, d)
        lim = contact_factor * (r[i] + r[j])
        pairs = pairs[dist2 < lim * lim]
    return pairs


def _components(m: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Component labels of nodes 0..m-1 joined by the edges (a, b) (numba union-find)."""
    return component_labels(m, np.ascontiguousarray(a, dtype=np.int64),
                            np.ascontiguousarray(b, dtype=np.int64))


def components_scipy(m: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The same with :func:`scipy.sparse.csgraph.connected_components` (reference)."""
    graph = coo_matrix((np.ones(a.size, dtype=np.int8), (a, b)), shape=(m, m)).tocsr()
    _, labels = connected_components(graph, directed=False)
    return labels.astype(np.int64, copy=False)


#: How :class:`ContactGraph` finds contacts: "all" builds the graph of every particle once
#: and masks it per labelling; "subset" builds a KD-tree of each labelling's tracers only;
#: "auto" picks "subset" when the labellings together hold fewer than 1.5 times the
#: particles of the bed (measured in benchmarks/bench_particles.py).
STRATEGIES = ("auto", "all", "subset")


class ContactGraph:
    """The contact graph of one snapshot, restricted on demand to a set of tracers.

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        Particle centres [length].
    radius : array_like, shape (n,)
        Particle radii [length].
    contact_factor : float
        :math:`F`: particles i, j touch when :math:`|x_i - x_j| < F (r_i + r_j)`.
    box_lo, box_length : array_like, shape (3,), optional
        Box origin and edge lengths; needed where ``periodic`` is True.
    periodic : array_like of bool, shape (3,), optional
        Periodic directions (minimum-image distances, cKDTree ``boxsize``).
    strategy : {"auto", "all", "subset"}
        See :data:`STRATEGIES`; both give identical clusters.
    labelled : int, optional
        Total number of tracer particles over all labellings to come (for "auto").
    """

    def __init__(self, positions, radius, contact_factor: float = 1.05, box_lo=None,
                 box_length=None, periodic=None, strategy: str = "auto",
                 labelled: int | None = None):
        pos = np.asarray(positions, dtype=np.float64)
        r = np.asarray(radius, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3 or r.shape != (pos.shape[0],):
            raise ParameterError("positions must have shape (n, 3) and radius shape (n,)")
        if not (np.isfinite(pos).all() and np.isfinite(r).all() and (r > 0).all()):
            raise ParameterError("particle positions must be finite and radii finite and > 0")
        if not (np.isfinite(contact_factor) and contact_factor > 0):
            raise ParameterError(f"contact factor must be > 0, got {contact_factor!r}")
        if strategy not in STRATEGIES:
            raise ParameterError(f"invalid strategy {strategy!r}; choose from {STRATEGIES}")
        self.n = pos.shape[0]
        self.contact_factor = float(contact_factor)
        self.periodic = (np.zeros(3, dtype=bool) if periodic is None
                         else np.asarray(periodic, dtype=bool))
        lo = pos.min(axis=0) if box_lo is None else np.asarray(box_lo, dtype=np.float64)
        if self.periodic.any():
            if box_length is None:
                raise ParameterError("a periodic box needs box_length")
            self.box_length = np.asarray(box_length, dtype=np.float64)
            if self.n and np.any(2.0 * contact_factor * r.max()
                                 >= 0.5 * self.box_length[self.periodic]):
                raise ParameterError("the contact cutoff is at least half the periodic box "
                                     "length")
        else:
            self.box_length = np.ones(3)
        self.x = wrap_positions(pos, lo, self.box_length, self.periodic)
        self.radius = r
        if strategy == "auto":
            strategy = ("subset" if (labelled is not None and labelled < 1.5 * self.n)
                        else "all")
        self.strategy = strategy
        self._pairs = None

    @property
    def pairs(self) -> np.ndarray:
        """All touching pairs of the snapshot, each once, shape (m, 2) (computed on first
        use)."""
        if self._pairs is None:
            self._pairs = contact_pairs(self.x, self.radius, self.contact_factor,
                                        self.box_length, self.periodic)
        return self._pairs

    def clusters(self, members) -> tuple[np.ndarray, np.ndarray]:
        """Clusters of the particles selected by ``members`` (a boolean mask or indices).

        Returns
        -------
        labels : ndarray of int64, shape (n_members,)
            Cluster label of each member, in the order of ``np.flatnonzero(mask)``.
        sizes : ndarray of int64
            Number of particles with each label (singles included, size 1).
        """
        mask = np.zeros(self.n, dtype=bool)
        mask[members] = True
        idx = np.flatnonzero(mask)
        m = idx.size
        if m == 0:
            return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
        if self.strategy == "subset":
            sub = contact_pairs(self.x[idx], self.radius[idx], self.contact_factor,
                                self.box_length, self.periodic)
            labels = _components(m, sub[:, 0], sub[:, 1])
        else:
            p = self.pairs
            sub = p[mask[p[:, 0]] & mask[p[:, 1]]]
            local = np.full(self.n, -1, dtype=np.int64)
            local[idx] = np.arange(m)
            labels = _components(m, local[sub[:, 0]], local[sub[:, 1]])
        return labels, np.bincount(labels)


@dataclass(frozen=True)
class ClusterStatistics:
    r"""Tracer-cluster statistics of one labelling.

    In the paper's words (McCoy & Madras (2005), Eqs. 7, 15, 16), with all tracers counted in
    particles: ``frac_single`` is the mixing effectiveness :math:`S = m^{(0)}/m_f^{(0)}`
    (free tracers over all tracers), ``frac_in_clusters`` the intensity of segregation
    :math:`C^{(1)} = 1 - S`, ``n_clusters / n_tracer`` the scaled cluster number
    :math:`C^{(0)}`, and ``mean_cluster_size`` the scale of segregation
    :math:`C^{avg} = C^{(1)}/C^{(0)}` (tracers per cluster of two or more; singles excluded).
    """

    n_tracer: int
    n_single: int
    n_clusters: int
    mean_cluster_size: float
    largest_cluster: int
    size_counts: np.ndarray

    @property
    def frac_single(self) -> float:
        """Fraction of tracers that touch no other tracer (mixing effectiveness)."""
        return self.n_single / self.n_tracer

    @property
    def frac_in_clusters(self) -> float:
        """Fraction of tracers in clusters of two or more (intensity of segregation)."""
        return 1.0 - self.frac_single

    @classmethod
    def from_sizes(cls, sizes) -> ClusterStatistics:
        """Statistics from the sizes of all components (singles included)."""
        sizes = np.asarray(sizes, dtype=np.int64)
        if sizes.size == 0:
            raise ParameterError("no tracer particles")
        n_tracer = int(sizes.sum())
        n_single = int(np.count_nonzero(sizes == 1))
        n_clusters = int(np.count_nonzero(sizes >= 2))
        mean = float(scale_of_segregation(n_clusters, n_tracer - n_single))
        return cls(n_tracer=n_tracer, n_single=n_single, n_clusters=n_clusters,
                   mean_cluster_size=mean, largest_cluster=int(sizes.max()),
                   size_counts=np.bincount(sizes))


def tracer_clusters(positions, radius, is_tracer, contact_factor: float = 1.05, box_lo=None,
                    box_length=None, periodic=None):
    """Cluster labels and statistics of the tracers of one configuration.

    Convenience wrapper of :class:`ContactGraph` and :class:`ClusterStatistics`; returns
    ``(labels, stats)`` with one label per tracer (in index order).
    """
    graph = ContactGraph(positions, radius, contact_factor, box_lo, box_length, periodic,
                         labelled=int(np.count_nonzero(is_tracer)))
    labels, sizes = graph.clusters(np.asarray(is_tracer, dtype=bool))
    return labels, ClusterStatistics.from_sizes(sizes)


def random_relabellings(graph: ContactGraph, n_tracer: int, relabels: int,
                        rng: np.random.Generator) -> list[ClusterStatistics]:
    """Statistics of ``relabels`` random mixtures: ``n_tracer`` particles drawn at random
    (uniformly, without replacement) from all particles of the snapshot are the tracers.

    This is the random-mixture baseline: the same particle positions, the same number of
    tracers, no memory of where the tracers started.
    """
    if relabels < 1:
        raise ParameterError(f"relabels must be >= 1, got {relabels}")
    out = []
    for _ in range(relabels):
        chosen = rng.choice(graph.n, size=n_tracer, replace=False)
        _, sizes = graph.clusters(chosen)
        out.append(ClusterStatistics.from_sizes(sizes))
    return out
