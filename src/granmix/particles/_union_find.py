"""numba kernel: connected components of a graph given as an edge list (union-find).

Equivalent to :func:`scipy.sparse.csgraph.connected_components` on the undirected graph,
without building a sparse matrix; the tests check the two against each other.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _find(parent, a):
    root = a
    while parent[root] != root:
        root = parent[root]
    while parent[a] != root:          # path compression
        nxt = parent[a]
        parent[a] = root
        a = nxt
    return root


@njit(cache=True)
def component_labels(m, a, b):
    """Labels 0..k-1 of the connected components of nodes 0..m-1 joined by edges (a, b),
    numbered in order of each component's smallest node."""
    parent = np.arange(m)
    for e in range(a.shape[0]):
        ra = _find(parent, a[e])
        rb = _find(parent, b[e])
        if ra != rb:
            if ra < rb:
                parent[rb] = ra
            else:
                parent[ra] = rb
    labels = np.empty(m, dtype=np.int64)
    k = 0
    for i in range(m):
        r = _find(parent, i)
        if r == i:
            labels[i] = k
            k += 1
        else:
            labels[i] = labels[r]
    return labels
