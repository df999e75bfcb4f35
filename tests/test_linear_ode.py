"""C2 of the closed forms by pieces (numerics/linear_ode.py), against exact solutions of
linear ODEs, the closed forms of single processes and mpmath; LSODA only for stiff cases."""

import math

import mpmath as mp
import numpy as np
import pytest

import granmix
from granmix.model import MixingModel
from granmix.numerics.linear_ode import integrate_linear_log
from granmix.solvers import analytic


def _exact_cases():
    """(k, s, y0, exact y) of y' = k y + s, over t in [0, 100]."""
    yield (lambda t: -np.ones_like(t), lambda t: 2.0 + 0 * t, 5.0,
           lambda t: 2.0 + 3.0 * np.exp(-t))
    yield (lambda t: 3.0 + 0 * t, lambda t: 1.0 + 0 * t, 1.0,  # grows to e^300
           lambda t: (1.0 + 1 / 3) * np.exp(3 * t) - 1 / 3)
    yield (lambda t: np.cos(t), lambda t: np.exp(np.sin(t)), 2.0,
           lambda t: (2.0 + t) * np.exp(np.sin(t)))
    yield (lambda t: -2 * t / 100, lambda t: 0 * t, 1.0, lambda t: np.exp(-t**2 / 100))


@pytest.mark.parametrize("case", range(4))
def test_pieces_solve_linear_odes_exactly(case):
    k, s, y0, exact = list(_exact_cases())[case]
    t = np.concatenate([[0.0], np.geomspace(1e-3, 100, 30)])

    def terms(tt, log_y):
        return k(tt), s(tt) / math.exp(log_y) if log_y < 700 else s(tt) * 0.0

    log_y, pieces = integrate_linear_log(terms, math.log(y0), t, 1e-13)
    assert log_y is not None and pieces < 1000
    ref = np.log(exact(t))
    np.testing.assert_allclose(log_y, ref, rtol=1e-12, atol=1e-12)


def test_a_stiff_equation_is_left_to_the_caller():
    log_y, _ = integrate_linear_log(lambda t, w: (-1e6 + 0 * t, 0 * t + 1.0), 0.0,
                                    np.array([0.0, 1.0, 1e4]), 1e-13)
    assert log_y is None


@pytest.fixture
def pieces_only(monkeypatch):
    """C2 by pieces alone: LSODA would fail the test."""
    def refuse(*args, **kwargs):
        raise AssertionError("C2 left to LSODA")

    monkeypatch.setattr(analytic, "bounded_lsoda", refuse)


def test_c2_of_single_processes_by_pieces(pieces_only):
    theta = np.linspace(0, 50, 11)
    g2 = MixingModel().g(2)
    m = MixingModel(alpha=0, beta=0.05, detachment=False, attachment=False)  # C0 grows as e^bθ
    r = granmix.solve(m, theta, method="analytic")
    np.testing.assert_allclose(r.C2, 1e4 * np.exp(0.05 * (g2 - 1) * theta), rtol=1e-11)
    m = MixingModel(alpha=3.0, breakage=False, detachment=False, attachment=False)
    np.testing.assert_allclose(granmix.solve(m, theta, method="analytic").C2, 1e4 + 6.0 * theta,
                               rtol=1e-12)
    m = MixingModel(alpha=0, beta=0, attachment=False)  # detachment: C2_0 + C0 θ - 2 ∫C1
    th = np.linspace(0, 9000, 7)
    np.testing.assert_allclose(granmix.solve(m, th, method="analytic").C2,
                               1e4 + 1e-4 * th - 2 * (th - 0.5e-4 * th**2), rtol=1e-11)


def _mpmath_c2(m: MixingModel, theta):
    """C0, C1, C2 of the ν = 0 moment equations (NOTES.md) in 30-digit mpmath."""
    b, a, kb, lam = m.beta_eff, m.alpha, m.beta * (m.g(2) - 1), m.lam

    def rhs(t, y):
        c0, c1, c2 = y
        s = m.c10 - c1
        cl, cl1 = (c0, c1) if lam == 0 else (c1, c2)
        return [b * c0 - a * c0**2, (s - 1) * cl,
                (1 + s) * cl + 2 * (s - 1) * cl1 + 2 * a * c1**2 + kb * c2]

    with mp.workdps(30):
        f = mp.odefun(rhs, 0, [mp.mpf(m.c00), mp.mpf(m.c10), mp.mpf(m.c10)**2 / mp.mpf(m.c00)])
        return np.array([float(f(t)[2]) for t in theta])


@pytest.mark.parametrize("lam", [0, 1])
def test_c2_by_pieces_against_mpmath(lam, pieces_only):
    m = MixingModel(kernel="sum", q=2.0, daughters=3, alpha=2.0, beta=0.3, c00=1e-2, lam=lam)
    theta = np.array([0.0, 0.3, 2.0, 8.0])
    r = granmix.solve(m, theta, method="analytic")
    np.testing.assert_allclose(r.C2, _mpmath_c2(m, theta), rtol=1e-11)


@pytest.mark.parametrize("lam", [0, 1])
def test_c2_by_pieces_where_c0_grows_exponentially(lam, pieces_only):
    """No aggregation: C0 = C0_0 e^{18 θ}, where an integrating factor over the whole span
    had failed. Reference: the raw moment equations by DOP853 at rtol 1e-13 (mpmath is too
    slow here)."""
    from scipy.integrate import solve_ivp

    m = MixingModel(alpha=0.0, beta=2.0, daughters=10, c00=1e-2, lam=lam)
    b, kb = m.beta_eff, m.beta * (m.g(2) - 1)

    def rhs(t, y):
        c0, c1, c2 = y
        s = 1 - c1
        cl, cl1 = (c0, c1) if lam == 0 else (c1, c2)
        return [b * c0, (s - 1) * cl, (1 + s) * cl + 2 * (s - 1) * cl1 + kb * c2]

    theta = np.array([0.0, 0.05, 0.1, 0.2, 0.4])  # C0 grows 1000-fold, C2 falls 50-fold
    ref = solve_ivp(rhs, (0, 0.4), [1e-2, 1.0, 100.0], method="DOP853", rtol=1e-13,
                    atol=1e-20, t_eval=theta).y[2]
    r = granmix.solve(m, theta, method="analytic")
    np.testing.assert_allclose(r.C2, ref, rtol=1e-10)
