"""The discrete solver's coarse path (issue 17): the compiled Rosenbrock-W stepper, the
cell-average rule, the accuracy option's choice, and the lazily built distribution.

Independent checks: the exact matrix exponential of a linear (pure breakage) system and the
stepper's observed order 3; the numpy Jacobian of the system against the compiled one;
number and mass balances of the cell-average rule with the closed form dM0/dθ = -α M0²;
Scott's exact constant-kernel solution against the error estimate of the coarse path.

The tests that run the compiled stepper are system tests (``make test-system``): with
numba's cache empty, as on CI, compiling it takes about 10 s.
"""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest
from test_discrete import only

from granmix.model import MixingModel
from granmix.solvers import solve
from granmix.solvers.discrete import DiscreteSystem, make_grid


def scott(**kw):
    return MixingModel(alpha=0.5, c00=1.0, c10=2.0, detachment=False, attachment=False,
                       breakage=False, **kw)


@pytest.mark.system
def test_rosenbrock_is_third_order_on_a_linear_system():
    """Pure breakage is linear, y' = A y: the exact answer is expm(A t) y0."""
    from scipy.linalg import expm

    from granmix.solvers.discrete.rosenbrock import Rosenbrock

    m = only("breakage", beta=1.0, nu=1.0, daughters=2, c00=1.0 / 40, c10=1.0)
    grid = make_grid(40, exact_max=8, sections_per_doubling=4, max_size=40)
    system = DiscreteSystem(m, grid)
    y0 = system.initial_state(40)
    A = system.jac(0.0, y0)
    T = 0.05
    exact = expm(A * T) @ y0
    errors = []
    for n in (8, 16, 32):
        h = T / n
        st = Rosenbrock(system, 0.0, y0, T, rtol=1e6, atol=1e6, first_step=h)
        while st.status == "running":
            st.h = h  # a fixed step: every step is accepted at these tolerances
            st.step()
        errors.append(float(np.max(np.abs(st.y - exact))))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 2.7), orders


@pytest.mark.system
def test_compiled_jacobian_matches_the_numpy_jacobian():
    """Every process on, on a sectional grid where the anti-diffusive transfer is active."""
    from granmix.solvers.discrete.rosenbrock import Rosenbrock

    m = MixingModel(nu=1.0, lam=1.0, alpha=2.0, beta=0.3, daughters=2, c00=1.0 / 60,
                    c10=1.0)
    grid = make_grid(60, exact_max=6, sections_per_doubling=3, max_size=600)
    system = DiscreteSystem(m, grid)
    rng = np.random.default_rng(3)
    y = np.concatenate([rng.uniform(0.0, 1.0, system.K) * 1e-3, [0.05]])
    st = Rosenbrock(system, 0.0, y, 1.0, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(st.f, system.rhs(0.0, y), rtol=1e-11, atol=1e-16)
    J = system.jac(0.0, y)
    assert np.max(np.abs(st.J - J)) <= 1e-6 * np.max(np.abs(J))


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=pytest.mark.system)])
def test_cell_average_rule_keeps_number_and_mass(compiled):
    """Clusters far below the top: every aggregate fits, so dC0/dθ = -α C0² exactly and
    dC1/dθ = 0; the numpy and compiled right sides agree."""
    from granmix.solvers.discrete.rosenbrock import Rosenbrock

    m = scott()
    grid = make_grid(2, exact_max=4, sections_per_doubling=3, max_size=4096)
    system = DiscreteSystem(m, grid, cell_average=True)
    C = np.where(grid.pivots <= 64, np.exp(-grid.pivots / 20.0), 0.0)
    if compiled:
        rate = Rosenbrock(system, 0.0, np.append(C, 0.0), 1.0, rtol=1e-6, atol=1e-9).f[:-1]
    else:
        rate = system.aggregation_rate(C)
    x = grid.pivots.astype(float)
    assert rate.sum() == pytest.approx(-0.5 * C.sum() ** 2, rel=1e-12)
    assert abs(rate @ x) <= 1e-12 * (C @ x)
    assert np.all(rate[grid.pivots > 130] == 0.0)
    np.testing.assert_allclose(rate, system.aggregation_rate(C), rtol=1e-10, atol=1e-15)


@pytest.mark.system
@pytest.mark.parametrize("t", [10.0, 1000.0])
def test_coarse_path_against_scott_exact_solution(t):
    """The accuracy option chooses the coarse path; its estimate covers the exact error."""
    theta = np.array([0.0, t / 100, t / 10, t])
    r = solve(scott(), theta, method="discrete", accuracy=1e-2)
    assert r.success and r.settings["path"] == "coarse"
    assert r.settings["integrator"] == "Rosenbrock"
    exact0 = 1.0 / (1.0 + 0.5 * theta)
    exact2 = 4.0 + 4.0 * theta
    assert np.all(np.abs(r.C0 - exact0) <= r.extra["C0_err"] + 1e-12)
    assert np.all(np.abs(r.C2 - exact2) <= r.extra["C2_err"] + 1e-9 * exact2)
    assert r.counters["error_estimate"] <= 1e-2
    tight = solve(scott(), theta, method="discrete")
    assert tight.settings["path"] == "accurate" and tight.settings["integrator"] == "BDF"


@pytest.mark.system
def test_coarse_path_with_every_process_agrees_with_the_accurate_path():
    m = MixingModel(nu=1.0, lam=0.0, alpha=10.0, beta=0.05, daughters=2, c00=1.0 / 200)
    theta = np.concatenate([[0.0], np.geomspace(0.01, 100.0, 9)])
    loose = solve(m, theta, method="discrete", accuracy=1e-2)
    tight = solve(m, theta, method="discrete")
    assert loose.success and loose.settings["path"] == "coarse"
    for name in ("C0", "C1", "C2"):
        a, b = getattr(loose, name), getattr(tight, name)
        assert np.all(np.abs(a - b) <= loose.extra[f"{name}_err"] + tight.extra[f"{name}_err"])


@pytest.mark.system
def test_aggregation_with_breakage_against_its_exact_moments():
    """Case (b) of the PSD_opt comparison: constant aggregation and binary breakage at rate
    0.01 x/x0 (random binary: a constant fragmentation kernel). Exact: M0 from its Riccati
    equation dM0/dθ = 0.01 - M0²/2, and at θ = 100 the steady state n(x) ∝ e^(-√0.02 x/x0)
    of detailed balance, M2 = 2/√0.02 x0². The particle model differs from the continuous
    one by about 0.3/x0 in C0 (the free particles and the whole-particle splits)."""
    n0 = 1000
    m = MixingModel(alpha=0.5, beta=0.01 / n0, nu=1.0, daughters=2, c00=1.0, c10=float(n0),
                    detachment=False, attachment=False)
    r = solve(m, [0.0, 100.0], method="discrete", accuracy=3e-3)
    assert r.success and r.settings["path"] == "coarse"
    k, m0s = np.sqrt(0.005), np.sqrt(0.02)
    th = np.tanh(k * 100.0)
    exact0 = m0s * (1.0 + m0s * th) / (m0s + th)
    est = r.counters["error_estimate"]
    assert abs(r.C0[-1] / exact0 - 1.0) <= est + 0.5 / n0
    assert abs(r.C2[-1] / (2.0 / m0s * n0 * n0) - 1.0) <= est + 0.5 / n0
    assert r.counters["mass_defect"] < 1e-6


def _fine_moments(r):
    """C0, C1, C2 of the finer solve (the distribution, which is not extrapolated)."""
    d = r.distribution
    x = d["size"].values.astype(float)
    return d.values.sum(axis=1), d.values @ x, d.values @ (x * x)


def test_coarse_path_extrapolates_and_both_values_are_within_the_estimate():
    """Scott's case on the coarse path (scipy's BDF here: no compilation). The fixed-pivot
    error of C2 falls as density^-2, so Richardson's extrapolation from 2 and 4 sections per
    doubling is several times closer to the exact C2 than the 4-section solve; the estimate
    covers both the printed (extrapolated) moments and the distribution's."""
    theta = np.array([0.0, 1.0, 10.0, 100.0])
    r = solve(scott(), theta, method="discrete", accuracy=5e-2, integrator="BDF")
    assert r.success and r.settings["path"] == "coarse" and r.settings["extrapolated"]
    assert r.settings["sections_per_doubling"] == 4 and "extrapolated from 2 and 4" in r.message
    exact = (1.0 / (1.0 + 0.5 * theta), np.full(theta.size, 2.0), 4.0 + 4.0 * theta)
    fine = _fine_moments(r)
    for name, ref, f in zip(("C0", "C1", "C2"), exact, fine, strict=True):
        got = getattr(r, name)
        assert np.all(np.abs(got - ref) <= r.extra[f"{name}_err"] + 1e-12 * ref)
        assert np.all(np.abs(f - ref) <= r.extra[f"{name}_err"] + 1e-12 * ref)
    err_r = np.max(np.abs(r.C2 / exact[2] - 1))
    err_f = np.max(np.abs(fine[2] / exact[2] - 1))
    assert err_r < 0.2 * err_f and err_f > 5e-3
    assert r.counters["mass_defect"] < 1e-9
    # the accurate path is not extrapolated
    assert not solve(scott(), [0.0, 1.0], method="discrete",
                     sections_per_doubling=4).settings["extrapolated"]


@pytest.mark.system
def test_coarse_estimate_covers_a_case_converging_below_second_order():
    """ν = λ = 1 at 100 particles: the drift's error falls with an order of about 1.5, so
    half the difference from half the density (the accurate path's estimate) did not cover
    the finer solve at accuracy 3e-2 (1.75e-2 against 1.70e-2), and the time integration's
    global error is 14-19 rtol (at rtol accuracy/30 it did not fit in 2 rtol at accuracy
    3e-3). The whole difference plus 20 rtol, at rtol accuracy/100, covers the extrapolated
    moments and the distribution at both accuracies. Reference: 64 sections per doubling at
    rtol 1e-9 (its own estimate about 2e-4)."""
    m = MixingModel(nu=1.0, lam=1.0, c00=0.01)
    theta = np.concatenate([[0.0], np.geomspace(0.1, 1000.0, 7)])
    ref = solve(m, theta, method="discrete", sections_per_doubling=64, rtol=1e-9, atol=1e-13)
    assert ref.theta.size == theta.size
    margin = ref.counters["error_estimate"]
    for accuracy in (3e-2, 3e-3):
        r = solve(m, theta, method="discrete", accuracy=accuracy)
        assert r.success and r.settings["extrapolated"]
        assert r.settings["rtol"] == pytest.approx(accuracy / 100)
        est = r.counters["error_estimate"]
        for name, f in zip(("C0", "C1", "C2"), _fine_moments(r), strict=True):
            want = getattr(ref, name)
            assert np.max(np.abs(getattr(r, name) / want - 1)) <= est + margin
            assert np.max(np.abs(f / want - 1)) <= est + margin


def test_no_eigenmode_looks_when_nothing_disperses():
    """Pure aggregation has no linear late decay: the driver does not look for one."""
    r = solve(scott(), [0.0, 10.0], method="discrete", sections_per_doubling=2)
    assert r.success and r.counters["mode_looks"] == 0
    m = MixingModel(nu=1.0, beta=1.0, c00=0.05, detachment=False, attachment=False,
                    aggregation=False)
    assert solve(m, [0.0, 100.0], method="discrete", sections_per_doubling=2,
                 ).counters["mode_looks"] > 0


def test_distribution_is_built_on_first_use_and_pickles():
    r = solve(scott(), [0.0, 1.0], method="discrete", sections_per_doubling=4)
    assert "distribution" not in vars(r)
    again = pickle.loads(pickle.dumps(r))
    d = r.distribution
    assert d.dims == ("theta", "size")
    np.testing.assert_allclose(d.values.sum(axis=1), r.C0, rtol=1e-12)
    np.testing.assert_array_equal(again.distribution.values, d.values)
    assert r.replace(message="x").distribution.shape == d.shape


def test_cli_solve_does_not_import_xarray():
    code = ("import sys; from granmix.cli import main; "
            "main(['solve', '--method', 'discrete', '--no-detachment', '--no-attachment', "
            "'--no-breakage', '--alpha', '0.5', '--c00', '1', '--c10', '2', '--theta', "
            "'0,1', '--sections-per-doubling', '4']); print('xarray' in sys.modules, file=sys.stderr)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stderr.strip().splitlines()[-1] == "False"
