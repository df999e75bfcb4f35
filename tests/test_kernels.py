"""Fragmentation kernels (Eqs. 5a, 5b, 12): normalisation, moments, limits, discrete splits."""

import math

import numpy as np
import pytest
from scipy import integrate

from granmix.errors import ParameterError
from granmix.kernels import FragmentationKernel, make_kernel

CASES = [
    ("product", 2, 1.0),
    ("product", 3, 0.5),
    ("product", 5, 2.5),
    ("product", 30, 1.0),
    ("sum", 2, 1.0),
    ("sum", 3, 0.7),
    ("sum", 4, 3.0),
    ("sum", 10, 1.5),
]


def quad01(f):
    # integrate over u = x/x' in (0, 1) with endpoint singularities handled by QUADPACK
    val, err = integrate.quad(f, 0.0, 1.0, limit=400, epsabs=1e-13, epsrel=1e-12)
    return val


@pytest.mark.parametrize("family,N,q", CASES)
@pytest.mark.parametrize("x_parent", [1.0, 7.5])
def test_number_and_mass_normalisation(family, N, q, x_parent):
    k = make_kernel(family, N, q)
    number = quad01(lambda u: k.omega(u * x_parent, x_parent) * x_parent)
    mass = quad01(lambda u: u * x_parent * k.omega(u * x_parent, x_parent) * x_parent)
    assert number == pytest.approx(N, rel=1e-9)
    assert mass == pytest.approx(x_parent, rel=1e-9)


@pytest.mark.parametrize("family,N,q", CASES)
@pytest.mark.parametrize("n", [0.0, 0.5, 2.0, 2.0 / 3.0, 3.0, 4.5])
def test_moments_match_quadrature(family, N, q, n):
    k = make_kernel(family, N, q)
    xp = 3.0
    num = quad01(lambda u: (u * xp) ** n * k.omega(u * xp, xp) * xp)
    assert num == pytest.approx(k.g(n) * xp**n, rel=1e-8)


@pytest.mark.parametrize("family,N,q", CASES)
def test_g0_is_N_and_g1_is_one(family, N, q):
    k = make_kernel(family, N, q)
    assert k.g(0) == pytest.approx(N, rel=1e-13)
    assert k.g(1) == pytest.approx(1.0, rel=1e-13)


def test_eq12_gamma_form():
    # Eq. 12 literally, with math.gamma: independent of the log-gamma implementation
    for N, q in [(2, 1.0), (4, 0.5), (7, 3.0)]:
        k = make_kernel("product", N, q)
        for n in (2, 3, 5):
            eq12 = (
                N * math.gamma(n + q) * math.gamma(q * N) / (math.gamma(q) * math.gamma(n + N * q))
            )
            assert k.g(n) == pytest.approx(eq12, rel=1e-12)


def test_random_binary_is_two_over_parent():
    k = make_kernel("random-binary", 2, 1.0)
    x = np.linspace(0.01, 4.99, 50)
    np.testing.assert_allclose(k.omega(x, 5.0), 2.0 / 5.0, rtol=1e-12)
    assert k.g(2) == pytest.approx(2.0 / 3.0)  # 2 * int u^2 du


def test_equal_fragments_is_large_q_limit():
    N = 4
    equal = make_kernel("equal", N, 1.0)
    for n in (0.5, 2.0, 3.0):
        assert equal.g(n) == pytest.approx(N * N ** (-n), rel=1e-14)
        # product kernel with growing q approaches N^(1-n), error O(1/q)
        errs = [abs(make_kernel("product", N, q).g(n) - equal.g(n)) for q in (1e2, 1e3, 1e4)]
        assert errs[0] > errs[1] > errs[2]
        assert errs[2] < 1e-3
        ratio = errs[0] / errs[1]
        assert 8 < ratio < 12  # first-order convergence in 1/q


def test_sum_kernel_matches_printed_eq5b():
    # Eq. 5b literally, against the Beta-mixture implementation
    from scipy.special import beta as B

    N, q, xp = 4, 2.5, 2.0
    k = make_kernel("sum", N, q)
    x = np.linspace(0.05, 1.95, 20)
    u = x / xp
    printed = (
        N
        * (
            (1 / N) * u ** (q - 1) * (1 - u) ** (N - 2) / B(q, N - 1)
            + (1 - 1 / N) * (1 - u) ** (q + N - 3) / B(1, q + N - 2)
        )
        / xp
    )
    np.testing.assert_allclose(k.omega(x, xp), printed, rtol=1e-12)


@pytest.mark.parametrize("family,N,q", CASES[:6])
def test_expected_part_counts_conserve_parts_and_particles(family, N, q):
    k = make_kernel(family, N, q)
    for i in (2, 5, 40):
        p = k.expected_part_counts(i)
        assert p.sum() == pytest.approx(N, rel=1e-12)
        assert (np.arange(i + 1) * p).sum() == pytest.approx(i, rel=1e-12)


def test_split_sampling_matches_pmf():
    rng = np.random.default_rng(7)
    k = make_kernel("sum", 3, 2.0)
    i, reps = 12, 20000
    counts = np.zeros(i + 1)
    for _ in range(reps):
        parts = k.split(rng, i)
        assert parts.sum() == i
        np.add.at(counts, parts, 1)
    expected = k.expected_part_counts(i) * reps
    # chi-square-like check: each bin within 5 standard deviations
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected) + 5)


def test_unchanged_probability_random_binary():
    # Dirichlet(1,1) split of i particles: each part's count uniform on 0..i
    k = make_kernel("product", 2, 1.0)
    for i in (2, 3, 10):
        assert k.unchanged_probability(i) == pytest.approx(2.0 / (i + 1), rel=1e-12)


@pytest.mark.parametrize(
    "args,msg",
    [
        (("product", 2, 0.0), "q must be > 0"),
        (("product", 2, -1.0), "q must be > 0"),
        (("sum", 2, math.inf), "product kernel only"),
        (("random-binary", 3, 1.0), "random-binary"),
        (("nope", 2, 1.0), "kernel must be one of"),
    ],
)
def test_bad_kernels(args, msg):
    with pytest.raises(ParameterError, match=msg):
        make_kernel(*args)


def test_equal_kernel_has_no_density():
    with pytest.raises(ParameterError):
        FragmentationKernel("product", 3, math.inf).omega(0.5, 1.0)


def test_whole_moments_are_exact_products():
    """g(n) for a whole n is a finite product of the gamma-function ratios (no scipy): it
    equals 40-digit mpmath to 1e-15 where the gammaln differences lost up to 1e-8 (N = 10^6)."""
    import mpmath as mp

    from granmix.model import MixingModel

    mp.mp.dps = 40
    for kernel in ("product", "sum"):
        for N in (2, 7, 1000, 10**6):
            for q in (0.1, 1.0, 10.0):
                m = MixingModel(kernel=kernel, daughters=N, q=q)
                for n in (0, 1, 2, 3):
                    Q = mp.mpf(q)
                    if kernel == "product":
                        ref = N * mp.gamma(n + Q) * mp.gamma(N * Q) / (mp.gamma(Q)
                                                                      * mp.gamma(n + N * Q))
                    else:
                        ref = (mp.beta(Q + n, N - 1) / mp.beta(Q, N - 1)
                               + (N - 1) * mp.beta(1 + n, Q + N - 2) / mp.beta(1, Q + N - 2))
                    assert abs(m.g(n) - ref) <= 2e-15 * ref, (kernel, N, q, n)
                    assert isinstance(m.g(n), float)
    m = MixingModel(kernel="equal", daughters=5)
    assert m.g(2) == pytest.approx(m.g(np.array([2.0]))[0], rel=1e-15) == 5 * 5.0 ** -2
