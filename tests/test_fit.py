"""Fitting measured mixing curves: recovery, model selection, identifiability, uncertainties.

Independent checks: the closed form C1 = 1/(1+theta) (Eq. 28) for lambda = 1, exact
invariances of the moment equations derived by hand (checked here against the solvers, not
against the fitter), exact exponential data for the baseline, and Monte Carlo coverage of
the standard errors over seeded noisy trials.
"""

import math

import numpy as np
import pytest

import granmix
from granmix import fit as gf
from granmix.fit.cases import DEGENERACIES, predict
from granmix.fit.synthetic import BASE_TIMES, BASE_TRUTH, coverage_study, synthetic_series

CASES = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]


def rel_err(fit, truth, names=None):
    names = names or list(fit.params)
    return {n: abs(fit.params[n].value / truth[n] - 1.0) for n in names}


# --- the model facts the fitter relies on, checked against the solvers ---------------------
@pytest.mark.parametrize("case", CASES)
def test_exact_degeneracies_with_c00_free_leave_S_and_scale_unchanged(case):
    exps, _, combos = DEGENERACIES[case]
    k = 3.0
    p = dict(BASE_TRUTH)
    q = {n: v * k ** exps.get(n, 0) for n, v in p.items()}
    method = "analytic" if case[0] == 0 else "moments"
    opts = {"second_moment": False} if method == "analytic" else {"rtol": 1e-12, "atol": 1e-12}
    qs = ("S", "scale", "clusters")
    a = predict(*case, p, BASE_TIMES, qs, method, opts).z
    b = predict(*case, q, BASE_TIMES, qs, method, opts).z
    np.testing.assert_allclose(b["S"], a["S"], rtol=1e-8)
    np.testing.assert_allclose(b["scale"], a["scale"], rtol=1e-8)
    np.testing.assert_allclose(b["clusters"], k * a["clusters"], rtol=1e-8)  # not invariant
    for cexp in combos.values():  # the identified combinations are invariant by construction
        assert sum(cexp.get(n, 0) * exps.get(n, 0) for n in cexp) == 0


@pytest.mark.parametrize("nu", [0.0, 1.0])
def test_lambda_one_intensity_is_eq28_whatever_the_rates(nu):
    theta = BASE_TIMES / 2.0
    for alpha, beta in [(10.0, 0.05), (0.1, 3.0)]:
        v = dict(tau=2.0, alpha=alpha, beta_eff=beta, c00=1e-3)
        method = "analytic" if nu == 0 else "moments"
        opts = {"second_moment": False} if nu == 0 else {"rtol": 1e-12, "atol": 1e-12}
        z = predict(nu, 1.0, v, BASE_TIMES, ("S",), method, opts).z["S"]
        np.testing.assert_allclose(z, 1.0 / (1.0 + theta), rtol=1e-9)


# --- recovery of noise-free data -------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_noise_free_data_recovered_to_1e6(case):
    s = synthetic_series(*case, t=BASE_TIMES, quantities=("intensity", "scale"), **BASE_TRUTH)
    f = gf.fit_case(s, *case, c00=BASE_TRUTH["c00"])
    assert set(f.params) == {"tau", "alpha", "beta_eff"}
    assert max(rel_err(f, BASE_TRUTH).values()) < 1e-6, rel_err(f, BASE_TRUTH)
    assert f.fixed == {"c10": 1.0, "daughters": 2, "c00": 1e-4}
    assert f.criteria.rss < 1e-10


def test_noise_free_S_alone_identifies_all_three_for_nu_lambda_zero():
    s = synthetic_series(0.0, 0.0, t=BASE_TIMES, quantities=("intensity",), **BASE_TRUTH)
    f = gf.fit_case(s, 0.0, 0.0, c00=BASE_TRUTH["c00"])
    assert max(rel_err(f, BASE_TRUTH).values()) < 1e-6, rel_err(f, BASE_TRUTH)


@pytest.mark.slow
def test_S_alone_for_nu1_lam0_identifies_only_beta_over_tau_squared_sharply():
    """With C0_0 fixed the map (tau, beta_eff) -> (k tau, k^2 beta_eff) of DEGENERACIES
    changes S only through C0_0; the fit says so, and recovers alpha and beta_eff/tau^2."""
    s = synthetic_series(1.0, 0.0, t=BASE_TIMES, quantities=("intensity",), **BASE_TRUTH)
    f = gf.fit_case(s, 1.0, 0.0, c00=BASE_TRUTH["c00"])
    v = {n: e.value for n, e in f.params.items()}
    assert v["alpha"] == pytest.approx(10.0, rel=1e-6)
    assert v["beta_eff"] / v["tau"] ** 2 == pytest.approx(0.05 / 4.0, rel=1e-6)
    assert v["tau"] == pytest.approx(2.0, rel=1e-3)
    assert any("tau and beta_eff are strongly correlated" in w for w in f.warnings)
    # with noise the valley is open towards large tau: the fit says which combination it fixes
    noisy = synthetic_series(1.0, 0.0, t=BASE_TIMES, quantities=("S",), noise=0.05, seed=1,
                             **BASE_TRUTH)
    g = gf.fit_case(noisy, 1.0, 0.0, c00=BASE_TRUTH["c00"])
    assert any("the data fix mainly beta_eff/tau^2" in w for w in g.warnings), g.warnings
    ratio = g.params["beta_eff"].value / g.params["tau"].value ** 2
    assert ratio == pytest.approx(0.05 / 4.0, rel=0.2)


def test_lambda_one_S_alone_fits_tau_only_and_says_why():
    s = synthetic_series(1.0, 1.0, t=BASE_TIMES, quantities=("S",), **BASE_TRUTH)
    f = gf.fit_case(s, 1.0, 1.0, c00=1e-4)
    assert list(f.params) == ["tau"]
    assert f.not_identifiable == ["alpha", "beta_eff"]
    assert rel_err(f, BASE_TRUTH)["tau"] < 1e-6
    assert any("not identifiable" in w and "Eq. 28" in w for w in f.warnings)


# --- model selection -------------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_generating_case_wins_by_more_than_10_aic_on_S_and_scale(case):
    s = synthetic_series(*case, t=BASE_TIMES, quantities=("S", "scale"), noise=0.05,
                         seed=7, **BASE_TRUTH)
    report = gf.fit(s, CASES, c00=BASE_TRUTH["c00"], progress=False)
    assert (report.best.nu, report.best.lam) == case
    others = [report.delta_aic(c) for c in report.cases if c is not report.best]
    assert min(others) > 10.0, others
    assert report.indistinguishable == []
    d = report.to_dict(arrays=False)
    assert d["best"] == {"nu": case[0], "lam": case[1], "label": f"{case[0]:g}:{case[1]:g}",
                         "model": "moments"}
    # 5 % noise in log space: the residual standard deviation is recovered
    best = report.best
    assert math.sqrt(best.criteria.rss / (best.criteria.n_points - 3)) == pytest.approx(
        0.05, rel=0.15)


def test_S_alone_cannot_tell_nu_apart_for_lambda_one():
    s = synthetic_series(0.0, 1.0, t=BASE_TIMES, quantities=("S",), noise=0.05, seed=3,
                         **BASE_TRUTH)
    report = gf.fit(s, [(0, 1), (1, 1), (0, 0)], c00=1e-4, progress=False)
    assert (report.best.nu, report.best.lam) in [(0.0, 1.0), (1.0, 1.0)]
    other = (1.0, 1.0) if report.best.nu == 0 else (0.0, 1.0)
    entry = [d for d in report.indistinguishable if (d["nu"], d["lam"]) == other]
    assert entry and entry[0]["identical_predictions"]
    assert not any(d["lam"] == 0 for d in report.indistinguishable)
    text = report.to_text()
    assert "indistinguishable from it" in text and "identical predictions" in text
    assert any("S alone cannot tell" in n for n in report.notes)


# --- uncertainties ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", [(0.0, 0.0), (0.0, 1.0)])
def test_reduced_coverage_study(case):
    """The full 50-trial study is the slow test below and benchmarks/bench_fit.py."""
    r = coverage_study(*case, trials=25, progress=False)
    for name, cov in r["coverage"].items():
        # P(fewer than 21 of 25 | true coverage 0.954) = 0.7 %
        assert cov >= 0.84, (name, r["coverage"])
        z = np.array(r["z_scores"][name])
        # (estimate - truth)/se is about N(0, 1): mean within 3/sqrt(25), sd within 35 %
        assert abs(z.mean()) < 0.6 and 0.65 < z.std() < 1.35, (name, z.mean(), z.std())


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_full_coverage_study_50_trials(case):
    r = coverage_study(*case, trials=50, progress=False)
    for name, cov in r["coverage"].items():
        assert cov >= 0.9, (name, r["coverage"])


def test_sigma_column_gives_the_same_errors_as_the_residual_variance():
    s = synthetic_series(0.0, 0.0, t=BASE_TIMES, quantities=("intensity", "scale"),
                         noise=0.05, seed=11, **BASE_TRUTH)
    exact = synthetic_series(0.0, 0.0, t=BASE_TIMES, quantities=("intensity", "scale"),
                             **BASE_TRUTH)
    sigma = {c.quantity: 0.05 * e.z for c, e in zip(s.channels, exact.channels, strict=True)}
    with_sigma = gf.series_from_arrays(s.t, {c.quantity: c.measured for c in s.channels},
                                       sigma)
    a = gf.fit_case(s, 0.0, 0.0, c00=1e-4)
    b = gf.fit_case(with_sigma, 0.0, 0.0, c00=1e-4)
    for n in a.params:
        assert b.params[n].value == pytest.approx(a.params[n].value, rel=0.02)
        assert b.params[n].stderr == pytest.approx(a.params[n].stderr, rel=0.25)
    # chi2 per degree of freedom near 1 when sigma is right
    assert b.criteria.rss / (b.criteria.n_points - 3) == pytest.approx(1.0, abs=0.3)
    corr = a.correlation
    np.testing.assert_allclose(corr, corr.T)
    assert np.all(np.abs(corr) <= 1 + 1e-12)


def test_fitting_c00_names_the_exact_degeneracy_and_the_identified_combinations():
    s = synthetic_series(0.0, 0.0, t=BASE_TIMES, quantities=("intensity", "scale"),
                         **BASE_TRUTH)
    f = gf.fit_case(s, 0.0, 0.0, c00=3e-4, fit_c00=True)  # started away from the truth
    assert f.degeneracy["transform"] == "(tau, beta_eff, c00) -> (k tau, k beta_eff, k c00)"
    for n in ("tau", "beta_eff", "c00"):
        assert math.isinf(f.params[n].stderr)
    assert math.isfinite(f.params["alpha"].stderr)
    assert f.criteria.k == 3  # four fitted, one exact invariance
    ident = f.degeneracy["identified"]
    t, b, c = BASE_TRUTH["tau"], BASE_TRUTH["beta_eff"], BASE_TRUTH["c00"]
    assert ident["beta_eff/tau"]["value"] == pytest.approx(b / t, rel=1e-6)
    assert ident["c00/tau"]["value"] == pytest.approx(c / t, rel=1e-6)
    assert ident["alpha"]["value"] == pytest.approx(BASE_TRUTH["alpha"], rel=1e-6)
    assert any("exact degeneracy" in w for w in f.warnings)
    # the cluster number breaks it: all four recovered
    s2 = synthetic_series(0.0, 0.0, t=BASE_TIMES, quantities=("intensity", "clusters"),
                          **BASE_TRUTH)
    f2 = gf.fit_case(s2, 0.0, 0.0, c00=3e-4, fit_c00=True)
    assert f2.degeneracy is None
    assert max(rel_err(f2, BASE_TRUTH).values()) < 1e-6


# --- baseline and tails ----------------------------------------------------------------------
def test_exponential_baseline_recovers_exact_exponential_data():
    t = np.linspace(0.0, 400.0, 50)
    M0, k = 0.2, 0.01
    s = gf.series_from_arrays(t, {"S": 1 - (1 - M0) * np.exp(-k * t)})
    b = gf.fit_baseline(s)
    assert b.params["M0"].value == pytest.approx(M0, abs=1e-10)
    assert b.params["k"].value == pytest.approx(k, rel=1e-9)
    assert b.criteria.k == 2 and b.criteria.n_points == 50


def test_baseline_reports_an_unidentified_rate_open_as_the_candidates_do():
    """S barely moves over the record (k t <= 1e-3, far below sigma = 0.05): M0 is fixed, k
    is not. Its Wald interval in ln k is finite (so is its standard error) but spans far
    more than 1e4; like a model candidate's (``uncertainty.open_unidentified``), it is
    reported open in the fit, the JSON and the table's baseline row (it was printed as
    [2.86e-192, 3.5e+185])."""
    t = np.linspace(0.0, 1.0, 30)
    S = 1.0 - 0.5 * np.exp(-1e-3 * t)
    s = gf.series_from_arrays(t, {"S": S}, {"S": np.full(t.size, 0.05)})
    plain, delayed = gf.fit_baseline(s), gf.fit_baseline(s, onset=True)
    for b in (plain, delayed):
        k, M0 = b.params["k"], b.params["M0"]
        assert k.ci95 == [None, None] and not k.identified
        assert 2 * 1.96 * k.stderr / k.value > math.log(1e4)  # finite, a factor > 1e4 apart
        lo, hi = M0.ci95
        assert M0.identified and lo < 0.5 < hi
        assert "k is not identified by the data: its 95 % interval is [open, open]" in b.warnings
    report = gf.FitReport(series=s, cases=[], baselines=[plain, delayed], failed=[])
    assert report.to_dict(arrays=False)["baseline"]["params"]["k"]["ci95"] == [None, None]
    rows = [line for line in report.to_text().splitlines() if line.startswith("exp")]
    assert len(rows) == 2 and all("k = 0.001 ± " in r and "[open, open]" in r for r in rows)
    assert all(r.count("[open, open]") == 1 for r in rows)


def test_tail_slopes_against_table1():
    t = np.geomspace(1.0, 2e4, 80)
    s = synthetic_series(0.0, 1.0, t=t, quantities=("S", "scale"), **BASE_TRUTH)
    f = gf.fit_case(s, 0.0, 1.0, c00=1e-4)
    S_tail, scale_tail = f.tail
    assert S_tail["table1"]["text"] == "θ^-1" and scale_tail["table1"]["text"] == "θ^-1"
    assert S_tail["data_power"] == pytest.approx(-1.0, abs=0.01)
    assert scale_tail["data_power"] == pytest.approx(-1.0, abs=0.05)
    s0 = synthetic_series(0.0, 0.0, t=t, quantities=("intensity",), **BASE_TRUTH)
    f0 = gf.fit_case(s0, 0.0, 0.0, c00=1e-4)
    law = f0.tail[0]["table1"]
    # Table 1: C1 ~ exp[-theta (N-1) beta/alpha], i.e. a rate (beta_eff/alpha)/tau in 1/t
    assert law["rate_per_time"] == pytest.approx(0.05 / 10 / 2.0, rel=1e-6)
    assert f0.tail[0]["data_rate"] == pytest.approx(law["rate_per_time"], rel=0.02)
    # Table 1: C0 -> (N-1) beta/alpha for nu = 0 (Eq. 31), a limit
    s1 = synthetic_series(0.0, 0.0, t=t, quantities=("intensity", "clusters"), **BASE_TRUTH)
    f1 = gf.fit_case(s1, 0.0, 0.0, c00=1e-4)
    limit = f1.tail[1]["table1"]
    assert limit["kind"] == "limit" and limit["value"] == pytest.approx(0.005, rel=1e-6)
    assert f1.tail[1]["data_last"] == pytest.approx(0.005, rel=1e-6)


# --- fractional cases through QMOM -------------------------------------------------------------
qmom = pytest.mark.skipif(not gf.qmom_available(), reason="QMOM solver not in this build")


@qmom
def test_fractional_case_through_qmom_noise_free():
    case = (0.5, 2.0 / 3.0)
    s = synthetic_series(*case, t=BASE_TIMES, quantities=("intensity", "scale"), **BASE_TRUTH)
    f = gf.fit_case(s, *case, c00=1e-4)
    assert f.method == "qmom"
    assert max(rel_err(f, BASE_TRUTH).values()) < 1e-5, rel_err(f, BASE_TRUTH)


@qmom
def test_points_past_the_qmom_horizon_are_held_with_a_warning():
    t = np.geomspace(1.0, 3000.0, 40)  # theta up to 1500: past the horizon near theta = 970
    model = granmix.MixingModel(nu=0.5, lam=2 / 3, alpha=10, beta=0.05, c00=1e-4)
    res = granmix.solve(model, t / 2.0, method="qmom")
    assert res.stopped_at is not None
    n = len(res.theta)

    def hold(v):
        return np.concatenate([v, np.full(t.size - n, v[-1])])

    s = gf.series_from_arrays(t, {"intensity": hold(res.C1), "scale": hold(res.Cavg_norm)})
    f = gf.fit_case(s, 0.5, 2 / 3, c00=1e-4)
    assert f.held == t.size - n > 0
    assert any("predicted as the last computed value" in w for w in f.warnings)
    for name, true in [("tau", 2.0), ("alpha", 10.0), ("beta_eff", 0.05)]:
        assert f.params[name].value == pytest.approx(true, rel=1e-4)


def test_batch_predictions_agree_with_the_scalar_moment_solver():
    """The fit's moment predictions (compiled Dormand-Prince batch; stiff sets by LSODA)
    against LSODA at rtol 1e-12 on each set's own θ = t/τ grid: 1e-7 relative."""
    import granmix
    from granmix.fit.cases import is_stiff, predict_batch

    t = np.linspace(0.0, 4.0, 41)
    sets = [{"tau": 0.5, "alpha": 2.0, "beta_eff": 0.05, "c00": 1 / 82},
            {"tau": 186.0, "alpha": 1.8, "beta_eff": 3.6e4, "c00": 1 / 82},
            {"tau": 0.6, "alpha": 1e6, "beta_eff": 1.6e5, "c00": 1 / 82}]  # stiff
    for lam in (0.0, 1.0):
        preds = predict_batch(1.0, lam, sets, [t] * 3, ("S", "scale"), "moments",
                              {"rtol": 1e-9})
        for v, p in zip(sets, preds, strict=True):
            m = granmix.MixingModel(nu=1.0, lam=lam, alpha=v["alpha"], beta=v["beta_eff"],
                                    daughters=2, c00=v["c00"], c10=1.0)
            ref = granmix.solve(m, t / v["tau"], method="moments", rtol=1e-12, atol=1e-12)
            assert p.held == 0
            np.testing.assert_allclose(p.z["S"], ref.C1, rtol=1e-7)
            np.testing.assert_allclose(p.z["scale"], ref.Cavg_norm, rtol=1e-7)
    assert is_stiff(granmix.MixingModel(nu=1, lam=0, alpha=1e6, beta=1.6e5), 6.5)
    # the stiff set went through the compiled LSODA (odeint), not the fallback
    from granmix.fit.cases import _predict_stiff

    stiff = granmix.MixingModel(nu=1, lam=0, alpha=1e6, beta=1.6e5, c00=1 / 82)
    assert _predict_stiff(stiff, t / 0.6, ("S",), {"rtol": 1e-9}) is not None


def test_a_profile_end_past_its_bound_is_open_not_an_overflow():
    """A profile that starts quadratic, then all but levels off below the threshold: the
    secant's last step lies far past the search bound (where ``exp`` of it overflowed in a
    0:0 kmc trial, seed 175): the end is open."""
    import math

    from granmix.fit.uncertainty import _profile_end

    delta = 4.0

    def rise(x):
        x = abs(x)
        return 0.6 * delta * x * x if x <= 1.0 else 0.6 * delta + 1e-9 * (x - 1.0)

    bound = math.log(1e6)
    assert _profile_end(lambda x: 10.0 + rise(x), 0.0, 10.0, delta, 1.0, 1, bound) is None
    # a quadratic profile still ends where it rises by delta (x = 1/sqrt(0.6))
    end = _profile_end(lambda x: 10.0 + 0.6 * delta * x * x, 0.0, 10.0, delta, 1.0, 1, bound)
    assert end == pytest.approx(1.0 / math.sqrt(0.6), rel=1e-6)
