"""Tracer clusters and the random baseline: configurations with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from granmix.errors import ParameterError
from granmix.particles import ClusterStatistics, ContactGraph, random_relabellings, tracer_clusters


def lattice(n, spacing=1.0, jitter=0.0, seed=0):
    """Simple cubic lattice of n^3 sites (spacing 1), optionally jittered."""
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = g * spacing + 0.5 * spacing
    if jitter:
        pos = pos + np.random.default_rng(seed).normal(0, jitter, pos.shape)
    return pos.astype(float), g


def brute_force_sizes(pos, radius, tracer, factor, box=None):
    """Component sizes of the tracer contact graph by O(n^2) distances and union-find:
    independent of the KD-tree code."""
    idx = np.flatnonzero(tracer)
    p, r = pos[idx], radius[idx]
    parent = list(range(idx.size))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a in range(idx.size):
        d = p[a + 1:] - p[a]
        if box is not None:
            per = np.isfinite(box)
            d[:, per] -= box[per] * np.round(d[:, per] / box[per])
        dist = np.sqrt((d * d).sum(axis=1))
        for b in np.flatnonzero(dist < factor * (r[a] + r[a + 1:])):
            ra, rb = find(a), find(a + 1 + b)
            if ra != rb:
                parent[ra] = rb
    roots = [find(a) for a in range(idx.size)]
    return np.sort(np.unique(roots, return_counts=True)[1])


def stats(pos, radius, tracer, factor=1.05, **kw):
    _, st = tracer_clusters(pos, np.broadcast_to(radius, (len(pos),)).astype(float), tracer,
                            factor, **kw)
    return st


def test_full_lattice_is_one_cluster_and_checkerboard_all_single():
    pos, g = lattice(6)
    r = np.full(len(pos), 0.5)
    everyone = np.ones(len(pos), bool)
    st = stats(pos, r, everyone)
    assert (st.n_clusters, st.largest_cluster, st.n_single) == (1, 216, 0)
    assert st.mean_cluster_size == 216 and st.frac_single == 0
    # checkerboard: nearest tracer neighbours at sqrt(2) > 1.05 diameters
    checker = g.sum(axis=1) % 2 == 0
    st = stats(pos, r, checker)
    assert (st.n_tracer, st.n_single, st.n_clusters) == (108, 108, 0)
    assert st.frac_single == 1 and st.mean_cluster_size == 0 and st.largest_cluster == 1
    # ... but with F = 1.5 (> sqrt 2) the diagonal neighbours touch: one cluster
    st = stats(pos, r, checker, factor=1.5)
    assert (st.n_clusters, st.largest_cluster) == (1, 108)


def test_chains_gaps_and_isolated_particles():
    r = 0.5
    x = np.concatenate([np.arange(5) * 1.0,           # chain of 5, spacing 1 (< 1.05)
                        10 + np.arange(3) * 1.04,     # chain of 3 at 1.04 d: touching
                        20 + np.arange(2) * 1.06,     # two at 1.06 d: not touching
                        [30.0], [40.0]])              # isolated
    pos = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    st = stats(pos, r, np.ones(len(x), bool))
    np.testing.assert_array_equal(st.size_counts, [0, 4, 0, 1, 0, 1])
    assert (st.n_single, st.n_clusters, st.largest_cluster) == (4, 2, 5)
    assert st.mean_cluster_size == pytest.approx(4.0)        # (5 + 3) / 2, singles excluded
    assert st.frac_single == pytest.approx(4 / 12)
    # a non-tracer in the middle of the 5-chain splits it into 2 + 2
    tracer = np.ones(len(x), bool)
    tracer[2] = False
    st = stats(pos, r, tracer)
    assert sorted(st.size_counts.nonzero()[0]) == [1, 2, 3]
    assert st.n_clusters == 3 and st.mean_cluster_size == pytest.approx(7 / 3)


def test_cluster_wrapping_across_periodic_boundary():
    """A chain crossing x = L: two clusters without periodicity, one with it."""
    L = 10.0
    x = np.array([8.0, 9.0, 9.9, 0.85, 1.85, 5.0])
    pos = np.column_stack([x, np.full(6, 5.0), np.full(6, 5.0)])
    kw = dict(box_lo=np.zeros(3), box_length=np.full(3, L))
    tracer = np.ones(6, bool)
    st = stats(pos, 0.5, tracer, **kw)
    assert st.n_clusters == 2 and st.largest_cluster == 3
    st = stats(pos, 0.5, tracer, periodic=[True, False, False], **kw)
    assert st.n_clusters == 1 and st.largest_cluster == 5 and st.n_single == 1
    # periodic in y only: x-wrap not honoured
    st = stats(pos, 0.5, tracer, periodic=[False, True, False], **kw)
    assert st.n_clusters == 2
    # positions slightly outside the box (DEM dumps between re-neighbourings) are wrapped
    pos2 = pos.copy()
    pos2[3, 0] = 10.85 - 1e-12
    pos2[4, 0] = -8.15
    st = stats(pos2, 0.5, tracer, periodic=[True, False, False], **kw)
    assert st.largest_cluster == 5
    # a lattice periodic in all directions: 6 x 6 x 6 tracers in a 6^3 box = 1 cluster, and
    # every site has exactly 6 contacts
    lp, _ = lattice(6)
    g = ContactGraph(lp, np.full(len(lp), 0.5), 1.05, np.zeros(3), np.full(3, 6.0),
                     [True] * 3)
    assert len(g.pairs) == 3 * len(lp)
    g = ContactGraph(lp, np.full(len(lp), 0.5), 1.05)
    assert len(g.pairs) == 3 * len(lp) - 3 * 36


def test_mixed_radii_use_pair_cutoff():
    # big (r = 1) and small (r = 0.25) particles
    pos = np.array([[0, 0, 0], [1.30, 0, 0],       # big-small at 1.30 < 1.05 * 1.25 = 1.3125
                    [5, 0, 0], [6.32, 0, 0],       # big-small at 1.32 > 1.3125: apart
                    [10, 0, 0], [10.52, 0, 0],     # small-small at 0.52 < 0.525
                    [15, 0, 0], [15.53, 0, 0]], dtype=float)  # small-small 0.53 > 0.525
    r = np.array([1, 0.25, 1, 0.25, 0.25, 0.25, 0.25, 0.25])
    st = stats(pos, r, np.ones(8, bool))
    assert (st.n_clusters, st.n_single) == (2, 4)
    # a small-small pair at 1.5 is within 2 F r_max = 2.1 but must not touch
    pos[7] = [16.5, 0, 0]
    pos[6] = [15.0, 0, 0]
    assert stats(pos, r, np.ones(8, bool)).n_single == 4


@pytest.mark.parametrize("periodic", [None, [True, True, False]])
@pytest.mark.parametrize("mixed", [False, True])
def test_agrees_with_brute_force_and_between_strategies(periodic, mixed):
    rng = np.random.default_rng(42)
    n, L = 600, 10.0
    pos = rng.random((n, 3)) * L
    r = rng.uniform(0.3, 0.6, n) if mixed else np.full(n, 0.45)
    tracer = rng.random(n) < 0.4
    box = np.full(3, L)
    ref = brute_force_sizes(pos, r, tracer, 1.05,
                            box=None if periodic is None else np.where(periodic, L, np.inf))
    assert ref.max() >= 4 and np.count_nonzero(ref == 1) > 20     # a non-trivial mixture
    for strategy in ("all", "subset"):
        g = ContactGraph(pos, r, 1.05, np.zeros(3), box, periodic, strategy=strategy)
        labels, sizes = g.clusters(tracer)
        np.testing.assert_array_equal(np.sort(sizes), ref)
        assert labels.shape == (tracer.sum(),)
        np.testing.assert_array_equal(np.bincount(labels), sizes)
    # the labels partition the tracers identically in both strategies
    la, _ = ContactGraph(pos, r, 1.05, np.zeros(3), box, periodic, strategy="all").clusters(
        tracer)
    lb, _ = ContactGraph(pos, r, 1.05, np.zeros(3), box, periodic, strategy="subset").clusters(
        tracer)
    pairs = set(zip(la.tolist(), lb.tolist(), strict=True))
    assert len(pairs) == len(set(la.tolist())) == len(set(lb.tolist()))


def test_random_baseline_on_periodic_lattice_matches_site_percolation():
    """Randomly labelled sites of a simple cubic lattice (coordination 6): a tracer is single
    iff its 6 neighbours are not tracers, so E[frac_single] = (1-p)^6 (to O(1/N))."""
    n, p = 16, 0.2
    pos, _ = lattice(n)
    N = len(pos)
    g = ContactGraph(pos, np.full(N, 0.5), 1.05, np.zeros(3), np.full(3, float(n)),
                     [True] * 3, strategy="all")
    k = int(round(p * N))
    rand = random_relabellings(g, k, 30, np.random.default_rng(3))
    fs = np.array([s.frac_single for s in rand])
    # hypergeometric: P(6 given neighbours all non-tracer | site is tracer)
    q = np.prod([(N - k - j) / (N - 1 - j) for j in range(6)])
    se = fs.std(ddof=1) / np.sqrt(fs.size)
    assert abs(fs.mean() - q) < 4 * se + 1e-4
    assert 0.24 < q < 0.27


def test_random_baseline_on_ring_matches_closed_form():
    """1-D ring of touching spheres: clusters are runs of tracers. P(single) = (1-p)^2 and
    the mean size of runs of >= 2 is (2-p)/(1-p) (geometric run lengths)."""
    N, p = 20000, 0.3
    x = np.arange(N) + 0.5
    pos = np.column_stack([x, np.full(N, 0.5), np.full(N, 0.5)])
    g = ContactGraph(pos, np.full(N, 0.5), 1.05, np.zeros(3), np.array([N, 10.0, 10.0]),
                     [True, False, False])
    rand = random_relabellings(g, int(p * N), 8, np.random.default_rng(5))
    fs = np.array([s.frac_single for s in rand])
    mc = np.array([s.mean_cluster_size for s in rand])
    assert abs(fs.mean() - (1 - p) ** 2) < 4 * fs.std(ddof=1) / np.sqrt(8) + 1e-3
    assert abs(mc.mean() - (2 - p) / (1 - p)) < 4 * mc.std(ddof=1) / np.sqrt(8) + 1e-3
    # every relabelling has exactly p N tracers
    assert all(s.n_tracer == int(p * N) for s in rand)


def test_union_find_matches_scipy_connected_components():
    from granmix.particles.clusters import _components, components_scipy

    rng = np.random.default_rng(9)
    for m, e in ((1, 0), (50, 0), (500, 300), (2000, 2500), (3000, 9000)):
        a, b = rng.integers(0, m, e), rng.integers(0, m, e)
        ours, ref = _components(m, a, b), components_scipy(m, a, b)
        np.testing.assert_array_equal(ours, ref)


def test_statistics_and_errors():
    st = ClusterStatistics.from_sizes([1, 1, 2, 5])
    assert (st.n_tracer, st.n_single, st.n_clusters, st.largest_cluster) == (9, 2, 2, 5)
    assert st.mean_cluster_size == 3.5 and st.frac_in_clusters == pytest.approx(7 / 9)
    with pytest.raises(ParameterError, match="no tracer"):
        ClusterStatistics.from_sizes([])
    pos, _ = lattice(3)
    with pytest.raises(ParameterError, match="contact factor"):
        ContactGraph(pos, np.full(27, 0.5), -1)
    with pytest.raises(ParameterError, match="strategy"):
        ContactGraph(pos, np.full(27, 0.5), strategy="fast")
    with pytest.raises(ParameterError, match="half the periodic box"):
        ContactGraph(pos, np.full(27, 0.5), 1.05, np.zeros(3), np.full(3, 2.0), [True] * 3)
    g = ContactGraph(pos, np.full(27, 0.5))
    with pytest.raises(ParameterError, match="relabels"):
        random_relabellings(g, 5, 0, np.random.default_rng(0))


def test_random_singles_on_real_drum_match_degree_formula():
    """For uniform random labelling of k of N particles, a particle with z contacts is a
    single tracer with probability (k/N) prod_{j<z} (N-k-j)/(N-1-j), so
    E[frac_single] = mean_i prod_{j<z_i} (N-k-j)/(N-1-j): exact, from the contact degrees
    alone. Checked on a LIGGGHTS drum snapshot, where walls and the free surface make the
    degrees uneven. (At 20 % tracers this gives about a third single tracers.)"""
    from test_particles_readers import DATA

    from granmix.particles import read_snapshots

    s = read_snapshots(DATA / "drum.dump.gz")[-1]
    g = ContactGraph(s.positions, s.radius, 1.05, strategy="all")
    z = np.bincount(g.pairs.ravel(), minlength=s.n)
    N = s.n
    for p in (0.1, 0.2):
        k = int(p * N)
        expected = np.mean([np.prod([(N - k - j) / (N - 1 - j) for j in range(zi)])
                            for zi in z])
        rand = random_relabellings(g, k, 300, np.random.default_rng(4))
        fs = np.array([r.frac_single for r in rand])
        assert abs(fs.mean() - expected) < 4 * fs.std(ddof=1) / np.sqrt(fs.size)
    assert 0.3 < expected < 0.45
