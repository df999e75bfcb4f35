"""Lacey's index and Danckwerts' intensity of segregation on a grid."""

from __future__ import annotations

import numpy as np
import pytest

from granmix.errors import ParameterError
from granmix.particles import default_cell, grid_indices
from granmix.particles.indices import cell_counts


def test_hand_computed_two_cells():
    # cell A (x in [0, 1)): 4 particles, 3 tracers; cell B (x in [1, 2)): 6 particles, 1 tracer
    x = np.array([0.1, 0.3, 0.5, 0.7, 1.1, 1.2, 1.3, 1.5, 1.7, 1.9])
    pos = np.column_stack([x, np.zeros(10), np.zeros(10)])
    tracer = np.array([1, 1, 1, 0, 1, 0, 0, 0, 0, 0], bool)
    g = grid_indices(pos, tracer, 1.0)
    p = 0.4
    var = (4 * (0.75 - p) ** 2 + 6 * (1 / 6 - p) ** 2) / 10
    s0 = p * (1 - p)
    sr = s0 * (2 - 1) / (10 - 1)
    assert g.n_cells == 2
    assert g.variance == pytest.approx(var, rel=1e-12)
    assert g.danckwerts == pytest.approx(var / s0, rel=1e-12)
    assert g.lacey == pytest.approx((s0 - var) / (s0 - sr), rel=1e-12)


def test_segregated_and_uniform_limits():
    g = np.stack(np.meshgrid(*[np.arange(12)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    left = g[:, 0] < 6                                 # tracers fill the left half exactly
    seg = grid_indices(g, left, 3.0)
    assert seg.danckwerts == pytest.approx(1.0) and seg.lacey == pytest.approx(0.0, abs=1e-12)
    # a perfectly even mixture (every cell has the same tracer fraction): sigma^2 = 0
    even = (g[:, 0] + g[:, 1] + g[:, 2] - 1.5) % 2 == 0
    ev = grid_indices(g, even, 2.0)
    assert ev.variance == pytest.approx(0.0, abs=1e-15) and ev.danckwerts == pytest.approx(0)
    assert ev.lacey > 1.0                              # more even than random


def test_random_relabelling_has_lacey_one_on_average():
    """E[sigma^2] = p(1-p)(K-1)/(N-1) exactly for random tracers on fixed cells, so the
    mean Lacey index over relabellings is 1 within its standard error."""
    rng = np.random.default_rng(11)
    pos = rng.random((3000, 3)) * 10
    k = 600
    vals = []
    for _ in range(300):
        tracer = np.zeros(3000, bool)
        tracer[rng.choice(3000, k, replace=False)] = True
        vals.append(grid_indices(pos, tracer, 2.0).lacey)
    vals = np.array(vals)
    assert abs(vals.mean() - 1.0) < 4 * vals.std(ddof=1) / np.sqrt(vals.size)
    assert vals.std() > 0.001


def test_random_expectation_is_exact_for_few_unequal_cells():
    """Two cells holding 12 and 8 particles, 8 tracers: the usual p(1-p)/n_mean would put
    the mean Lacey index of random mixtures at 1.053; the exact expectation at 1."""
    x = np.r_[np.linspace(0.05, 0.95, 12), np.linspace(1.05, 1.95, 8)]
    pos = np.column_stack([x, np.zeros(20), np.zeros(20)])
    rng = np.random.default_rng(2)
    vals = []
    for _ in range(4000):
        tracer = np.zeros(20, bool)
        tracer[rng.choice(20, 8, replace=False)] = True
        vals.append(grid_indices(pos, tracer, 1.0).lacey)
    vals = np.array(vals)
    se = vals.std(ddof=1) / np.sqrt(vals.size)
    assert abs(vals.mean() - 1.0) < 4 * se
    assert 4 * se < 0.053 / 2                          # the test tells the two apart


def test_periodic_cells_wrap_and_default_cell():
    L = 6.0
    x = np.array([0.2, 5.9, 6.3, -0.1, 3.0, 3.5])      # 6.3 -> 0.3, -0.1 -> 5.9
    pos = np.column_stack([x, np.ones(6), np.ones(6)])
    n_k, t_k = cell_counts(pos, [1, 0, 1, 0, 1, 0], 2.0, np.zeros(3), np.full(3, L),
                           [True, True, True])
    np.testing.assert_array_equal(n_k, [2, 2, 2])
    np.testing.assert_array_equal(t_k, [2, 1, 0])
    assert default_cell(np.full(5, 0.5)) == pytest.approx(3.0)


def test_errors():
    pos = np.zeros((5, 3))
    with pytest.raises(ParameterError, match="cell size must be > 0"):
        grid_indices(pos, [1, 0, 0, 0, 0], 0.0)
    with pytest.raises(ParameterError, match="grid cell"):
        grid_indices(pos, [1, 0, 0, 0, 0], 1.0)
    pos = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])
    with pytest.raises(ParameterError, match="no tracer"):
        grid_indices(pos, [0, 0, 0, 0, 0], 1.0)
    with pytest.raises(ParameterError, match="single particle"):
        grid_indices(pos, [1, 0, 0, 0, 0], 0.5)
