"""solve_batch: the compiled integrator and the closed forms against the scalar solvers."""

import math

import numpy as np
import pytest

import granmix
from granmix.errors import ParameterError
from granmix.solvers.batch import (
    MEASURES,
    default_theta_min,
    initial_rates,
    solution_measures,
    solve_batch,
)
from granmix.sweep import parameter_map

CASES = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]
#: Measures held to 1e-4 (root-found mixing times, as issue 14 allows); the rest to 1e-6
LOCATED = ("mixing_time",)


def random_models(n, seed):
    rng = np.random.default_rng(seed)
    models = []
    for k in range(n):
        nu, lam = CASES[k % 4]
        c10 = 1.0 if rng.random() < 0.7 else float(rng.uniform(0.6, 1.4))
        models.append(granmix.MixingModel(
            nu=nu, lam=lam, alpha=float(10 ** rng.uniform(-1, 2)),
            beta=float(10 ** rng.uniform(-2.3, 0.3)), daughters=int(rng.integers(2, 11)),
            c00=float(10 ** rng.uniform(-5, -3)), c10=c10))
    return models


def assert_measures_agree(ds, models, theta, located_rtol=1e-4, rtol=1e-6):
    bad = []
    for p, m in enumerate(models):
        ref = solution_measures(m, theta, "moments" if m.nu == 1 else "analytic")
        for name in MEASURES:
            got, want = float(ds[name][p]), float(ref[name])
            if math.isnan(want) and math.isnan(got):
                continue
            tol = located_rtol if name in LOCATED else rtol
            # a C1 below the float range is resolved in log variables by the batch only
            if math.isnan(want) and name.startswith("tail") and ref["intensity_end"] < 1e-300:
                continue
            if not (abs(got - want) <= tol * abs(want) + 1e-300):
                bad.append((p, name, got, want, m))
        for code in ("status", "mixing_status"):
            if int(ds[code][p]) != ref[code]:
                bad.append((p, code, int(ds[code][p]), ref[code], m))
    assert not bad, (len(bad), bad[:10])


def test_initial_rate_and_default_theta_min():
    base = granmix.MixingModel(nu=1)
    assert initial_rates(base)["breakage"] == pytest.approx(500.0)
    assert default_theta_min(base) == pytest.approx(1e-4)
    # nu = 0: breakage acts at (N-1) beta = 0.05, detachment at 1/Cavg_0 = 1e-4
    assert default_theta_min(granmix.MixingModel()) == pytest.approx(1.0)


def test_reproducer_clusters_max_nu1_N16():
    # issue 14: the true maximum is 0.2531 at theta = 0.842 (the old grid said 0.119 at 10)
    ds = parameter_map(granmix.MixingModel(nu=1), {"daughters": [16]}, progress=False)
    assert float(ds["clusters_max"][0]) == pytest.approx(0.2531, rel=0.01)
    assert float(ds["theta_clusters_max"][0]) == pytest.approx(0.842, rel=0.05)
    # and against a dense scalar solve: the maximum itself, to the batch tolerance
    theta = np.concatenate([[0], np.linspace(0.80, 0.88, 4001)])
    res = granmix.solve(granmix.MixingModel(nu=1, daughters=16), theta)
    assert float(ds["clusters_max"][0]) == pytest.approx(res.C0.max(), rel=1e-7)
    assert float(ds["theta_clusters_max"][0]) == pytest.approx(theta[np.argmax(res.C0)],
                                                               abs=4e-5)


def test_reproducer_mixing_time_nu0_lam0():
    # issue 14: S passes 0.99 at theta = 0.0185 (the old grid said 9.9)
    base = granmix.MixingModel(nu=0, lam=0, beta=50, daughters=20, alpha=0.01)
    ds = parameter_map(base, {"alpha": [0.01]}, progress=False)
    assert float(ds["mixing_time"][0]) == pytest.approx(0.0185, rel=0.01)
    # C1 = e^{-I} (Eq. 32): S = 0.99 where I = ln 100, checked on a dense closed-form solve
    t = float(ds["mixing_time"][0])
    res = granmix.solve(base, [0.0, t])
    assert res.S[-1] == pytest.approx(0.99, rel=1e-11)


def test_batch_matches_scalar_reduced():
    models = random_models(8, seed=1)
    theta = granmix.theta_grid(1e4, 200, log=True, theta_min=default_theta_min(models))
    ds = solve_batch(models, theta, second_moment=False)
    assert ds["C0"].dims == ("point", "theta")
    assert_measures_agree(ds, models, theta)


@pytest.mark.slow
def test_batch_matches_scalar_1000_points():
    models = random_models(1000, seed=2)
    theta = granmix.theta_grid(1e4, 200, log=True, theta_min=default_theta_min(models))
    ds = solve_batch(models, theta, second_moment=False)
    assert_measures_agree(ds, models, theta)


def test_horizon_inside_a_stiff_step():
    # random points of seed 2 whose horizon fell inside a long, stiff step: the
    # continuous extension there was off by 3e-5 (lam = 0) and 5e-6 (lam = 1) relative; now
    # such a step is tried again to end on the event's estimate
    models = [granmix.MixingModel(nu=1, lam=0, alpha=44.90028308106346,
                                  beta=0.008765568695863134, daughters=10,
                                  c00=0.0009045350485762959),
              granmix.MixingModel(nu=1, lam=1, alpha=23.321739047347485,
                                  beta=0.3911660154270362, daughters=9,
                                  c00=0.000655199547431778),
              # a step ended on this horizon to the last bit (ln C1 = ln C0): it is there,
              # not at the end of the next step (2 % off)
              granmix.MixingModel(nu=1, lam=0, alpha=29.39900177965503,
                                  beta=0.021900412093444968, daughters=8,
                                  c00=5.0286076253891404e-05)]
    theta = granmix.theta_grid(1e4, 200, log=True, theta_min=1e-8)  # the slow test's grid
    ds = solve_batch(models, theta, second_moment=False)
    for p, m in enumerate(models):  # the scalar solver's horizon, an event of LSODA at 3e-14
        want = granmix.solve(m, theta).horizon
        assert float(ds["horizon"][p]) == pytest.approx(want, rel=1e-7)


def test_compiled_integrator_against_closed_forms():
    # nu = 0 through the compiled moment ODEs (method="moments") against Eqs. 28-32
    models = [granmix.MixingModel(nu=0, lam=lam, alpha=a, beta=b, c10=c10)
              for lam in (0.0, 1.0) for a, b in ((10, 0.05), (1, 0.2)) for c10 in (1.0, 0.8)]
    theta = granmix.theta_grid(1e3, 100, log=True, theta_min=1e-3)
    ode = solve_batch(models, theta, method="moments", second_moment=False)
    closed = solve_batch(models, theta, second_moment=False)
    assert (ode["method"] == 0).all() and (closed["method"] == 1).all()
    live = np.isfinite(closed["C1"].values) & (closed["C1"].values > 1e-280)
    np.testing.assert_allclose(ode["C1"].values[live], closed["C1"].values[live], rtol=2e-6)
    np.testing.assert_allclose(ode["C0"].values[live], closed["C0"].values[live], rtol=1e-7)
    for name in ("mixing_time", "horizon", "dispersal_time", "intensity_end", "tail_rate",
                 "tail_exponent"):
        np.testing.assert_allclose(ode[name].values, closed[name].values, rtol=2e-6,
                                   equal_nan=True)


def test_batch_variables_match_one_solve_and_tolerance_converges():
    m = granmix.MixingModel(nu=1, lam=0, daughters=4, beta=0.1)
    theta = granmix.theta_grid(1e4, 50, log=True, theta_min=1e-4)
    ref = granmix.solve(m, theta).to_xarray()
    errs = []
    for rtol in (1e-6, 1e-8, 1e-10):
        ds = solve_batch([m], theta, rtol=rtol)
        for name in ("C0", "C1", "S", "Cavg", "Cavg_norm"):
            assert name in ds and ds[name].dims == ("point", "theta")
        errs.append(float(np.max(np.abs(ds["C1"].values[0] / ref["C1"].values - 1))))
    assert errs[1] < 1e-6 and errs[2] < errs[1] < errs[0]


def test_qmom_points_use_the_ordinary_solver_with_options():
    m = granmix.MixingModel(nu=2 / 3, lam=2 / 3)
    theta = granmix.theta_grid(100, 40, log=True, theta_min=1e-3)
    ds = solve_batch([m], theta, nodes=2)
    ref = granmix.solve(m, theta, method="qmom", nodes=2)
    assert int(ds["method"][0]) == 3
    np.testing.assert_allclose(ds["C1"].values[0][:ref.theta.size], ref.C1, rtol=1e-12)
    with pytest.raises(ParameterError, match="option"):
        solve_batch([m], theta, no_such_option=1)


def test_dispersal_and_overflow_are_reported():
    theta = granmix.theta_grid(1e4, 60, log=True, theta_min=1e-4)
    models = [granmix.MixingModel(nu=1, c10=0.5), granmix.MixingModel(alpha=0.0, beta=1.0)]
    for method in ("auto", "moments"):
        ds = solve_batch(models, theta, method=method)
        assert int(ds["status"][0]) == 1 and ds["dispersal_time"][0] > 0
        assert int(ds["mixing_status"][0]) == 3  # 0.99 above the final S = C1_0 = 0.5
        assert np.all(ds["C0"].values[0][theta > float(ds["dispersal_time"][0])] == 0)
        # C0 = C0_0 e^{theta} without aggregation: ln C0 = 690 at theta = 690 - ln C0_0
        assert int(ds["status"][1]) == 2
        assert float(ds["theta_end"][1]) == pytest.approx(690 - math.log(1e-4), rel=1e-9)
        assert np.isnan(ds["C0"].values[1][-1])


def test_bad_input():
    with pytest.raises(ParameterError):
        solve_batch([], [0, 1])
    with pytest.raises(ParameterError, match="MixingModel"):
        solve_batch([{"alpha": 1}], [0, 1])
    with pytest.raises(ParameterError, match="rtol"):
        solve_batch([granmix.MixingModel()], [0, 1], rtol=0.5)


def test_batch_solves_from_several_threads_and_the_process_exits(tmp_path):
    """The compiled batch runs on numba's work-sharing queue (TBB can hang the interpreter's
    exit, OpenMP breaks forked map workers); that layer aborts the process on a concurrent
    launch unless granmix serialises launches, so three threads solve at once here, in a
    fresh process that must then exit by itself."""
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent("""
        import threading, numba, numpy as np
        from granmix import MixingModel, solve_batch
        models = [MixingModel(nu=1.0, alpha=a) for a in np.geomspace(0.1, 10, 8)]
        out = []
        def work():
            for _ in range(3):
                out.append(float(solve_batch(models, np.geomspace(1e-4, 10, 20))["C0"][-1, -1]))
        threads = [threading.Thread(target=work) for _ in range(3)]
        [t.start() for t in threads]
        [t.join() for t in threads]
        assert len(set(out)) == 1 and len(out) == 9, out
        print(numba.threading_layer())
    """)
    env = {k: v for k, v in __import__("os").environ.items() if k != "NUMBA_THREADING_LAYER"}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=600, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "workqueue"
