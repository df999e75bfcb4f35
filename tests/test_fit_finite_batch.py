"""The finite batch's kinetic noise term (granmix.fit.kinetic) and its use in the fits of
kmc data at P = 400 (issue 12)."""

import numpy as np
import pytest

from granmix.errors import ParameterError
from granmix.fit.data import series_from_arrays
from granmix.fit.finite_batch import TIMES, TRUTH, kinetic_scatter, kmc_series
from granmix.fit.kinetic import batch_runs, kinetic_sd, with_kinetic_noise
from granmix.model import MixingModel
from granmix.solvers import solve


def _series(t, quantities, sigma=0.01):
    return series_from_arrays(t, {q: np.zeros(t.size) for q in quantities},
                              {q: np.full(t.size, sigma) for q in quantities})


def test_kinetic_term_of_a_lump_of_two_is_a_bernoulli_variable():
    """A lump of 2 is whole until its first event (detachment or breakage) frees both
    tracers, and then nothing happens again: S is 0 or 1, so Var(S) = p(1 - p) with p the
    chance that the lump has gone, which an independent ensemble's mean gives."""
    t = np.linspace(0.0, 3.0, 13)
    values = {"tau": 2.0, "alpha": 10.0, "beta_eff": 0.5}
    sd = kinetic_sd(_series(t, ["S"]), 1.0, 0.0, values, 2)["S"]
    m = MixingModel(alpha=10.0, beta=0.5, daughters=2, nu=1.0, lam=0.0, c00=0.5, c10=1.0)
    p = solve(m, t / 2.0, method="kmc", particles=2, runs=2000, seed=99, workers=1,
              progress=False).S
    # the SD of R = 200 Bernoulli draws has a relative error of sqrt((1 - 4pq)/(4pqR)),
    # at most 5 % for 0.2 < p < 0.8: 0.2 is four of those
    mid = (p > 0.2) & (p < 0.8)
    assert mid.sum() >= 5
    np.testing.assert_allclose(sd[mid], np.sqrt(p * (1 - p))[mid], rtol=0.2)
    assert sd[0] == 0.0


def test_kinetic_term_is_the_scatter_of_independent_runs():
    """At the same parameters, the term (200 runs, its fixed seed) matches the scatter of
    200 other runs, S and the scale, within the sampling error of two SDs (about 7 %)."""
    t = TIMES[::4]
    s = _series(t, ["S", "scale"])
    sd = kinetic_sd(s, 0.0, 1.0, TRUTH, 400)
    S, C0, C1 = batch_runs(0.0, 1.0, TRUTH, t / TRUTH["tau"], 400, runs=200, seed=4321)
    scale = np.where(C0 > 0, C1 / np.where(C0 > 0, C0, 1.0) / 400, np.nan)
    indep = {"S": S.std(axis=0, ddof=1), "scale": np.nanstd(scale, axis=0, ddof=1)}
    for q in ("S", "scale"):
        ok = indep[q] > 0
        ratio = sd[q][ok] / indep[q][ok]
        assert 0.75 < np.median(ratio) < 1.33 and np.all((ratio > 0.6) & (ratio < 1.6)), (
            q, ratio)
    # the scale's kinetic term dwarfs the relabellings' sigma_scale (4e-4) at 400 tracers
    assert np.median(sd["scale"][1:]) > 30 * 4e-4


def test_kinetic_noise_adds_in_quadrature_and_needs_sigma_columns():
    t = TIMES[::8]
    s = _series(t, ["S"], sigma=0.03)
    total, sd = with_kinetic_noise(s, 0.0, 1.0, TRUTH, 400)
    np.testing.assert_allclose(total.channels[0].sigma ** 2, 0.03 ** 2 + sd["S"] ** 2)
    np.testing.assert_array_equal(total.channels[0].measured, s.channels[0].measured)
    assert "kinetic" in total.sigma_source
    bare = series_from_arrays(t, {"S": np.zeros(t.size)})
    with pytest.raises(ParameterError, match="sigma columns"):
        with_kinetic_noise(bare, 0.0, 1.0, TRUTH, 400)


def test_kinetic_term_follows_the_onset():
    """Before the onset t0 the batch is the initial lump: no scatter; after it the term is
    the one of the shifted times."""
    t = np.linspace(0.0, 30.0, 7)
    s = _series(t, ["S"])
    late = kinetic_sd(s, 0.0, 1.0, dict(TRUTH, t0=10.0), 400)["S"]
    after = t > 10.0
    shifted = kinetic_sd(_series(t[after] - 10.0, ["S"]), 0.0, 1.0, TRUTH, 400)["S"]
    assert np.all(late[~after] == 0.0) and np.all(late[after] > 0.0)
    np.testing.assert_allclose(late[after], shifted)


@pytest.mark.slow
@pytest.mark.parametrize("nu,lam", [(0.0, 0.0), (0.0, 1.0)])
def test_kinetic_term_at_the_fitted_parameters_matches_the_true_scatter(nu, lam):
    """The plug-in term of one noisy kmc series (S and scale, fitted by the discrete model)
    against the scatter of 400 independent runs at the truth: median ratio over the times."""
    from granmix.fit.finite_batch import fit_both

    truth = kinetic_scatter(nu, lam, runs=400, seed=77_000)
    ratios = []
    for seed in range(6):
        s = kmc_series(nu, lam, seed=seed, quantities=("S",))
        f = fit_both(s, nu, lam, 400)["discrete"]
        sd = kinetic_sd(s, nu, lam, f.values, 400)["S"]
        ok = truth["sd_S"] > 0
        ratios.append(float(np.median(sd[ok] / truth["sd_S"][ok])))
    print(nu, lam, np.round(ratios, 3))
    assert 0.5 < np.median(ratios) < 2.0, ratios
