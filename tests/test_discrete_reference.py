"""The discrete solver's defaults against independent references (issue 17, "right by default").

* the fully discrete mode (one class per integer size, integrated to rtol 1e-9) for the four
  integer cases at initial size 100, and at 1000 the sectional solve at the default's
  density with rtol 1e-9 plus the error bound from the observed convergence of three
  densities;
* a converged sectional solve (64 sections per doubling, checked against 32) at
  C^avg_0 = 10^4 (Figure 5);
* the exact moments of pure random binary breakage, from the series solution of the
  integer-size equations (``random_binary_series``, independent of the solver's code);
* the late decay without an isolated eigenmode (ν = 0, λ = 1), against a solve at 100x
  tighter tolerances: the rows printed are values, not integration noise.

The default suite runs the pure-breakage check at 1000 particles; the rest are slow
(the full mode at 100 particles takes 10 s to several minutes per case).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_discrete import only, random_binary_series

from granmix.model import MixingModel
from granmix.solvers import solve

THETA = np.concatenate([[0.0], np.geomspace(0.1, 1000.0, 9)])


def largest_error(r, ref, floor=1e-12):
    """Largest relative difference of C0, C1, C2 over the common rows (C0 above floor C0_0)."""
    n = min(r.theta.size, ref.theta.size)
    ok = ref.C0[:n] > floor * ref.C0[0]
    return max(float(np.max(np.abs(a[:n][ok] / b[:n][ok] - 1)))
               for a, b in ((r.C0, ref.C0), (r.C1, ref.C1), (r.C2, ref.C2)))


def assert_within_estimate(r, exact, names=("C0", "C1", "C2")):
    for name, value in zip(names, exact, strict=True):
        got = getattr(r, name)
        assert np.all(np.abs(got - value) <= r.extra[f"{name}_err"] + 1e-12 * np.abs(value))


@pytest.mark.parametrize("L,theta", [
    (1000, [0.0, 1.0, 4.0, 10.0]),
    pytest.param(10000, [0.0, 1.0, 4.0, 10.0, 30.0], marks=pytest.mark.slow),
])
def test_pure_breakage_moments_are_exact_to_the_accuracy(L, theta):
    """Random binary breakage at rate β per cluster (ν = 0): C0, C1, C2 from the series."""
    beta = 0.5
    m = only("breakage", beta=beta, daughters=2, kernel="random-binary", c00=1.0 / L,
             c10=1.0)
    r = solve(m, theta, method="discrete")
    assert r.success
    sizes = np.arange(2, L + 1.0)
    exact = np.array([[u.sum(), sizes @ u, (sizes * sizes) @ u] for u in (
        random_binary_series(L, beta * t, L, terms=int(2 * beta * t) + 60) / L
        for t in theta)]).T
    for got, ref in zip((r.C0, r.C1, r.C2), exact, strict=True):
        assert np.max(np.abs(got / ref - 1)) < 1e-3
    assert_within_estimate(r, exact)
    assert r.counters["error_estimate"] <= 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("nu,lam", [(1.0, 1.0), (1.0, 0.0), (0.0, 0.0), (0.0, 1.0)])
def test_default_meets_the_accuracy_against_the_full_mode(nu, lam):
    m = MixingModel(nu=nu, lam=lam, c00=1.0 / 100)
    full = solve(m, THETA, method="discrete", mode="full", rtol=1e-9, atol=1e-13,
                 time_limit=3000.0)
    r = solve(m, THETA, method="discrete")
    assert r.success and full.theta.size >= 4
    assert largest_error(r, full) < 1e-3
    assert r.counters["error_estimate"] <= 1e-3


def extrapolated_error(model, theta, density):
    """The error of a sectional solve at ``density`` sections per doubling (rtol 1e-9), from
    the observed convergence: with d1 = |f(density/4) - f(density/2)| and
    d2 = |f(density/2) - f(density)| (largest relative differences of C0, C1, C2) falling
    geometrically by q = d1/d2 >= 2 per doubling, the error left at ``density`` is at most
    d2/(q - 1). Returns (that bound, the solve at ``density``)."""
    f = [solve(model, theta, method="discrete", sections_per_doubling=s, rtol=1e-9,
               atol=1e-13) for s in (density // 4, density // 2, density)]
    d1, d2 = largest_error(f[0], f[1]), largest_error(f[1], f[2])
    q = d1 / d2
    assert q >= 2.0, (d1, d2)
    return d2 / (q - 1.0), f[2]


@pytest.mark.slow
@pytest.mark.parametrize("nu,lam", [(1.0, 1.0), (1.0, 0.0), (0.0, 0.0), (0.0, 1.0)])
def test_default_meets_the_accuracy_at_1000_particles(nu, lam):
    """At 1000 particles the full mode (4000 classes and more, a dense Jacobian) takes hours:
    the reference is the sectional solve at the default's own density with rtol 1e-9, and
    its error bound from the observed convergence of three densities
    (:func:`extrapolated_error`). ν = 0, λ = 1 converges slowest (the default takes 128
    sections per doubling there: 32 against 64 differ by 4e-3, 64 against 128 by 1.3e-3)."""
    m = MixingModel(nu=nu, lam=lam, c00=1.0 / 1000)
    theta = THETA[THETA <= 10.0]
    r = solve(m, theta, method="discrete")
    assert r.success and r.counters["error_estimate"] <= 1e-3
    bound, ref = extrapolated_error(m, theta, r.settings["sections_per_doubling"])
    assert ref.success and ref.theta.size == theta.size
    assert largest_error(r, ref) + bound < 1e-3


@pytest.mark.slow
def test_figure5_default_against_a_converged_sectional_reference():
    """C^avg_0 = 10^4: the reference is 64 sections per doubling at rtol 1e-9 (128, about
    1500 classes with a dense Jacobian, did not finish within a session), shown converged
    by its distance from 32 sections as at 1000 particles."""
    m = MixingModel(nu=1.0, lam=0.0, alpha=10.0, beta=0.05, daughters=2, c00=1e-4)
    theta = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 40)])
    ref = solve(m, theta, method="discrete", sections_per_doubling=64, rtol=1e-9,
                atol=1e-13)
    half = solve(m, theta, method="discrete", sections_per_doubling=32, rtol=1e-9,
                 atol=1e-13)
    r = solve(m, theta, method="discrete")
    assert r.success and r.theta.size == theta.size and ref.theta.size == theta.size
    assert largest_error(half, ref, floor=1e-300) < 5e-4
    assert largest_error(r, ref, floor=1e-300) < 8e-4


@pytest.mark.slow
def test_late_decay_without_an_isolated_mode_is_values_not_noise():
    """ν = 0, λ = 1 (the leading mode moves with the top of the grid: no eigenmode check);
    the issue's noise command's rows against 100x tighter tolerances."""
    m = MixingModel(nu=0.0, lam=1.0, c00=0.01)
    theta = [0.0, 100.0, 300.0, 1000.0]
    r = solve(m, theta, method="discrete")
    tight = solve(m, theta, method="discrete", sections_per_doubling=r.settings[
        "sections_per_doubling"], rtol=1e-8, atol=1e-12)
    assert r.success and r.theta.size == 4
    assert largest_error(r, tight) < 1e-3
    assert r.counters["eigenmode_from"] is None
