"""The discrete (integer-size) solver: exact solutions, conservation, sections vs full mode."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from granmix.errors import ParameterError
from granmix.kernels import make_kernel
from granmix.kernels import part_counts as shared_part_counts
from granmix.model import MixingModel
from granmix.solvers import solve
from granmix.solvers.discrete import (
    DiscreteSystem,
    fragment_operator,
    initial_cluster_size,
    make_grid,
)
from granmix.solvers.discrete._numba import part_counts
from granmix.solvers.discrete.solver import TRUNCATED

ONLY = dict(detachment=False, attachment=False, aggregation=False, breakage=False)


def only(*processes, **kw):
    """A model with only the named processes switched on."""
    switches = dict(ONLY)
    for p in processes:
        switches[p] = True
    return MixingModel(**switches, **kw)


# --- grid and operators -------------------------------------------------------------------
def test_grid_exact_then_geometric_with_initial_size_a_pivot():
    g = make_grid(10_000, exact_max=32, sections_per_doubling=16, max_size=10**6)
    x = g.pivots
    assert x[0] == 2 and np.all(np.diff(x) > 0)
    assert g.n_exact >= 31 and np.array_equal(x[:31], np.arange(2, 33))
    assert x[g.n_exact] - x[g.n_exact - 1] > 1
    assert 10_000 in x and x[-1] == 10**6
    assert g.size < 400  # clusters of 10^6 particles with a few hundred classes
    ratios = x[1:] / x[:-1]
    assert ratios[x[1:] > 1000].max() < 2 ** (1 / 16) * 1.001  # integer rounding aside
    full = make_grid(50, mode="full", max_size=120)
    assert full.is_exact and np.array_equal(full.pivots, np.arange(2, 121))


@pytest.mark.parametrize("kernel,N,q", [("product", 2, 1.0), ("product", 3, 2.5),
                                        ("product", 4, 0.4), ("sum", 3, 2.0),
                                        ("equal", 3, math.inf)])
def test_part_counts_match_scipy_betabinomial(kernel, N, q):
    """The one definition of the part counts, compiled and not, against scipy.stats."""
    k = make_kernel(kernel, N, q)
    for i in (2, 3, 7, 40, 333, 5000):
        j = np.arange(i + 1)
        if k.equal_fragments:
            ref = N * stats.binom.pmf(j, i, 1.0 / N)
        elif k.family == "product":
            ref = N * stats.betabinom.pmf(j, i, q, q * (N - 1))
        else:
            ref = (stats.betabinom.pmf(j, i, q, N - 1)
                   + (N - 1) * stats.betabinom.pmf(j, i, 1.0, q + N - 2))
        marg = k.part_marginals()
        for mine in (part_counts(i, *marg), k.expected_part_counts(i),
                     shared_part_counts(i, *marg)):
            big = ref > 1e-250
            np.testing.assert_allclose(mine[big], ref[big], rtol=1e-9)
            np.testing.assert_allclose(mine[~big], ref[~big], atol=1e-250)
            assert abs(mine @ j - i) < 1e-12 * i
            assert abs(mine.sum() - N) < 1e-10 * N


def test_uniform_split_is_two_over_i_plus_one():
    # random binary breakage, N = 2, q = 1: each part holds j = 0..i particles uniformly
    for i in (2, 10, 1000):
        np.testing.assert_allclose(part_counts(i, 2.0, 1.0, 1.0, 0.0, 1.0, 1.0), 2.0 / (i + 1),
                                   rtol=1e-12)


def test_fragment_operator_conserves_mass_per_break():
    m = MixingModel(kernel="sum", daughters=4, q=1.7)
    g = make_grid(5000, exact_max=16, sections_per_doubling=6, max_size=20000)
    F, free = fragment_operator(g, m)
    x = g.pivots.astype(float)
    np.testing.assert_allclose(x @ F + free, x, rtol=1e-12)
    # number of fragments: N parts minus the empty and one-particle ones
    marg = m.fragmentation_kernel.part_marginals()
    expected = [4 - sum(shared_part_counts(int(i), *marg)[:2]) for i in x[:40]]
    np.testing.assert_allclose(F.sum(axis=0)[:40], expected, rtol=1e-12)


@pytest.mark.parametrize("mode", ["sectional", "full"])
@pytest.mark.parametrize("S", [0.1, 0.95, 1.4])
def test_jacobian_matches_finite_differences(mode, S):
    rng = np.random.default_rng(7)
    m = MixingModel(nu=1.0, lam=0.5, alpha=3.0, beta=0.2, daughters=3, c00=0.01)
    g = make_grid(100, mode=mode, exact_max=8, sections_per_doubling=4, max_size=300)
    system = DiscreteSystem(m, g)
    y = np.concatenate([rng.random(g.size) * 1e-3, [S]])
    J = system.jac(0.0, y)
    Jn = np.empty_like(J)
    for j in range(y.size):
        h = 1e-6 * max(abs(y[j]), 1e-4)
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        Jn[:, j] = (system.rhs(0.0, yp) - system.rhs(0.0, ym)) / (2 * h)
    assert np.max(np.abs(J - Jn)) < 1e-5 * np.max(np.abs(J))


@pytest.mark.parametrize("mode", ["sectional", "full"])
def test_rhs_conserves_mass_and_aggregation_number(mode):
    rng = np.random.default_rng(3)
    m = MixingModel(nu=1.0, lam=1.0, alpha=5.0, beta=0.1, daughters=3, c00=0.01)
    g = make_grid(100, mode=mode, exact_max=10, sections_per_doubling=5, max_size=400)
    system = DiscreteSystem(m, g)
    x = system.x
    for S in (0.0, 0.5, 1.2):
        y = np.concatenate([rng.random(g.size) * 1e-3, [S]])
        f = system.rhs(0.0, y)
        assert abs(f[:-1] @ x + f[-1]) < 1e-13 * np.abs(f[:-1] * x).max()
    C = rng.random(g.size) * 1e-3
    C[x > 150] = 0.0  # every aggregate fits on the grid
    agg = system.aggregation_rate(C)
    assert abs(agg.sum() + m.alpha * C.sum() ** 2) < 1e-12 * m.alpha * C.sum() ** 2
    assert abs(agg @ x) < 1e-12 * m.alpha * C.sum() * (C @ x)


@pytest.mark.parametrize("compiled", [False, True])
def test_pair_list_and_convolution_aggregation_agree(compiled):
    """The pair list (numpy sparse map, or the numba loop) against np.convolve."""
    rng = np.random.default_rng(11)
    m = only("aggregation", alpha=2.0, c00=0.01)
    g = make_grid(100, mode="full", max_size=250)
    pairs = DiscreteSystem(m, g, compiled=compiled)
    pairs.by_convolution = False
    pairs._build_pairs()
    conv = DiscreteSystem(m, g)
    assert conv.by_convolution
    C = rng.random(g.size)
    np.testing.assert_allclose(pairs.aggregation_rate(C), conv.aggregation_rate(C),
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(conv.aggregation_jacobian(C), pairs.aggregation_jacobian(C),
                               rtol=1e-10, atol=1e-12)


# --- analytic benchmarks ------------------------------------------------------------------
def test_scott_constant_kernel_aggregation():
    """Pure aggregation from clusters of 2: C_{2k} = C0_0 τ^{k-1}/(1+τ)^{k+1}, τ = α C0_0 θ."""
    c00, alpha = 0.05, 1.0
    m = only("aggregation", alpha=alpha, c00=c00, c10=2 * c00)
    theta = np.array([0.0, 1.0, 5.0, 20.0])
    r = solve(m, theta, method="discrete", mode="full", max_size=300, rtol=1e-10,
              atol=1e-13)
    tau = alpha * c00 * theta
    dist = r.distribution
    for k in range(1, 30):
        exact = c00 * tau ** (k - 1) / (1 + tau) ** (k + 1)
        np.testing.assert_allclose(dist.sel(size=2 * k).values, exact, rtol=1e-5,
                                   atol=1e-12 * c00)
    np.testing.assert_allclose(dist.sel(size=3).values, 0.0, atol=1e-15)
    np.testing.assert_allclose(r.C0, c00 / (1 + tau), rtol=1e-7)
    # sections: number exact (constant kernel) and mass conserved
    rs = solve(m, theta, method="discrete", exact_max=8, sections_per_doubling=8,
               max_size=300)
    np.testing.assert_allclose(rs.C0, c00 / (1 + tau), rtol=1e-6)
    np.testing.assert_allclose(rs.C1, 2 * c00, rtol=1e-10)


def random_binary_series(L, beta_t, jmax, terms=120):
    """Expected clusters of size j (2..jmax) from one cluster of L, pure random binary breakage
    at rate β per cluster: u_j = e^{-βt} Σ_n a_{j,n} (βt)^n / n!, a_{j,n+1} = Σ_{i>=j} 2/(i+1)
    a_{i,n} (each part uniform on 0..i; the unchanged split is the i = j term)."""
    a = np.zeros(L + 1)
    a[L] = 1.0
    total = np.zeros(L + 1)
    term = 1.0
    for n in range(terms):
        total += a * term
        weighted = 2.0 * a / (np.arange(L + 1) + 1.0)
        weighted[:2] = 0.0
        a = np.cumsum(weighted[::-1])[::-1]
        term *= beta_t / (n + 1)
    return math.exp(-beta_t) * total[2:jmax + 1]


def test_pure_random_binary_breakage_series_solution():
    L, beta = 60, 0.5
    m = only("breakage", beta=beta, daughters=2, kernel="random-binary", c00=1e-3,
             c10=L * 1e-3)
    theta = np.array([0.0, 1.0, 4.0, 10.0])
    r = solve(m, theta, method="discrete", mode="full", max_size=L, rtol=1e-10)
    for k, t in enumerate(theta):
        ref = 1e-3 * random_binary_series(L, beta * t, L)
        np.testing.assert_allclose(r.distribution.values[k], ref, rtol=1e-6, atol=1e-14)
    assert r.counters["mass_defect"] < 1e-12


@pytest.mark.parametrize("lam", [0.0, 1.0])
def test_pure_detachment_death_process(lam):
    """Attachment off. λ = 0: the size falls by a Poisson number of particles;
    λ = 1: each particle leaves at rate 1, so the size is Binomial(n0, e^{-θ})."""
    n0, c00 = 40, 0.01
    m = only("detachment", lam=lam, c00=c00, c10=n0 * c00)
    theta = np.array([0.0, 0.3, 5.0, 20.0, 30.0])  # λ = 1, θ = 30: C0 = 7e-24 C0_0
    r = solve(m, theta, method="discrete", mode="full", max_size=n0, rtol=1e-10,
              atol=1e-13)
    assert r.success and r.theta.size == theta.size
    sizes = np.arange(2, n0 + 1)
    for k, t in enumerate(theta):
        if lam == 0:
            ref = c00 * stats.poisson.pmf(n0 - sizes, t)
        else:
            ref = c00 * stats.binom.pmf(sizes, n0, math.exp(-t))
        np.testing.assert_allclose(r.distribution.values[k], ref, rtol=1e-6,
                                   atol=1e-10 * c00)
    np.testing.assert_allclose(r.S + r.C1, m.c10, rtol=1e-12)
    np.testing.assert_allclose(r.extra["S_free"], r.S, atol=1e-12)


# --- conservation and agreement -----------------------------------------------------------
def integer_case_runs(n0, max_size, sections, theta):
    out = {}
    for nu, lam in [(0, 0), (0, 1), (1, 0), (1, 1)]:
        m = MixingModel(nu=nu, lam=lam, c00=1.0 / n0)
        full = solve(m, theta, method="discrete", mode="full", max_size=max_size)
        sect = [solve(m, theta, method="discrete", exact_max=32, sections_per_doubling=s,
                      max_size=max_size) for s in sections]
        out[nu, lam] = full, sect
    return out


def relative_error(a, b, significant):
    return float(np.max(np.abs(a[significant] / b[significant] - 1.0)))


def agreement(full, sect):
    """Largest relative difference of C0, C1 and Cavg while 1e-6 of the mass is in clusters."""
    sig = full.C1 > 1e-6 * full.model.c10
    return max(relative_error(getattr(sect, q), getattr(full, q), sig)
               for q in ("C0", "C1", "Cavg"))


THETA = np.concatenate([[0.0], np.geomspace(1e-2, 1e4, 33)])


@pytest.mark.slow
def test_sectional_agrees_with_full_mode_cavg100():
    runs = integer_case_runs(100, 400, (32,), THETA)
    for (nu, lam), (full, (sect,)) in runs.items():
        assert sect.counters["classes"] < full.counters["classes"] / 2
        err = agreement(full, sect)
        assert err < 1e-3, (nu, lam, err)
        for r in (full, sect):
            assert r.counters["mass_defect"] < 1e-10
            assert np.all(r.distribution.values >= 0)


@pytest.mark.slow
def test_sectional_agrees_with_full_mode_cavg1000_and_converges():
    # measured: nu = 0, lam = 1 needs 64 sections per doubling here (2.3e-3 at 32)
    runs = integer_case_runs(1000, 2000, (16, 32, 64), THETA)
    for (nu, lam), (full, sects) in runs.items():
        errs = [agreement(full, s) for s in sects]
        assert errs[-1] < 1e-3, (nu, lam, errs)
        if errs[0] > 1e-4:  # above the integration tolerance: the error must fall
            assert errs[2] < errs[1] < errs[0], (nu, lam, errs)


def test_mass_conserved_in_the_paper_case():
    m = MixingModel(nu=1, lam=0, alpha=10, beta=0.05, daughters=2, c00=1e-3)
    r = solve(m, np.geomspace(1e-2, 1e3, 12), method="discrete", max_size=8000,
              sections_per_doubling=16)
    assert r.counters["mass_defect"] < 1e-10
    np.testing.assert_allclose(r.distribution.sum("size").values, r.C0, rtol=1e-12)


@pytest.mark.parametrize("nu,lam", [(0, 0), (1, 0)])
def test_early_times_agree_with_moments_better_for_larger_clusters(nu, lam):
    """At the same number of breakages per initial cluster, θ β (C^avg_0)^ν, the discrete and
    moment models differ by O(1/C^avg_0)."""
    errs = []
    for cavg0 in (1e2, 1e3, 1e4):
        m = MixingModel(nu=nu, lam=lam, c00=1.0 / cavg0)
        theta = np.array([0.0, 0.03, 0.1]) / (m.beta * cavg0 ** nu)
        d = solve(m, theta, method="discrete", max_size=int(4 * cavg0))
        mo = solve(m, theta, method="moments")
        errs.append(max(np.max(np.abs(d.C0 / mo.C0 - 1)), np.max(np.abs(d.C1 / mo.C1 - 1))))
    assert errs[0] > 3 * errs[1] > 9 * errs[2]
    assert errs[2] < 2e-4


# --- refusals -----------------------------------------------------------------------------
def test_refuses_fractional_initial_clusters():
    with pytest.raises(ParameterError, match="not a whole number"):
        solve(MixingModel(c00=0.3, c10=1.0), [0, 1], method="discrete")
    with pytest.raises(ParameterError, match=">= 2"):
        initial_cluster_size(MixingModel(c00=1.0, c10=1.0))
    with pytest.raises(ParameterError, match="mode"):
        solve(MixingModel(c00=0.01), [0, 1], method="discrete", mode="exactish")
    with pytest.raises(ParameterError, match="max_size"):
        solve(MixingModel(c00=0.01), [0, 1], method="discrete", max_size=50)
    with pytest.raises(ParameterError, match="sections_per_doubling"):
        solve(MixingModel(c00=0.01), [0, 1], method="discrete", sections_per_doubling=0)


@pytest.mark.parametrize("S", [0.0, 0.3, 0.999, 1.6])
def test_compiled_drift_matches_numpy(S):
    rng = np.random.default_rng(5)
    m = only("detachment", "attachment", lam=0.7, c00=0.01)
    g = make_grid(100, exact_max=6, sections_per_doubling=3, max_size=500)
    system = DiscreteSystem(m, g, compiled=True)
    y = np.concatenate([rng.random(g.size) * 1e-3, [S]])
    y[5] = 0.0
    assert system.compiled
    np.testing.assert_allclose(system.rhs(0.0, y), system.rhs_numpy(0.0, y), rtol=1e-12,
                               atol=1e-18)


@pytest.mark.parametrize("kernel,N,q", [("product", 3, 2.5), ("sum", 3, 0.7),
                                        ("equal", 4, math.inf), ("product", 2, 30.0),
                                        ("sum", 20, 0.18)])
def test_quadrature_fragment_operator_matches_the_sum_over_every_size(kernel, N, q):
    """Parents above EXACT_PARENT take O(classes) per column (exact ends, graded quadrature);
    the compiled loop sums the pmf over every fragment size (O(i)): they agree to 1e-9."""
    from granmix import rates
    from granmix.solvers.discrete._numba import fragment_matrix
    from granmix.solvers.discrete.fragments import EXACT_PARENT

    m = MixingModel(kernel=kernel, daughters=N, q=q)
    g = make_grid(10000, exact_max=12, sections_per_doubling=5, max_size=40000)
    assert g.pivots[-1] > 4 * EXACT_PARENT
    F, free = fragment_operator(g, m)
    Fa, fa = fragment_matrix(g.pivots, *rates.part_marginals(rates.rates_of(m)))
    np.testing.assert_allclose(F, Fa, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(free, fa, rtol=1e-9, atol=1e-14)
    x = g.pivots.astype(float)
    np.testing.assert_allclose(x @ F + free, x, rtol=1e-13)


def test_numpy_and_numba_solves_agree():
    m = MixingModel(nu=1, lam=0.5, c00=1e-3)
    theta = np.array([0.0, 0.5, 5.0, 50.0])
    a = solve(m, theta, method="discrete", max_size=4000, compiled=True, rtol=1e-10)
    b = solve(m, theta, method="discrete", max_size=4000, rtol=1e-10)
    np.testing.assert_allclose(b.distribution.values, a.distribution.values, rtol=1e-7,
                               atol=1e-14)


def test_automatic_max_size_follows_aggregation_and_warns_when_fixed():
    """C0_0 above (N-1)β/α: aggregation carries mass far above the initial size."""
    m = MixingModel(nu=0, lam=0, c00=0.01)
    theta = np.array([0.0, 10.0, 60.0])
    auto = solve(m, theta, method="discrete")
    assert auto.counters["max_size_extensions"] >= 1
    assert auto.counters["top_octave_mass"] < 1e-6 and "warning" not in auto.message
    fixed = solve(m, theta, method="discrete", max_size=300)
    assert fixed.counters["top_octave_mass"] > 1e-3 and "raise --max-size" in fixed.message
    assert fixed.status == TRUNCATED and not fixed.success
    assert "max size 300" in fixed.counters["warnings"]
    # number and mass stay exact on the truncated grid; the moments differ
    assert fixed.counters["mass_defect"] < 1e-12
    assert abs(fixed.C1[-1] / auto.C1[-1] - 1) > 1e-3
