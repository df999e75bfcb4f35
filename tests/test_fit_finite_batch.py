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


# ---------------------------------------------------------------------------------------
# The discrete candidate's intervals: Wald where the likelihood bears it out, else profile


class _FakeProfile:
    """A profile χ²(x) given in closed form (what unc.Profile computes by refits)."""

    def __init__(self, chi2, x_hat, lo=-50.0, hi=50.0):
        self.chi2, self.j, self.others = chi2, 0, []
        self.lo, self.hi = np.array([lo]), np.array([hi])
        self.best_found = (chi2(x_hat), np.array([x_hat]))
        self.y = np.array([])
        self.calls = 0

    def __call__(self, xj):
        self.calls += 1
        return self.chi2(xj)


def test_profile_ends_of_a_quadratic_profile_are_the_wald_ends():
    from granmix.fit.discrete_case import profile_ends

    delta, s = 4.0, 0.3  # χ² = 10 + ((x - 1)/s)²: the ends are 1 ± s sqrt(delta)
    prof = _FakeProfile(lambda x: 10.0 + ((x - 1.0) / s) ** 2, 1.0)
    lo, hi = profile_ends(prof, 1.0, 10.0, delta, 0.9 * s * 2.0, linear=False)
    np.testing.assert_allclose(np.log([lo, hi]), [1.0 - 2 * s, 1.0 + 2 * s], rtol=0.01)


def test_profile_end_on_a_plateau_is_open_and_the_other_end_is_found():
    """χ² levels off below the threshold on the low side (a rate whose effect vanishes as
    it goes to 0): that end is open; the high side rises steeply, far from its Wald end."""
    from granmix.fit.discrete_case import profile_ends

    def chi2(x):
        d = x - 0.0
        return 5.0 + (3.0 * (1.0 - np.exp(d)) ** 2 if d < 0 else 0.5 * d ** 4)

    prof = _FakeProfile(chi2, 0.0)
    lo, hi = profile_ends(prof, 0.0, 5.0, 4.0, 0.5, linear=False)
    assert lo is None
    assert np.log(hi) == pytest.approx(8.0 ** 0.25, rel=0.05)  # 0.5 d^4 = 4
    assert prof.calls <= 12


def test_held_column_is_left_out_and_the_others_unchanged():
    """A profile's refits need no column of the parameter it holds: none is solved for."""
    from granmix.fit.discrete_case import (
        FD_STEP,
        DiscreteObjective,
        _HeldObjective,
        discrete_candidate,
    )

    t = np.linspace(0.0, 6.0, 7)
    s = series_from_arrays(t, {"S": 0.5 * (1 - np.exp(-t / 2))}, {"S": np.full(t.size, 0.05)})
    cand = discrete_candidate(s, 0.0, 1.0, n0=8, onset=0.0)
    x = cand.to_x(TRUTH)
    full = DiscreteObjective(s, cand, FD_STEP).jacobian(x)
    obj = DiscreteObjective(s, cand, FD_STEP)
    held = _HeldObjective(obj, "beta_eff").jacobian(x)
    np.testing.assert_array_equal(held[:, :2], full[:, :2])
    assert np.all(held[:, 2] == 0.0) and obj.nfev == 2  # the base (with τ's copy) and α


@pytest.mark.slow
def test_corner_fit_of_kmc_data_gets_the_profile_interval_of_beta():
    """Seed 4 of 0:1 at P = 400 (S, kinetic term): the fit ends in the α -> 0 corner, where
    the Wald interval of β_eff (taken with α held there, [0.22, 4.0]) leaves the truth 0.05
    out. The likelihood is flat towards small β_eff: its profile interval is open below."""
    from granmix.fit.finite_batch import coverage_trial

    r = coverage_trial(0.0, 1.0, 4)["discrete"]["params"]
    value, lo, hi, ident = r["beta_eff"]
    assert r["alpha"][0] < 1e-4 and lo is None and hi > value and not ident


class _RidgeObjective:
    """χ²(u, v) = ((u - e^v)/0.1)² + (0.01 e^v)², u = ln τ, v = ln α: the fit sits at α's
    lower bound, where α has no effect (its column vanishes), and τ's Wald interval is
    ±0.196 in ln τ with the conditional path rising by exactly the threshold there. Yet the
    valley u = e^v is a ridge to any larger τ, at almost no cost in χ²: the profile of τ
    never reaches the threshold above its estimate."""

    free = ["tau", "alpha"]

    def __init__(self):
        self.series = type("S", (), {"t": np.array([0.0, 1.0])})()

    def __call__(self, x):
        u, v = x
        return np.array([(u - np.exp(v)) / 0.1, 0.01 * np.exp(v)])

    def jacobian(self, x, central=False, skip=()):
        u, v = x
        J = np.array([[1 / 0.1, -np.exp(v) / 0.1], [0.0, 0.01 * np.exp(v)]])
        for name in skip:
            J[:, self.free.index(name)] = 0.0
        return J


def _ridge_fit():
    from types import SimpleNamespace

    from granmix.fit.core import Estimate

    obj = _RidgeObjective()
    lo, hi = np.log([1e-3, 1e-8]), np.log([1e3, 1e8])
    x = np.array([0.0, lo[1]])
    se = np.array([0.1, np.inf])
    cov = np.diag([0.01, 0.0])
    params = {"tau": Estimate(1.0, 0.1, [np.exp(-0.196), np.exp(0.196)], True),
              "alpha": Estimate(1e-8, np.inf, [None, None], False)}
    a = SimpleNamespace(params=params, cov=cov, se_x=se, s2=1.0, z95=1.96)
    return SimpleNamespace(obj=obj, x=x, lo=lo, hi=hi), a


def test_wald_end_on_a_ridge_is_refitted_and_the_interval_opens():
    """The one-solve check alone keeps τ's Wald interval (the conditional path, α held at
    its bound, rises by the threshold); the refit from the ridge starts finds the valley,
    and τ's interval becomes its profile: open above, the Wald end below."""
    from granmix.fit.discrete_case import _wald_holds, checked_intervals

    fitted, a = _ridge_fit()
    delta = a.s2 * a.z95 ** 2
    assert _wald_holds(fitted.obj, fitted.x, 0, a, 0.0, delta, fitted.lo, fitted.hi)
    checked_intervals(fitted, a)
    lo, hi = a.params["tau"].ci95
    assert hi is None and not a.params["tau"].identified
    assert np.log(lo) == pytest.approx(-0.196, abs=0.01)
    assert a.params["alpha"].ci95 == [None, None]


def test_unidentified_wald_interval_is_reported_open():
    from types import SimpleNamespace

    from granmix.fit.core import Estimate
    from granmix.fit.discrete_case import checked_intervals

    fitted, a = _ridge_fit()
    a.params["alpha"] = Estimate(1e-8, 10.0, [4.47e-32, 3.14e29], False)
    checked_intervals(SimpleNamespace(**vars(fitted)), a, skip=("tau",))
    assert a.params["alpha"].ci95 == [None, None]
    assert a.params["tau"].ci95[1] == pytest.approx(np.exp(0.196))  # skipped: as given


def test_profile_that_dips_again_far_out_is_open_with_the_far_probe():
    """A profile in pieces (a second valley below the threshold a factor 100 out): the
    bracketed end holds without the probe, and the end is open with it."""
    from granmix.fit.discrete_case import PROFILE_SPAN, profile_ends

    far = np.log(PROFILE_SPAN)

    def chi2(x):
        return 10.0 + min((x / 0.3) ** 2, ((x - far) / 0.3) ** 2 + 1.0)

    closed = profile_ends(_FakeProfile(chi2, 0.0), 0.0, 10.0, 4.0, 0.6, linear=False)
    assert closed[1] is not None and np.log(closed[1]) == pytest.approx(0.6, rel=0.05)
    opened = profile_ends(_FakeProfile(chi2, 0.0), 0.0, 10.0, 4.0, 0.6, linear=False,
                          far_probe=True)
    assert opened[1] is None and np.log(opened[0]) == pytest.approx(-0.6, rel=0.05)


@pytest.mark.slow
def test_ridge_fit_of_1_0_kmc_data_holds_the_true_tau():
    """Seed 2 of 1:0 at P = 400 (S, kinetic term): the fit ends at τ ≈ 0.12 with α at its
    bound, and τ's Wald interval [0.033, 0.44] leaves out τ = 2. Refitting α and β_eff at
    τ = 2 from the truth raises χ² by far less than the threshold: the profile follows a
    ridge to the truth, and the checked interval holds it."""
    from scipy.optimize import least_squares

    from granmix.fit.discrete_case import (
        FD_STEP,
        CandidateSpec,
        DiscreteObjective,
        discrete_candidate,
        fit_discrete_case,
        fit_spec,
        warm_start,
    )
    from granmix.fit.starts import bounds

    s = kmc_series(1.0, 0.0, seed=2)
    first = fit_spec(s, CandidateSpec("discrete", 1.0, 0.0), {}, c00=1 / 400, lump_size=400,
                     fit_c00=False, onset=0.0, rtol=1e-9, intervals=False)
    total, _ = with_kinetic_noise(s, 1.0, 0.0, first.values, 400)
    kw = dict(n0=400, onset=0.0, start=warm_start(first, total, 0.0), generic_starts=False)
    wald = fit_discrete_case(total, 1.0, 0.0, intervals=False, **kw)
    checked = fit_discrete_case(total, 1.0, 0.0, **kw)
    assert wald.params["alpha"].value < 1e-6 and wald.params["tau"].ci95[1] < 1.0
    lo, hi = checked.params["tau"].ci95
    assert (lo is None or lo < 2.0) and (hi is None or hi > 2.0)
    cand = discrete_candidate(total, 1.0, 0.0, n0=400, onset=0.0)
    obj = DiscreteObjective(total, cand, FD_STEP)
    b_lo, b_hi = bounds(cand.free, float(total.t.max()))
    x_true = cand.to_x(TRUTH)
    res = least_squares(lambda y: obj(np.concatenate([x_true[:1], y])), x_true[1:],
                        bounds=(b_lo[1:], b_hi[1:]), x_scale="jac", diff_step=1e-2,
                        max_nfev=60)
    delta = checked.gof["s2"] * 1.96 ** 2
    assert 2.0 * res.cost - checked.gof["chi2"] < 0.25 * delta


def test_unverified_secant_end_falls_back_to_stepping_out():
    """A profile quadratic out to its first trial, then flat below the threshold up to a
    wall at 3: the secant steps stall on the flat part, where the profile has not risen by
    delta (that unverified point was the end). Stepping out and bisecting find the wall."""
    from granmix.fit.uncertainty import _profile_end

    delta = 4.0

    def chi2(x):
        x = abs(x)
        if x <= 1.0:
            return 10.0 + 0.6 * delta * x * x
        return 10.0 + (0.6 * delta if x < 3.0 else 2.0 * delta)

    end = _profile_end(chi2, 0.0, 10.0, delta, 1.0, 1, 20.0)
    assert end is not None and 2.9 <= end <= 3.0 + 1e-9


def test_ridge_profile_is_never_above_its_own_refit():
    """Each point of the ridge profile is the lower of the profile's own refit and the
    refit from the best ridge start: on the closed-form ridge, never above the plain
    profile's refit from the same state, and on the valley (χ² ≈ 0) where that one stays
    stuck at α's bound."""
    from granmix.fit.discrete_case import _RidgeProfile, generic_grid
    from granmix.fit.uncertainty import Profile

    fitted, a = _ridge_fit()
    obj, x = fitted.obj, fitted.x
    for u in (0.196, 1.5, 4.0):
        plain = Profile(obj, x, 0, fitted.lo, fitted.hi, a.cov, max_nfev=5)(u)
        ridge = _RidgeProfile(obj, x, 0, fitted.lo, fitted.hi, a.cov, max_nfev=5,
                              ridge_starts=generic_grid(obj, x, held=0))(u)
        assert ridge <= plain + 1e-12
    assert plain > 100.0 and ridge < 1.0  # at u = 4: stuck at the bound, on the valley
