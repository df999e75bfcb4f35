"""compare's same-rates test with the finite batch's kinetic covariance
(granmix.fit.kinetic_test): its pieces against closed forms and known distributions."""

import json

import numpy as np
import pytest
from scipy import linalg

from granmix import io
from granmix.fit.kinetic_test import (
    MIN_ALIVE,
    Factor,
    WhitenedFit,
    ar1_covariance,
    measurement_lag1,
    pairwise_covariance,
)
from granmix.fit.synthetic import ar1_noise


def test_ar1_covariance_is_that_of_the_ar1_generator():
    # the sample covariance of 4000 draws of synthetic.ar1_noise (an independent generator)
    rng = np.random.default_rng(0)
    draws = np.array([ar1_noise(rng, 6, 0.42) for _ in range(4000)]) * 0.5
    want = ar1_covariance(np.full(6, 0.5), 0.42)
    np.testing.assert_allclose(np.cov(draws.T), want, atol=0.02)  # ~4 se of a covariance


def test_pairwise_covariance_counts_only_the_runs_that_have_both_values():
    rng = np.random.default_rng(4)
    D = rng.normal(size=(50, 3))
    D -= D.mean(axis=0)
    np.testing.assert_allclose(pairwise_covariance(D), np.cov(D.T), rtol=1e-12)
    D[30:, 2] = np.nan  # 20 runs without the third value (their scale ended)
    V = pairwise_covariance(D)
    assert V[2, 2] == pytest.approx(np.sum(D[:30, 2] ** 2) / 29)
    assert V[0, 2] == pytest.approx(np.sum(D[:30, 0] * D[:30, 2]) / 29)
    assert V[0, 0] == pytest.approx(np.sum(D[:, 0] ** 2) / 49)


@pytest.mark.parametrize("rho", [0.0, 0.42, 0.8])
def test_measurement_lag1_recovers_rho_under_a_smooth_deviation(rho):
    # AR(1) noise plus a smooth (kinetic-like) drift: the first differences' lag-1
    # correlation is -(1 - rho)/2, so rho = 1 + 2c; 40 blocks of 60 points
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 1.0, 60)
    blocks = [ar1_noise(rng, 60, rho) + 0.3 * np.sin(2 * t + rng.uniform(0, 6))
              for _ in range(40)]
    assert measurement_lag1(blocks) == pytest.approx(rho, abs=0.06)


class _Linear:
    """A series' objective linear in x = (3 rates, onset): residuals A x - y."""

    def __init__(self, A, y):
        self.A, self.y, self.n = A, y, y.size

    def __call__(self, x):
        return self.A @ x - self.y

    def jacobian(self, x):
        return self.A


class _Joint:
    def __init__(self, objectives):
        self.objectives, self.n_shared, self.onset = objectives, 3, True


def _linear_case(rng, V_factor, n=30, groups_of=(0, 0, 0, 1, 1, 1)):
    A = [rng.normal(size=(n, 4)) for _ in groups_of]
    y = [V_factor @ rng.standard_normal(n) for _ in groups_of]  # H0 true: every x = 0
    joint = _Joint([_Linear(a, b) for a, b in zip(A, y, strict=True)])
    return joint, A, y


def _closed_form_q(A, y, L, unit_of, units):
    """min over the grouping of sum_k |L^-1 (A_k x_k - y_k)|^2 by one linear least squares."""
    rows, cols = [], units * 3 + len(A)
    for k, (a, b) in enumerate(zip(A, y, strict=True)):
        X = np.zeros((a.shape[0], cols))
        X[:, unit_of[k] * 3:unit_of[k] * 3 + 3] = a[:, :3]
        X[:, units * 3 + k] = a[:, 3]
        rows.append((linalg.solve_triangular(L, X, lower=True),
                     linalg.solve_triangular(L, b, lower=True)))
    X = np.vstack([r[0] for r in rows])
    z = np.concatenate([r[1] for r in rows])
    beta, *_ = np.linalg.lstsq(X, z, rcond=None)
    return float(np.sum((z - X @ beta) ** 2))


def test_whitened_fits_are_generalised_least_squares_in_a_linear_model():
    """Each nested fit's Q equals the closed-form GLS residual sum in the metric V^-1 (an
    AR(1) plus rank-one covariance): shared rates, each group's, each series'."""
    rng = np.random.default_rng(2)
    n = 30
    u = rng.normal(size=n)
    V = ar1_covariance(np.full(n, 0.5), 0.6) + np.outer(u, u)
    L = linalg.cholesky(V, lower=True)
    joint, A, y = _linear_case(rng, L, n)
    lo, hi = np.full(9, -1e3), np.full(9, 1e3)
    for unit_of, units in (([0] * 6, 1), ([0, 0, 0, 1, 1, 1], 2), (list(range(6)), 6)):
        fit = WhitenedFit(joint, [Factor(L)] * 6, unit_of)
        q, _ = fit.fit([fit.expand(np.zeros(9))], *fit.bounds(lo, hi))
        assert q == pytest.approx(_closed_form_q(A, y, L, unit_of, units), rel=1e-6)


def test_whitening_leaves_out_the_points_where_most_runs_have_dissolved(monkeypatch):
    """A scale point where fewer than MIN_ALIVE of the kmc runs still hold a cluster has a
    variance set by the few left (none left: only the sigma column's), so it is left out;
    on the points kept the factor is the Cholesky factor of the pairwise covariance plus
    the AR(1) columns, computed here independently with numpy."""
    from types import SimpleNamespace

    from granmix.fit import kinetic, kinetic_test

    rng = np.random.default_rng(3)
    runs, m = 400, 6
    dev_S = rng.normal(size=(runs, m)) * 0.05
    dev_scale = rng.normal(size=(runs, m)) * 0.1
    alive = np.array([1.0, 1.0, 1.0, 0.95, 0.5, 0.0])  # share of runs with a scale left
    for j, share in enumerate(alive):
        dev_scale[int(share * runs):, j] = np.nan
    monkeypatch.setattr(kinetic, "kinetic_deviations",
                        lambda *a, **k: {"S": dev_S, "scale": dev_scale})
    channels = [SimpleNamespace(quantity="S", lin_sigma=np.full(m, 0.02)),
                SimpleNamespace(quantity="scale", lin_sigma=np.full(m, 0.01))]
    series = SimpleNamespace(t=np.arange(m, dtype=float), channels=channels)
    obj = SimpleNamespace(values=lambda x: {}, row_weights=np.ones(2 * m))
    spec = SimpleNamespace(nu=0.0, lam=0.0)
    f = kinetic_test.whitening(obj, None, series, {"S": 0.02, "scale": 0.01}, spec, 400,
                               rho=0.4, runs=runs)
    keep = np.r_[np.ones(m, bool), alive >= MIN_ALIVE]
    np.testing.assert_array_equal(f.keep, keep)
    assert f.left_out == 2 and f.n == 10
    D = np.hstack([dev_S / 0.02, dev_scale / 0.01])[:, keep]
    X = np.where(np.isfinite(D), D, 0.0)
    n = np.isfinite(D).T.astype(float) @ np.isfinite(D).astype(float)
    V = X.T @ X / (n - 1) + linalg.block_diag(ar1_covariance(np.ones(m), 0.4),
                                              ar1_covariance(np.ones(4), 0.4))
    np.testing.assert_allclose(f.L @ f.L.T, V, rtol=1e-9)
    r = rng.normal(size=2 * m)
    np.testing.assert_allclose(f(r), np.linalg.solve(f.L, r[keep]), rtol=1e-10)


def test_compare_runs_it_with_fixed_onsets_and_a_lump_and_identical_groups_give_t_0(
        monkeypatch):
    """End to end in compare: two groups holding the same two series share every fit, so
    T = 0 and p_same = 1 (the nested fits start each from the one before); the replicate
    test stays beside it; without a lump size the test says why it is not run."""
    from granmix.fit import compare as cmp
    from granmix.fit import kinetic_test
    from granmix.fit.synthetic import synthetic_series

    monkeypatch.setattr(kinetic_test, "RUNS", 300)  # the default's 2000, fewer for speed
    a = [synthetic_series(0.0, 0.0, tau=0.006, alpha=10.0, beta_eff=0.05, c00=1 / 40,
                          t=np.linspace(0.0, 4.0, 25), quantities=("S", "scale"),
                          sigma={"S": 0.03, "scale": 0.004}, seed=k) for k in range(2)]
    r = cmp.compare({"a": a, "b": list(a)}, "0:0", onset=0.0, lump_size=40, n_boot=10,
                    progress=False)
    kin = r.test["kinetic"]
    assert r.test["test"] == "kinetic covariance" and r.p_same == kin["p_kinetic"]
    assert kin["runs"] == 300
    assert kin["rates"]["T"] < 1e-3 and r.p_same > 0.99  # to the fits' tolerance (ftol 1e-8)
    assert kin["tau"]["T"] < 1e-3
    assert r.test["p_replicates"] is not None
    text = r.to_text()
    assert "the finite batch's kinetic covariance" in text and "same tau alone?" in text
    assert "every series' onset is held at 0 (--onset)" in text
    d = kin["detectable_tau_ratio"]
    assert d["ratio"] > 1 and f"a tau ratio of {d['ratio']:.3g}" in text
    assert json.loads(io.to_json(r.to_dict()))["test"]["kinetic"]["detectable_tau_ratio"] == d
    # p_same does not reject: the warning says what these series' noise could have shown
    assert any(f"finds a tau ratio of {d['ratio']:.3g} in 80 %" in w for w in r.user_warnings)
    skipped = cmp._kinetic(a, {"a": a, "b": a}, None, "0:0", cmp.case_spec(r.groups["a"], "0:0"),
                           None, [None] * 4, None, 0.0, 1e-9, print)  # no lump size
    assert skipped["p_kinetic"] is None and "lump size" in skipped["why"]


@pytest.mark.parametrize("df", [0, 4, 12])
def test_detectable_ratio_is_found_with_its_power_by_simulation(df):
    """The ratio detectable_ratio gives is rejected by the two-sided t test on df (normal
    for df = 0) in 80 % of 40 000 simulated estimates, each ln r + se Z with its own se
    estimate scaled by chi2_df/df: numpy draws, no noncentral t."""
    from scipy import stats

    from granmix.fit.kinetic_test import detectable_ratio

    se = 0.1
    r = detectable_ratio(se, df)
    rng = np.random.default_rng(5)
    z = np.log(r) / se + rng.standard_normal(40_000)
    if df:
        z /= np.sqrt(rng.chisquare(df, z.size) / df)
        crit = stats.t.isf(0.025, df)
    else:
        crit = stats.norm.isf(0.025)
    assert np.mean(np.abs(z) > crit) == pytest.approx(0.8, abs=0.006)  # ~3 se of 40 000
    # the normal's closed form, and more degrees of freedom ask less of the data
    if df == 0:
        assert np.log(r) / se == pytest.approx(1.959964 + 0.841621, rel=1e-6)
    assert detectable_ratio(se, 40) < detectable_ratio(se, 12) < detectable_ratio(se, 4)


def test_scatter_point_finds_the_variance_the_residuals_have_along_a_flat_direction(
        monkeypatch):
    """Two rates whose sum alone sets the curve (the flat direction v = (1, -1)/√2, as α and
    β_eff scaled together at case 0:0), while the runs' variance along v is e^(2u), u =
    (x_0 - x_1)/√2: the independence deviance Σ r²/e^(2u) + 2u is least at e^(2u) = the
    mean of r², a closed form the search must reach from 2.6 ln units away; a point within
    the deviance's tolerance of it, a curve that fixes both rates at their fit, and a
    plateau, are kept."""
    from types import SimpleNamespace

    from granmix.fit import kinetic_test

    rng = np.random.default_rng(5)
    m, runs = 40, 50
    Z = rng.normal(size=(runs, m))
    Z *= np.sqrt((runs - 1) / np.sum(Z ** 2, axis=0))  # each point's variance exactly 1
    monkeypatch.setattr(kinetic_test, "_deviations", lambda o, xk, *a, **k: (
        np.exp((xk[0] - xk[1]) / np.sqrt(2.0)) * Z, np.zeros(m)))

    class Obj:
        def __init__(self, coef, y):
            self.coef, self.y = coef, y

        def __call__(self, xk):
            return self.y - self.coef @ xk

    def case(coefs, x):
        objs = [Obj(c, c @ x + 0.3 * rng.normal(size=m)) for c in coefs]
        jac = np.vstack([np.tile(-c, (m, 1)) for c in coefs])
        joint = SimpleNamespace(n_shared=2, shared=["tau", "alpha"], objectives=objs,
                                part=lambda x, k: np.asarray(x[:2], dtype=float),
                                jacobian=lambda x: jac)
        return joint, np.concatenate([o(x) for o in objs])

    def search(joint, x):
        return kinetic_test.scatter_point(joint, x, [SimpleNamespace(t=np.arange(m))] * 2,
                                          [{}] * 2, None, [400] * 2, np.full(2, -10.0),
                                          np.full(2, 10.0))

    x = np.array([2.5, 0.5])
    joint, r = case([np.array([1.0, 1.0])] * 2, x)  # the curve depends on x_0 + x_1 only
    u_best = 0.5 * np.log(np.mean(r ** 2))  # about ln 0.3; at x, u = 1.41
    xs, rec = search(joint, x)
    assert (xs[0] - xs[1]) / np.sqrt(2.0) == pytest.approx(u_best, abs=0.05)
    assert xs.sum() == pytest.approx(3.0, abs=1e-9)  # the curve is left as it was
    assert rec["eigenvalue"] < 1e-9 and rec["points"] == 2 * m
    assert rec["moved"] == pytest.approx(u_best - 2.0 / np.sqrt(2.0), abs=0.05)
    # on the line, 0.05 from the best: the deviance 4·80·0.05²/2 = 0.4 above it, less than
    # DEVIANCE_GAIN: kept
    near = 1.5 + np.array([1.0, -1.0]) * (u_best + 0.05) / np.sqrt(2.0)
    xs, rec = search(joint, near)
    assert rec is None and np.array_equal(xs, near)
    joint, _ = case([np.array([3.0, -1.0]), np.array([1.0, 2.0])], x)
    xs, rec = search(joint, x)  # both rates fixed by the curves, at their fit: kept
    assert rec is None and np.array_equal(xs, x)
    # a plateau: neither the curve nor the scatter depends on the direction, the deviance
    # differs by rounding only (a rate that does nothing, as α near 0 at case 0:1): kept
    monkeypatch.setattr(kinetic_test, "_deviations", lambda o, xk, *a, **k: (
        (1.0 + 1e-13 * xk[0]) * Z, np.zeros(m)))
    joint, _ = case([np.array([1.0, 1.0])] * 2, x)
    xs, rec = search(joint, x)
    assert rec is None and np.array_equal(xs, x)


def test_compare_says_where_the_scatter_moved_the_covariance_point():
    from granmix.fit.compare import _scatter_point_lines

    rec = {"direction": {"tau": 3e-5, "alpha": 0.7071, "beta_eff": 0.7071},
           "from": {"tau": 0.0058, "alpha": 7048.0, "beta_eff": 31.4},
           "to": {"tau": 0.0058, "alpha": 9.2, "beta_eff": 0.041}}
    (line,) = _scatter_point_lines(rec)
    assert "do not fix alpha and beta_eff together" in line
    assert "alpha 7.05e+03 -> 9.2, beta_eff 31.4 -> 0.041" in line and "tau" not in line
    rec["direction"] = {"tau": 0.01, "alpha": 1.0, "beta_eff": 0.0}
    assert "do not fix alpha (its fit moves it freely)" in _scatter_point_lines(rec)[0]
    assert _scatter_point_lines(None) == []
