"""The batch integrator's own DOP853 table against scipy's integrator.

granmix keeps the Dormand-Prince 8(5,3) coefficients (Hairer's DOP853) in
``solvers/_dop853_tableau.py``; scipy keeps them in a private module. These tests hold the
copy to the published method's conditions, to scipy's table, and the compiled integrator to
scipy's DOP853 step for step.
"""

import math
import warnings

import numpy as np
import pytest

import granmix
from granmix.solvers import _dop853_tableau as tab


def test_tableau_satisfies_the_order_conditions():
    # consistency, and the quadrature conditions sum b_i c_i^(k-1) = 1/k up to order 8
    A, B, C = tab.A, tab.B, tab.C
    np.testing.assert_allclose(A.sum(axis=1), C, rtol=0, atol=2e-15)
    for k in range(1, 9):
        assert B @ C[:tab.N_STAGES] ** (k - 1) == pytest.approx(1 / k, rel=1e-14)
    # the error weights annihilate constants (both embedded solutions are consistent)
    assert abs(tab.E3.sum()) < 1e-14 and abs(tab.E5.sum()) < 1e-14


def test_tableau_equals_scipys_table():
    dop = pytest.importorskip("scipy.integrate._ivp.dop853_coefficients")
    for name in ("A", "B", "C", "E3", "E5", "D"):
        np.testing.assert_array_equal(getattr(tab, name), getattr(dop, name), err_msg=name)
    assert (tab.N_STAGES, tab.N_STAGES_EXTENDED, tab.INTERPOLATOR_POWER) == (
        dop.N_STAGES, dop.N_STAGES_EXTENDED, dop.INTERPOLATOR_POWER)


@pytest.mark.parametrize("lam", [0.0, 1.0])
def test_compiled_integrator_reproduces_scipys_dop853(lam):
    # one point, grid [0, θ_end]: the same first step, error norm (atol = tol on the log
    # variables, rtol 1e-14) and controller, so the same steps and the same end to rounding
    from scipy.integrate import DOP853

    from granmix.solvers import _batch_numba as nb
    from granmix.solvers.batch import _model_table, _params_table

    # every step of this case stays below h |J| = 1 (no stiff step, which would end on a
    # landing point instead, see _solve_point); its horizon and maximum of C0 lie inside
    model = granmix.MixingModel(nu=1.0, lam=lam, alpha=0.3, beta=0.05, c00=1e-3)
    table = _model_table([model])
    p = _params_table(table, 0.99)[0]
    y0 = np.array([math.log(model.c00), 0.0 if lam == 0 else math.log(model.c10)])
    t_end, tol = 50.0, 1e-7
    lc0, lc1, info = np.empty((1, 2)), np.empty((1, 2)), np.empty((1, nb.N_RESULTS))
    nb.integrate_batch(p[None, :], y0[None, :], np.array([0.0, t_end]), tol, 100_000, lc0, lc1,
                       info)
    f0 = np.array(nb._rates(p, *y0))
    h0 = min(t_end, 1e-2 * tol ** 0.125 / max(abs(f0).max(), 1e-300))

    def rhs(t, y):
        return np.array(nb._rates(p, y[0], y[1]))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy raises rtol below 100 eps, set again below
        solver = DOP853(rhs, 0.0, y0, t_end, rtol=1e-3, atol=tol, first_step=h0)
    solver.rtol = 1e-14
    accepted = 0
    while solver.status == "running":
        solver.step()
        accepted += 1
    assert solver.status == "finished"
    # every attempt, accepted or rejected, costs 12 evaluations (after f(y0))
    assert int(info[0, nb.R_STEPS]) == (solver.nfev - 1) // 12
    assert accepted > 20
    assert lc0[0, 1] == pytest.approx(solver.y[0], rel=1e-13)
    assert lc1[0, 1] == pytest.approx(nb.log_mass_of_state(p, solver.y[1]), rel=1e-13)
