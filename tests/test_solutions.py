"""Closed forms (Eqs. 28-32) and moment ODEs (Eqs. 23-27, 34-36) against independent truths.

References used here are independent of the code under test: the printed equations evaluated
in 50-digit arithmetic (mpmath), a Bessel-function solution of the nu = lambda = 1 Riccati
equation, mpmath's Taylor ODE integrator, and a tight integration in the original variables.
"""

import math

import mpmath as mp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import granmix
from granmix import metrics
from granmix.metrics import final_state, table1
from granmix.model import MixingModel

mp.mp.dps = 50

BASE = dict(alpha=10.0, beta=0.05, daughters=2)
NU0_CASES = [
    BASE,
    dict(alpha=1000.0, beta=0.25, daughters=2),  # Fig. 3a
    dict(alpha=10.0, beta=0.05, daughters=10),  # Fig. 3b
    dict(alpha=0.001, beta=1.0, daughters=30),  # Fig. 3c: e^{(N-1) beta theta} overflows
    dict(alpha=0.01, beta=50.0, daughters=20),  # Fig. 3d
    dict(alpha=0.0, beta=0.05, daughters=2),  # alpha -> 0
    dict(alpha=10.0, beta=0.0, daughters=2),  # beta -> 0
    dict(alpha=0.0, beta=0.0, daughters=3),
]


def eq30_eq32_mp(p, theta, c00=1e-4):
    """Eqs. 30 and 32 exactly as printed, in 50-digit arithmetic (limits taken by hand)."""
    a, b, th = mp.mpf(p["alpha"]), mp.mpf((p["daughters"] - 1) * p["beta"]), mp.mpf(theta)
    c00 = mp.mpf(c00)
    if b == 0 and a == 0:
        return c00, mp.e ** (-c00 * th)
    if b == 0:
        c0 = c00 / (1 + c00 * a * th)
        return c0, (c00 * th * a + 1) ** (-1 / a)
    e = mp.e ** (b * th)
    c0 = c00 * b * e / (b + c00 * a * (e - 1))
    if a == 0:
        return c0, mp.e ** (-c00 * (e - 1) / b)
    return c0, (c00 * (e - 1) * a / b + 1) ** (-1 / a)


def theta_range(p):
    b, a = (p["daughters"] - 1) * p["beta"], p["alpha"]
    if b > 0 and a > 0:
        rate = b / a
        # run until C1 ~ 1e-300 at the exponential rate, but at least past the transition
        return max(690.0 / rate, 5.0 / b) if rate > 1e-3 else 2e4
    return 2e4


@pytest.mark.parametrize("p", NU0_CASES)
def test_closed_forms_match_printed_equations_in_50_digits(p):
    m = MixingModel(nu=0, lam=0, **p)
    theta = np.concatenate([[0.0], np.geomspace(1e-4, theta_range(p), 40)])
    res = granmix.solve(m, theta, method="analytic", second_moment=False)
    if p["alpha"] == 0 and p["beta"] > 0:  # C0 = C0_0 e^{b theta} leaves the float range
        assert res.status == "stopped: a moment exceeds the floating-point range"
        assert res.stopped_at is not None and len(res.theta) < len(theta)
        assert res.C0[-1] == pytest.approx(1e-4 * math.exp(m.beta_eff * res.theta[-1]), rel=1e-12)
    for k, th in enumerate(res.theta):
        c0, c1 = eq30_eq32_mp(p, th)
        assert res.C0[k] == pytest.approx(float(c0), rel=1e-12)
        if c1 > mp.mpf("1e-300"):
            assert res.C1[k] == pytest.approx(float(c1), rel=1e-10), (th, res.C1[k], c1)
        else:
            assert res.C1[k] < 1e-290


@pytest.mark.parametrize("p", NU0_CASES)
@pytest.mark.parametrize("lam", [0, 1])
def test_moment_odes_match_closed_forms(p, lam):
    m = MixingModel(nu=0, lam=lam, **p)
    theta = np.concatenate([[0.0], np.geomspace(1e-4, theta_range(p), 60)])
    exact = granmix.solve(m, theta, method="analytic")
    ode = granmix.solve(m, theta, method="moments")
    assert ode.status == exact.status and len(ode.theta) == len(exact.theta)
    for name in ("C0", "C1", "C2"):
        x, y = getattr(ode, name), getattr(exact, name)
        ok = y > 1e-300
        np.testing.assert_allclose(x[ok], y[ok], rtol=1e-8, err_msg=name)
        assert np.all(x[~ok] < 1e-290)
    if exact.horizon is not None:
        assert ode.horizon == pytest.approx(exact.horizon, rel=1e-8)


def test_tiny_intensity_is_still_accurate():
    # an intensity of segregation of 1e-30 right to 1e-6 (no absolute-tolerance floor)
    m = MixingModel(nu=0, lam=0, **BASE)
    th = 0.0
    target = mp.mpf("1e-30")
    # solve Eq. 32 for theta where C1 = 1e-30, then compare both methods there
    th = float(mp.findroot(lambda t: mp.log(eq30_eq32_mp(BASE, t)[1]) - mp.log(target), 13000))
    for method in ("analytic", "moments"):
        c1 = granmix.solve(m, [0.0, th], method=method).C1[-1]
        assert c1 == pytest.approx(1e-30, rel=1e-6), method


def test_base_case_horizons():
    expected = {(0, 0): 1138, (0, 1): 200, (1, 0): 353, (1, 1): 189}
    for (nu, lam), h in expected.items():
        res = granmix.solve(MixingModel(nu=nu, lam=lam, **BASE), np.linspace(0, 2000, 5))
        assert res.horizon == pytest.approx(h, abs=1.0)


def bessel_c0(theta, alpha, b, c00):
    """nu = lambda = 1: C1 = 1/(1+theta) and dC0/dtheta = b/(1+theta) - alpha C0^2 (Eq. 34).

    With C0 = u'/(alpha u), u'' = (alpha b/s) u, s = 1 + theta, so
    u = sqrt(s)[c1 I1(z) + c2 K1(z)], u' = sqrt(k)[c1 I0(z) - c2 K0(z)], z = 2 sqrt(k s).
    """
    k = mp.mpf(alpha) * mp.mpf(b)
    rk = mp.sqrt(k)

    def parts(s):
        z = 2 * mp.sqrt(k * s)
        return mp.besseli(0, z), mp.besseli(1, z), mp.besselk(0, z), mp.besselk(1, z)

    i0, i1, k0, k1 = parts(mp.mpf(1))
    # C0(0) = rk (i0 - r k0) / (alpha (i1 + r k1)) = c00, with r = c2/c1
    a = mp.mpf(alpha)
    r = (rk * i0 - a * c00 * i1) / (rk * k0 + a * c00 * k1)
    s = 1 + mp.mpf(theta)
    i0, i1, k0, k1 = parts(s)
    return rk * (i0 - r * k0) / (a * mp.sqrt(s) * (i1 + r * k1))


@pytest.mark.parametrize(
    "p",
    [BASE, dict(alpha=1000.0, beta=0.25, daughters=2), dict(alpha=0.01, beta=3.0, daughters=20)],
)
def test_nu1_lam1_against_bessel_solution(p):
    m = MixingModel(nu=1, lam=1, **p)
    theta = np.concatenate([[0.0], np.geomspace(1e-3, 1e5, 30)])
    res = granmix.solve(m, theta, method="moments")
    np.testing.assert_allclose(res.C1, 1 / (1 + theta), rtol=1e-8)
    ref = np.array([float(bessel_c0(t, p["alpha"], m.beta_eff, mp.mpf("1e-4"))) for t in theta])
    np.testing.assert_allclose(res.C0, ref, rtol=1e-8)


@pytest.mark.parametrize("p", [BASE, dict(alpha=0.01, beta=3.0, daughters=20)])
def test_nu1_lam0_against_mpmath_taylor_integrator(p):
    m = MixingModel(nu=1, lam=0, **p)
    b, a = m.beta_eff, p["alpha"]
    # Eqs. 35-36 in the original variables, 30-digit Taylor integration
    with mp.workdps(30):
        f = mp.odefun(
            lambda t, y: [b * y[1] - a * y[0] ** 2, -y[1] * y[0]], 0, [mp.mpf("1e-4"), mp.mpf(1)]
        )
        theta = np.array([0.0, 0.5, 3.0, 10.0, 25.0])
        ref = np.array([[float(v) for v in f(t)] for t in theta])
    res = granmix.solve(m, theta, method="moments")
    np.testing.assert_allclose(res.C0, ref[:, 0], rtol=1e-8)
    np.testing.assert_allclose(res.C1, ref[:, 1], rtol=1e-8)


def test_nu1_lam0_long_range_against_tight_original_variables():
    # a second, independent long-range reference: DOP853 at rtol 1e-13 on (C0, C1)
    m = MixingModel(nu=1, lam=0, **BASE)
    b, a = m.beta_eff, m.alpha
    theta = np.concatenate([[0.0], np.geomspace(1e-2, 3e3, 25)])
    sol = solve_ivp(
        lambda t, y: [b * y[1] - a * y[0] ** 2, -y[1] * y[0]],
        (0, theta[-1]),
        [1e-4, 1.0],
        method="DOP853",
        rtol=1e-13,
        atol=1e-40,
        t_eval=theta,
    )
    res = granmix.solve(m, theta, method="moments")
    np.testing.assert_allclose(res.C0, sol.y[0], rtol=1e-8)
    np.testing.assert_allclose(res.C1, sol.y[1], rtol=1e-8)


@pytest.mark.parametrize("c10", [0.5, 0.9, 1.5])
@pytest.mark.parametrize("nu", [0, 1])
def test_general_initial_mass_lam1_against_mpmath(c10, nu):
    m = MixingModel(nu=nu, lam=1, c10=c10, **BASE)
    b, a = m.beta_eff, m.alpha
    with mp.workdps(30):
        f = mp.odefun(
            lambda t, y: [b * (y[0] if nu == 0 else y[1]) - a * y[0] ** 2, (c10 - y[1] - 1) * y[1]],
            0,
            [mp.mpf("1e-4"), mp.mpf(c10)],
        )
        theta = np.array([0.0, 1.0, 5.0, 20.0])
        ref = np.array([[float(v) for v in f(t)] for t in theta])
    for method in ("analytic", "moments") if nu == 0 else ("moments",):
        res = granmix.solve(m, theta, method=method)
        np.testing.assert_allclose(res.C0, ref[:, 0], rtol=1e-9)
        np.testing.assert_allclose(res.C1, ref[:, 1], rtol=1e-9)


@pytest.mark.parametrize("nu", [0, 1])
def test_finite_dispersal_time(nu):
    c10 = mp.mpf("0.6")
    m = MixingModel(nu=nu, lam=0, c10=0.6, **BASE)
    b, a = mp.mpf(m.beta_eff), mp.mpf(m.alpha)
    with mp.workdps(30):
        if nu == 0:  # Eq. 32 generalised: C1 = C1_0 - 1 + [1 + C0_0 alpha (e^{b theta}-1)/b]^(-1/alpha)
            def c1(t):
                return c10 - 1 + (1 + mp.mpf("1e-4") * a * mp.expm1(b * t) / b) ** (-1 / a)
        else:  # 30-digit Taylor integration of Eqs. 35-36 with S = C1_0 - C1
            f = mp.odefun(lambda t, y: [b * y[1] - a * y[0] ** 2, (c10 - y[1] - 1) * y[0]], 0,
                          [mp.mpf("1e-4"), c10])

            def c1(t):
                return f(t)[1]
        t_d = float(mp.findroot(c1, (200, 320) if nu == 0 else (20, 45), solver="anderson"))
        near = [t_d * 0.5, t_d * (1 - 1e-6)]
        ref = [float(c1(mp.mpf(t))) for t in near]
    # 1e-15 absolute near dispersal: closed forms, LSODA (nu = 0), DOP853 (nu = 1, auto)
    methods = {"analytic": 1e-15, "moments": 1e-15} if nu == 0 else {"moments": 1e-15}
    for method, tol in methods.items():
        res = granmix.solve(m, [0.0, *near, t_d * 1.5, t_d * 10], method=method)
        assert res.status == "dispersed"
        assert res.dispersal_time == pytest.approx(t_d, rel=1e-10)
        assert res.C1[1] == pytest.approx(ref[0], rel=1e-9)
        assert abs(res.C1[2] - ref[1]) < tol, method
        assert res.C1[3] == 0.0 and res.C1[4] == 0.0 and res.C0[4] == 0.0
        assert res.S[4] == pytest.approx(0.6)


def test_auto_integrator_falls_back_when_stiff(monkeypatch):
    # a dispersal case on DOP853; with a tiny budget it must fall back to LSODA, same answer
    from granmix.solvers.moments import MomentSolver

    m = MixingModel(nu=1, lam=0, c10=0.6, **BASE)
    theta = [0.0, 5.0, 20.0, 100.0]
    explicit = granmix.solve(m, theta, method="moments")
    assert explicit.settings["integrator"] == "DOP853"
    monkeypatch.setattr(MomentSolver, "EXPLICIT_BUDGET", 10)
    implicit = granmix.solve(m, theta, method="moments")
    assert implicit.settings["integrator"] == "LSODA"
    np.testing.assert_allclose(implicit.C1, explicit.C1, rtol=1e-9)
    assert implicit.dispersal_time == pytest.approx(explicit.dispersal_time, rel=1e-10)


def test_incomplete_mixing_for_excess_mass():
    # C1_0 > 1: C1 settles at C1_0 - 1 (lam = 0 and 1)
    for lam in (0, 1):
        m = MixingModel(nu=0, lam=lam, c10=1.4, **BASE)
        res = granmix.solve(m, [0.0, 1e5])
        assert res.C1[-1] == pytest.approx(0.4, rel=1e-9)
        assert final_state(m)["C1"] == pytest.approx(0.4)


def test_second_moment_pure_processes():
    """C2 (NOTES.md) against closed forms of single processes."""
    theta = np.linspace(0, 50, 11)
    g2 = MixingModel().g(2)
    # pure breakage (nu = 0): C2 = C2_0 exp(beta (g(2) - 1) theta)
    m = MixingModel(nu=0, lam=0, beta=0.05, alpha=0, detachment=False, attachment=False)
    for method in ("analytic", "moments"):
        r = granmix.solve(m, theta, method=method)
        np.testing.assert_allclose(r.C2, 1e4 * np.exp(0.05 * (g2 - 1) * theta), rtol=1e-9)
        np.testing.assert_allclose(r.C0, 1e-4 * np.exp(0.05 * theta), rtol=1e-10)
    # pure aggregation: C2 = C2_0 + 2 alpha C1^2 theta, C0 = C0_0/(1 + alpha C0_0 theta)
    m = MixingModel(nu=0, lam=0, alpha=3.0, breakage=False, detachment=False, attachment=False)
    for method in ("analytic", "moments"):
        r = granmix.solve(m, theta, method=method)
        np.testing.assert_allclose(r.C2, 1e4 + 6.0 * theta, rtol=1e-10)
        np.testing.assert_allclose(r.C0, 1e-4 / (1 + 3e-4 * theta), rtol=1e-12)
    # pure detachment, lam = 0: C0 const, C1 = 1 - C0 theta, C2 = C2_0 + C0 theta - 2 int C1
    m = MixingModel(nu=0, lam=0, alpha=0, beta=0, attachment=False)
    th = np.linspace(0, 9000, 7)
    for method in ("analytic", "moments"):
        r = granmix.solve(m, th, method=method)
        np.testing.assert_allclose(r.C1, 1 - 1e-4 * th, rtol=1e-10)
        np.testing.assert_allclose(r.C2, 1e4 + 1e-4 * th - 2 * (th - 0.5e-4 * th**2), rtol=1e-8)
    # pure detachment, lam = 1: C1 = exp(-theta), C2' = C1 - 2 C2
    m = MixingModel(nu=0, lam=1, alpha=0, beta=0, attachment=False)
    r = granmix.solve(m, theta[:4], method="moments")
    exact = (1e4 + 1.0) * np.exp(-2 * theta[:4]) - np.exp(-theta[:4]) + np.exp(-2 * theta[:4]) * 0
    np.testing.assert_allclose(r.C1, np.exp(-theta[:4]), rtol=1e-10)
    # solve C2' = e^{-t} - 2 C2 exactly: C2 = e^{-t} + (C2_0 - 1) e^{-2t}
    exact = np.exp(-theta[:4]) + (1e4 - 1) * np.exp(-2 * theta[:4])
    np.testing.assert_allclose(r.C2, exact, rtol=1e-9)


@pytest.mark.parametrize("lam", [0, 1])
def test_second_moment_full_model_against_mpmath(lam):
    m = MixingModel(nu=0, lam=lam, kernel="sum", q=2.0, daughters=3, alpha=2.0, beta=0.3)
    b, a, kb = m.beta_eff, m.alpha, m.beta * (m.g(2) - 1)

    def rhs(t, y):
        c0, c1, c2 = y
        s = 1 - c1
        cl, cl1 = (c0, c1) if lam == 0 else (c1, c2)
        return [
            b * c0 - a * c0**2,
            (s - 1) * cl,
            (1 + s) * cl + 2 * (s - 1) * cl1 + 2 * a * c1**2 + kb * c2,
        ]

    with mp.workdps(30):
        f = mp.odefun(rhs, 0, [mp.mpf("1e-2"), mp.mpf(1), mp.mpf(100)])
        theta = np.array([0.0, 0.3, 2.0, 8.0])
        ref = np.array([[float(v) for v in f(t)] for t in theta])
    m = m.with_(c00=1e-2)
    for method in ("analytic", "moments"):
        r = granmix.solve(m, theta, method=method)
        np.testing.assert_allclose(r.C2, ref[:, 2], rtol=1e-9)
        assert np.all(r.polydispersity >= 1 - 1e-12)  # Cauchy-Schwarz: C2 C0 >= C1^2


@pytest.mark.parametrize("nu,lam", [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_table1_laws_reached_at_long_times(nu, lam):
    m = MixingModel(nu=nu, lam=lam, **BASE)
    laws = table1(nu, lam, m)
    theta = np.geomspace(1e4, 1e6 if nu or lam else 1e5, 40)
    res = granmix.solve(m, np.concatenate([[0.0], theta]), method="moments")
    cols = res.columns()
    lo, hi = theta[0], theta[-1]
    for q, law in laws.items():
        from granmix.metrics import measure_law

        got = measure_law(law, res.theta, cols[q], lo, hi)
        if law.kind == "power":
            assert got == pytest.approx(law.value, abs=0.02), q
        else:
            assert got == pytest.approx(law.value, rel=0.02), q


def test_never_negative_never_nan_random_parameters():
    rng = np.random.default_rng(3)
    theta = np.concatenate([[0.0], np.geomspace(1e-3, 1e5, 30)])
    for _ in range(25):
        nu, lam = rng.integers(0, 2, size=2)
        m = MixingModel(
            nu=nu,
            lam=lam,
            alpha=10 ** rng.uniform(-3, 3),
            beta=10 ** rng.uniform(-3, 1.5),
            daughters=int(rng.integers(2, 31)),
            c00=10 ** rng.uniform(-6, -1),
            c10=rng.choice([0.5, 1.0, 2.0]),
            kernel=rng.choice(["product", "sum"]),
            q=10 ** rng.uniform(-1, 1),
        )
        res = granmix.solve(m, theta)
        for name, col in res.columns().items():
            if name == "polydispersity":  # missing (NaN) where C1 underflowed, with a note
                assert np.isnan(col).any() == (metrics.polydispersity_note(col) is not None)
                col = col[~np.isnan(col)]
            assert np.all(np.isfinite(col)), name
            if name != "theta":
                assert np.all(col >= 0), name


def test_auto_picks_closed_form():
    assert granmix.choose_method(MixingModel(nu=0, lam=1)) == "analytic"
    assert granmix.choose_method(MixingModel(nu=1, lam=0)) == "moments"
    with pytest.raises(granmix.ParameterError, match="nu"):
        granmix.solve(MixingModel(nu=0.5, lam=0), [0, 1], method="moments")
    with pytest.raises(granmix.ParameterError, match="lam"):
        granmix.solve(MixingModel(nu=0, lam=2 / 3), [0, 1], method="analytic")
