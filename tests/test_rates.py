"""The one model of the rates: its record, its rate laws and the kernel's part distribution."""

import math

import numba
import numpy as np
import pytest
from scipy import stats
from scipy.special import betaln

from granmix import MixingModel, ParameterError
from granmix import rates as R


def test_record_applies_switches_and_is_frozen():
    m = MixingModel(alpha=3.0, beta=0.2, daughters=4, nu=0.5, lam=2 / 3, c00=0.01)
    r = m.rates()
    assert r == R.rates_of(m)
    assert (r.alpha, r.beta, r.daughters, r.detachment, r.attachment) == (3.0, 0.2, 4.0, 1.0, 1.0)
    assert all(isinstance(v, float) for v in r)
    with pytest.raises(AttributeError):
        r.alpha = 1.0
    off = m.with_(aggregation=False, breakage=False, attachment=False, detachment=False).rates()
    assert (off.alpha, off.beta, off.attachment, off.detachment) == (0.0, 0.0, 0.0, 0.0)
    assert R.breakage_cluster_gain(r) == pytest.approx(3 * 0.2, rel=1e-15)
    assert R.breakage_cluster_gain(off) == 0.0


def test_rate_laws():
    r = MixingModel(alpha=3.0, beta=0.2, nu=0.5, lam=2 / 3).rates()
    i = np.array([2.0, 8.0, 27.0])
    assert np.allclose(R.detachment_rate(r, i), i ** (2 / 3), rtol=1e-15)
    assert np.allclose(R.attachment_rate(r, i, 0.25), 0.25 * i ** (2 / 3), rtol=1e-15)
    assert np.allclose(R.breakage_rate(r, i), 0.2 * np.sqrt(i), rtol=1e-15)
    assert R.aggregation_rate(r) == 6.0


def test_rate_functions_compile_with_numba():
    r = MixingModel(alpha=3.0, beta=0.2, nu=1.0, lam=1.0, kernel="sum", q=2.0).rates()
    R.enable_numba()

    @numba.njit
    def total(r, i, S):
        w = R.part_marginals(r)
        return (R.detachment_rate(r, i) + R.attachment_rate(r, i, S) + R.breakage_rate(r, i)
                + R.aggregation_rate(r) + R.breakage_cluster_gain(r) + w[0] + w[3])

    py = (R.detachment_rate(r, 5.0) + R.attachment_rate(r, 5.0, 0.5) + R.breakage_rate(r, 5.0)
          + R.aggregation_rate(r) + R.breakage_cluster_gain(r) + 1.0 + 1.0)
    assert total(r, 5.0, 0.5) == pytest.approx(py, rel=1e-15)


@pytest.mark.parametrize("kw", [dict(kernel="product", q=1.0, daughters=2),
                                dict(kernel="product", q=0.3, daughters=5),
                                dict(kernel="sum", q=2.5, daughters=3),
                                dict(kernel="sum", q=1.0, daughters=2)])
def test_part_marginals_give_the_kernel_moments(kw):
    """g(n) = sum w B(a+n, b)/B(a, b) equals the kernel's g(n); g(0) = N and g(1) = 1."""
    m = MixingModel(**kw)
    w1, a1, b1, w2, a2, b2 = R.part_marginals(m.rates())
    assert w1 + w2 == m.daughters
    for n in (0.0, 1.0, 0.5, 2.0, 3.7):
        g = w1 * math.exp(betaln(a1 + n, b1) - betaln(a1, b1))
        if w2:
            g += w2 * math.exp(betaln(a2 + n, b2) - betaln(a2, b2))
        assert g == pytest.approx(m.g(n), rel=1e-12)
    assert m.g(0.0) == pytest.approx(m.daughters, rel=1e-14)
    assert m.g(1.0) == pytest.approx(1.0, rel=1e-14)
    # the integer part counts: beta-binomial with the same marginals, sum N and mean i
    i = 17
    j = np.arange(i + 1)
    p = w1 * stats.betabinom.pmf(j, i, a1, b1)
    if w2:
        p = p + w2 * stats.betabinom.pmf(j, i, a2, b2)
    assert np.allclose(p, m.fragmentation_kernel.expected_part_counts(i), rtol=1e-12, atol=1e-15)
    assert p.sum() == pytest.approx(m.daughters) and p @ j == pytest.approx(i)


def test_equal_fragments():
    r = MixingModel(kernel="equal", daughters=3).rates()
    assert r.family == R.EQUAL and R.part_marginals(r)[:3] == (3.0, math.inf, math.inf)
    assert R.dirichlet_shape(r) == (math.inf, math.inf)


def test_initial_cluster_size_is_whole_and_at_least_two():
    assert R.initial_cluster_size(MixingModel(c00=0.01), "discrete") == 100
    with pytest.raises(ParameterError, match="kmc: .*not a whole number"):
        R.initial_cluster_size(MixingModel(c00=0.03), "kmc")
    with pytest.raises(ParameterError, match=">= 2 particles"):
        R.initial_cluster_size(MixingModel(c00=1.0), "discrete")


def test_model_refuses_clusters_below_one_particle():
    with pytest.raises(ParameterError, match="below one particle"):
        MixingModel(c00=2.0, c10=1.0)
    MixingModel(c00=1.0, c10=1.0)  # one particle per cluster is allowed


def test_array_form_round_trips_in_python_and_numba():
    r = MixingModel(alpha=3.0, beta=0.2, nu=0.5, lam=2 / 3, kernel="sum", q=2.0).rates()
    a = R.as_array(r)
    assert a.dtype == np.float64 and R.from_array(a) == r
    R.enable_numba()

    @numba.njit
    def rebuilt_alpha(a):
        return R.from_array(a).alpha

    assert rebuilt_alpha(a) == 3.0
