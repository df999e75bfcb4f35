"""Properties of the solvers over valid models spanning 12 decades of alpha, beta and C0_0.

Every column finite and non-negative (polydispersity missing only with its note); the mass
balance S + C1 = C1_0 and C1 <= C1_0; the closed forms and the moment ODEs agree where both
apply (nu = 0), horizons included; the discrete solver's mass defect stays at rounding level.
"""

import warnings

import numpy as np
import pytest
from fuzz_strategies import models
from hypothesis import example, given, note

import granmix
from granmix import metrics

THETA = np.concatenate([[0.0], np.geomspace(1e-6, 1e6, 49)])


def check_columns(res):
    for name, col in res.columns().items():
        col = np.asarray(col, dtype=float)
        if name == "polydispersity":
            assert np.isnan(col).any() == (metrics.polydispersity_note(col) is not None)
            col = col[~np.isnan(col)]
        assert np.all(np.isfinite(col)), name
        if name != "theta":
            assert np.all(col >= 0), name


def solve_quietly(model, theta, **kw):
    with warnings.catch_warnings():  # scipy's trial-step warnings; the CLI hides them
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", UserWarning)
        return granmix.solve(model, theta, **kw)


@given(models())
def test_every_column_finite_non_negative_and_mass_balanced(model):
    note(model.describe())
    res = solve_quietly(model, THETA)
    check_columns(res)
    np.testing.assert_allclose(res.S + res.C1, model.c10, rtol=1e-12, atol=1e-300)
    assert np.all(res.C1 <= model.c10 * (1 + 1e-12))


@given(models(nu=(0.0,)))
@example(granmix.MixingModel(alpha=100.0, beta=1.0, c00=0.03, c10=0.03))  # size 1: horizon
@example(granmix.MixingModel(alpha=1.0, beta=1.0, c00=1.0, c10=1.0))
def test_closed_forms_and_moment_odes_agree(model):
    note(model.describe())
    a = solve_quietly(model, THETA, method="analytic")
    b = solve_quietly(model, THETA, method="moments")
    n = min(len(a.theta), len(b.theta))
    for q in ("C0", "C1"):
        x, y = getattr(a, q)[:n], getattr(b, q)[:n]
        big = (x > 1e-200) & (y > 1e-200)
        np.testing.assert_allclose(x[big], y[big], rtol=1e-5, err_msg=q)
    if (a.horizon is None) != (b.horizon is None):
        # one solver's grid may end before the horizon (an early stop): only then
        h = a.horizon if a.horizon is not None else b.horizon
        last = min(a.theta[-1], b.theta[-1])
        assert h >= last * (1 - 1e-9), (a.horizon, b.horizon)
    elif a.horizon is not None:
        assert a.horizon == pytest.approx(b.horizon, rel=1e-5, abs=1e-9)


@given(models(nu=(0.0, 1.0), lam=(0.0, 1.0)))
@example(granmix.MixingModel(alpha=1.0, beta=10 ** 1.3125, c00=0.03, c10=0.03, kernel="equal"))
def test_qmom_agrees_with_moments_on_integer_cases(model):
    note(model.describe())
    theta = np.concatenate([[0.0], np.geomspace(1e-4, 1e2, 13)])
    a = solve_quietly(model, theta, method="moments")
    b = solve_quietly(model, theta, method="qmom")
    check_columns(b)
    n = min(len(a.theta), len(b.theta))
    big = (a.C1[:n] > 1e-100) & (b.C1[:n] > 1e-100)
    np.testing.assert_allclose(a.C1[:n][big], b.C1[:n][big], rtol=1e-4)
