"""Table 1 of McCoy & Madras (2005) measured from the moment ODEs, and the validity horizons
at the base parameters, against solutions integrated independently here."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from granmix.paper.McCoy_Madras_2005 import report, settings, simulation

# Table 1 as printed (N = 2, alpha = 10, beta = 0.05: (N-1)beta/alpha = 0.005).
PRINTED = {
    (0, 0): {"C0": ("limit", 0.005), "C1": ("exp_rate", 0.005),
             "Cavg_norm": ("exp_rate", 0.005)},
    (0, 1): {"C0": ("limit", 0.005), "C1": ("power", -1.0), "Cavg_norm": ("power", -1.0)},
    (1, 1): {"C0": ("power", -0.5), "C1": ("power", -1.0), "Cavg_norm": ("power", -0.5)},
    (1, 0): {"C0": ("power", -1.0), "C1": ("power", -2.0), "Cavg_norm": ("power", -1.0)},
}


@pytest.fixture(scope="module")
def table():
    rows, horizons = [], {}
    for nu, lam in settings.TABLE1_CASES:
        r, h = simulation.measure_table1(nu, lam)
        rows += r
        horizons[(nu, lam)] = h
    return rows, horizons


def test_table1_matches_the_printed_laws(table):
    rows, _ = table
    assert len(rows) == 12
    for r in rows:
        kind, value = PRINTED[(int(r.nu), int(r.lam))][r.quantity]
        assert (r.kind, r.theory) == (kind, pytest.approx(value))
        if kind == "power":  # approached algebraically: 8.7e-4 at most over [1e4, 1e6]
            assert abs(r.measured - value) <= 1e-3, r
        else:  # exact in the windows: rounding only
            assert abs(r.measured / value - 1) <= 1e-12, r
        assert r.passed


def test_measurement_windows_lie_past_the_horizon(table):
    _, horizons = table
    for lo, _hi in settings.TABLE1_WINDOWS.values():
        assert lo > 5 * max(horizons.values())


def _independent_horizon(nu, lam):
    """Cavg = 1 from Eqs. 30/32/28 (nu = 0) or a plain-variable integration (nu = 1)."""
    a, b, c00 = 10.0, 0.05, 1e-4
    if nu == 0:
        def c0(t):  # Eq. 30
            return c00 * b * math.exp(b * t) / (b + c00 * a * (math.exp(b * t) - 1))

        def c1(t):  # Eq. 32 or Eq. 28
            if lam == 0:
                return (c00 * (math.exp(b * t) - 1) * a / b + 1) ** (-1 / a)
            return 1 / (1 + t)

        return brentq(lambda t: c1(t) - c0(t), 1.0, 5000.0, xtol=1e-10)

    def rhs(t, y):  # Eqs. 35-36 (lam = 0) or Eq. 34 with Eq. 28 (lam = 1)
        C0, C1 = y
        c_lam = C0 if lam == 0 else C1
        return [b * C1 - a * C0 ** 2, -C1 * c_lam]

    ev = lambda t, y: y[1] - y[0]  # noqa: E731
    ev.terminal = True
    sol = solve_ivp(rhs, (0, 5000), [c00, 1.0], method="Radau", rtol=1e-10, atol=1e-14,
                    events=ev)
    return float(sol.t_events[0][0])


@pytest.mark.parametrize("nu,lam,approx", [(0, 0, 1138), (0, 1, 200), (1, 0, 353),
                                           (1, 1, 189)])
def test_validity_horizons_at_the_base_parameters(table, nu, lam, approx):
    _, horizons = table
    h = horizons[(float(nu), float(lam))]
    assert h == pytest.approx(_independent_horizon(nu, lam), rel=1e-6)
    assert h == pytest.approx(approx, abs=1.0)


def test_table1_csv_columns_and_numbers(table):
    rows, horizons = table
    run = simulation.PaperRun({}, (), rows, [], {})
    text = report.table1_csv(run)
    lines = text.strip().splitlines()
    assert lines[0] == "nu,lam,quantity,kind,theory,measured"
    assert len(lines) == 13
    for line, r in zip(lines[1:], rows, strict=True):
        nu, lam, q, kind, theory, measured = line.split(",")
        assert (float(nu), float(lam), q, kind) == (r.nu, r.lam, r.quantity, r.kind)
        assert kind in ("power", "exp_rate", "limit")
        assert float(theory) == r.theory and float(measured) == r.measured
    md = report.table1_markdown(run)
    assert md.count("\n| ") == 13 and "NO |" not in md


def test_exponentials_underflow_past_the_window():
    """Why the exponential window stops at 1e5: C1 ~ exp(-0.005 theta) is ~1e-217 there and
    underflows to zero well before 1e6."""
    _lo, hi = settings.TABLE1_WINDOWS["exp_rate"]
    assert math.exp(-0.005 * hi) > 1e-300
    assert math.exp(-0.005 * 1e6) == 0.0
    rows, _ = simulation.measure_table1(0.0, 0.0)
    assert all(np.isfinite(r.measured) for r in rows)
