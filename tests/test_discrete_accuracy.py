"""The discrete solver's answers are right or say they are not (issue 17's checks).

Independent references: Scott's exact solution of constant-kernel aggregation, and the
leading eigenpair of the linear operator at C = 0 (S = C1_0), built here from scipy.stats'
beta-binomial, which governs the late exponential decay of a dispersing system.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg, stats

from granmix.cli import main
from granmix.model import MixingModel
from granmix.solvers import solve
from granmix.solvers.discrete.solver import STOPPED_LIMIT, TRUNCATED

TRUNCATION_CASE = ["--no-detachment", "--no-attachment", "--no-breakage", "--alpha", "0.5",
                   "--c00", "1", "--c10", "2"]


def test_aggregation_to_large_sizes_is_exact_or_warns(capsys):
    """Scott: C0 = C0_0/(1 + α C0_0 θ); C2 = C2_0 + 2α (C1_0)² θ (dC2/dθ = 2α C1²)."""
    rc = main(["solve", "--method", "discrete", *TRUNCATION_CASE, "--theta", "0,1000",
               "--format", "json"])
    import json

    out = capsys.readouterr()
    data = json.loads(out.out)
    cols, meta = data["columns"], data["metadata"]
    c0, c2 = cols["C0"][-1], cols["C2"][-1]
    exact_c0, exact_c2 = 1.0 / (1.0 + 0.5 * 1000), 4.0 + 2 * 0.5 * 4.0 * 1000
    right = abs(c0 / exact_c0 - 1) < 1e-3 and abs(c2 / exact_c2 - 1) < 1e-3
    assert right or (meta["status"] != "success" and "--max-size" in out.err)
    assert rc == 0
    assert right  # the grid grows during the integration
    # the stated error estimate covers the error
    assert abs(c2 - exact_c2) <= cols["C2_err"][-1] + 1e-6 * exact_c2
    assert abs(c0 - exact_c0) <= cols["C0_err"][-1] + 1e-6 * exact_c0


def test_fixed_top_reached_warns_on_stderr_and_strict_fails(capsys):
    args = ["solve", "--method", "discrete", *TRUNCATION_CASE, "--theta", "0,1000",
            "--max-size", "1024"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "max size 1024" in err and "--max-size" in err
    assert main([*args, "--strict"]) == 1
    r = solve(MixingModel(nu=0, lam=0, alpha=0.5, c00=1.0, c10=2.0, detachment=False,
                          attachment=False, breakage=False), [0, 1000], method="discrete",
              max_size=1024)
    assert r.status == TRUNCATED and not r.success


def test_distribution_command_says_the_same(tmp_path, capsys):
    out = tmp_path / "d.nc"
    rc = main(["distribution", *TRUNCATION_CASE, "--theta", "0,1000", "--max-size", "1024",
               "-o", str(out), "--strict"])
    assert rc == 1 and out.exists()
    assert "max size 1024" in capsys.readouterr().err


def leading_mode(nu, lam, beta=0.05, S=1.0, M=300):
    """Largest eigenvalue of the full-mode linear operator at C = 0 (random binary breakage,
    N = 2, q = 1) and the mean cluster size of its eigenvector."""
    sizes = np.arange(2, M + 1)
    K = sizes.size
    L = np.zeros((K, K))
    g, b = sizes.astype(float) ** lam, beta * sizes.astype(float) ** nu
    for k, i in enumerate(sizes):
        parts = 2.0 * stats.betabinom.pmf(np.arange(i + 1), i, 1.0, 1.0)
        L[k, k] -= g[k] + b[k] + (S * g[k] if k < K - 1 else 0.0)
        if k < K - 1:
            L[k + 1, k] += S * g[k]
        if k > 0:
            L[k - 1, k] += g[k]
        L[:k + 1, k] += b[k] * parts[2:i + 1]
    w, V = linalg.eig(L)
    j = int(np.argmax(w.real))
    v = np.abs(V[:, j].real)
    return float(w[j].real), float(sizes @ v / v.sum())


@pytest.mark.parametrize("nu,lam,theta", [
    (1.0, 1.0, [0.0, 100.0, 300.0, 1000.0]),  # the command: C^avg -> 7.1295
    (1.0, 0.0, [0.0, 100.0, 300.0, 1000.0]),
    pytest.param(0.0, 0.0, [0.0, 3000.0, 10000.0], marks=pytest.mark.slow),
])
def test_late_decay_follows_the_leading_eigenmode(nu, lam, theta):
    """C0 falls by 20+ decades; C^avg and the decay rate stay those of the eigenpair."""
    mu, cavg = leading_mode(nu, lam)
    r = solve(MixingModel(nu=nu, lam=lam, c00=0.01), theta, method="discrete",
              sections_per_doubling=16)
    assert r.success and r.theta.size == len(theta)
    assert r.C0[-1] < 1e-14 * r.C0[0]  # far below the old absolute tolerance
    assert abs(r.Cavg[-1] / cavg - 1) < 1e-3
    rate = np.log(r.C0[-1] / r.C0[-2]) / (theta[-1] - theta[-2])
    assert abs(rate / mu - 1) < 1e-3


def test_step_limit_stops_with_a_status_and_omits_rows(capsys):
    # the case of issue 18 (C0_0 = 0.0384 there, rounded: clusters of 3 particles)
    m = MixingModel(alpha=43, beta=0.47, daughters=20, nu=1, lam=1, q=0.18, c10=0.115,
                    c00=0.115 / 3)
    r = solve(m, [0.0, 1.0, 10.0, 100.0], method="discrete", max_steps=30)
    assert r.status == STOPPED_LIMIT and not r.success
    assert r.theta.size < 4 and r.stopped_at is not None
    assert "max_steps = 30" in r.counters["warnings"]


def test_loose_accuracy_takes_coarser_sections_and_its_estimate_covers_the_error():
    m = MixingModel(alpha=0.5, c00=1.0, c10=2.0, detachment=False, attachment=False,
                    breakage=False)
    # the coarse path with scipy's BDF: the compiled stepper is checked (and compiled) in
    # the system tests of test_discrete_coarse.py
    loose = solve(m, [0.0, 10.0, 100.0], method="discrete", accuracy=1e-2, integrator="BDF")
    assert loose.settings["path"] == "coarse"
    tight = solve(m, [0.0, 10.0, 100.0], method="discrete")
    assert loose.settings["sections_per_doubling"] < tight.settings["sections_per_doubling"]
    assert loose.counters["classes"] < tight.counters["classes"]
    for r in (loose, tight):
        exact_c0 = 1.0 / (1.0 + 0.5 * r.theta)
        exact_c2 = 4.0 + 2 * 0.5 * 4.0 * r.theta
        assert np.all(np.abs(r.C0 - exact_c0) <= r.extra["C0_err"] + 1e-12)
        assert np.all(np.abs(r.C2 - exact_c2) <= r.extra["C2_err"] + 1e-9 * exact_c2)
        assert r.counters["error_estimate"] <= r.settings["accuracy"]
