"""The discrete-vs-moments study: its deficit decomposition and its measures."""

from __future__ import annotations

import numpy as np
import pytest

from granmix.model import MixingModel
from granmix.solvers import solve
from granmix.solvers.discrete import DiscreteSystem, make_grid
from granmix.studies import discrete_vs_moments as study


@pytest.mark.parametrize("nu,lam", [(0.0, 0.0), (1.0, 1.0), (0.5, 2 / 3)])
def test_deficit_is_the_difference_of_the_cluster_number_rates(nu, lam):
    """Moment-model dC0/dθ (Eq. 23) minus the discrete one, on the same state, equals the
    breakage and dissolution terms the study reports."""
    m = MixingModel(nu=nu, lam=lam, alpha=10.0, beta=0.05, daughters=2, c00=0.01)
    theta = np.array([0.0, 5.0, 30.0])
    r = solve(m, theta, method="discrete", exact_max=16, sections_per_doubling=6)
    brk, dis = study.cluster_number_deficit(r)
    grid = make_grid(100, exact_max=16, sections_per_doubling=6,
                     max_size=r.settings["max_size"])
    system = DiscreteSystem(m, grid)
    x = system.x
    for k in range(theta.size):
        C = r.distribution.values[k]
        y = np.concatenate([C, [r.extra["S_free"][k]]])
        discrete_rate = system.rhs(0.0, y)[:-1].sum()
        # aggregation as on the grid (-α C0² less the pairs that would pass the top)
        aggregation = system.aggregation_rate(C).sum()
        assert aggregation <= 0 and abs(aggregation + m.alpha * C.sum() ** 2) < 1e-6 * abs(
            aggregation)
        moment_rate = (m.daughters - 1) * m.beta * (C @ x ** nu) + aggregation
        assert abs(moment_rate - discrete_rate - (brk[k] + dis[k])) <= 1e-9 * (
            abs(moment_rate) + brk[k] + dis[k])


def test_compare_reports_parting_and_early_agreement():
    row = study.compare(1.0, 0.0, 1e2, theta_max=200.0, points=40)
    assert row["early_difference"] < 1e-2
    assert row["parting_theta"] is not None and row["parting_theta"] < 1.0
    assert row["cavg_discrete"] > 30  # they part while clusters are still large
    assert abs(row["share_breakage"] + row["share_dissolution"] - 1.0) < 1e-12
    assert row["share_breakage"] > 0.9  # ν = 1: breakage into empty/single parts dominates
    text = study.table([row])
    assert text.count("\n") == 2 and "| 1 | 0 | 1e+02 |" in text
