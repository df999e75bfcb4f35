"""The stochastic system against the deterministic particle-resolved model (method "discrete").

The ensemble mean of a system of size Ω differs from the deterministic solution by O(1/Ω)
(aggregation is quadratic in the cluster number, attachment couples each cluster to the
fluctuating free-particle count), and a single run's spread is O(Ω^{-1/2}). Both laws are
measured here with enough runs that the standard error lies below the bias. The default
suite measures two sizes; the slow test five.
"""

from __future__ import annotations

import numpy as np
import pytest

import granmix
from granmix.studies import kmc_scaling

#: Figure 2's kinetics (N = 2, ν = λ = 0, β = 0.05) with clusters of 10 particles and
#: weaker aggregation, so that a fully discrete reference of moderate size is exact.
MODEL = granmix.MixingModel(alpha=2.0, beta=0.05, c00=0.1)


def reference(theta, max_size, top_octave):
    ref = granmix.solve(MODEL, theta, method="discrete", mode="full", max_size=max_size,
                        rtol=1e-10)
    # aggregates past max_size are not formed: keep that share small
    assert ref.counters["top_octave_mass"] < top_octave
    return ref


def check_laws(study, col, k_sigma=3.0):
    for q in ("C0", "C1"):
        # the standard error lies below the bias measured, at every size
        b, s = study.bias[q][:, col], study.sem[q][:, col]
        assert np.all(np.abs(b) > 2.0 * s), (q, b, s)
        slope, se = study.exponent("bias", q, col)
        assert abs(slope + 1.0) < k_sigma * se, (q, slope, se)
        spread, _ = study.exponent("spread", q, col)
        assert abs(spread + 0.5) < 0.03, (q, spread)
    # C0: the 1/Ω law is told apart from an Ω^{-1/2} law
    slope, se = study.exponent("bias", "C0", col)
    assert abs(slope + 0.5) > k_sigma * se, (slope, se)
    # the mean exceeds the deterministic cluster number: the finite system aggregates slower
    assert np.all(study.bias["C0"][:, 1:] > 0)
    # and it keeps less mass in clusters
    assert np.all(study.bias["C1"][:, 2:] < 0)


def test_bias_and_spread_scale_with_system_size():
    theta = np.array([0.0, 2.0, 5.0, 10.0])
    # max_size 160 is 1e-4 of C0 away from 640 at θ = 10 (0.2/Ω against a bias of ~10/Ω)
    ref = reference(theta, 160, 0.05)
    study = kmc_scaling.size_scaling(MODEL, theta, [500, 2000], 16000, ref, seed=3, workers=2)
    check_laws(study, col=3)


@pytest.mark.slow
def test_bias_and_spread_scaling_study():
    theta = np.array([0.0, 2.0, 5.0, 10.0, 20.0])
    ref = reference(theta, 640, 1e-4)
    study = kmc_scaling.size_scaling(MODEL, theta, [500, 1000, 2000, 4000, 8000], 16000, ref,
                             seed=11, workers=2)
    for col in (3, 4):
        check_laws(study, col)
        # bias·Ω is constant across a factor 16 in Ω
        scaled = study.bias["C0"][:, col] * study.omega
        err = study.sem["C0"][:, col] * study.omega
        mean = np.average(scaled, weights=err ** -2)
        assert np.all(np.abs(scaled - mean) < 3.5 * err), (scaled, err)


def test_size_dependent_rates_agree_with_the_discrete_solution():
    """λ = 2/3, ν = 1, sum kernel: the class majorants, against the deterministic model.

    At Ω = 2·10^4 the O(1/Ω) bias (about 10-20/Ω at λ = 0, above) is below the ensemble's
    standard error, so the mean must match within a few standard errors plus 30/Ω.
    """
    model = granmix.MixingModel(alpha=2.0, beta=0.05, nu=1.0, lam=2.0 / 3.0, daughters=3,
                                kernel="sum", q=2.0, c00=0.1)
    theta = np.array([0.0, 2.0, 5.0, 10.0])
    ref = granmix.solve(model, theta, method="discrete", mode="full", max_size=160, rtol=1e-10)
    assert ref.counters["top_octave_mass"] < 1e-3
    res = granmix.solve(model, theta, method="kmc", particles=20000, runs=100, seed=8,
                        workers=2, progress=False)
    omega = res.settings["omega"]
    for q in ("C0", "C1"):
        err = np.abs(res.columns()[q] - ref.columns()[q])
        assert np.all(err <= 4.0 * res.extra[f"{q}_sem"] + 30.0 / omega * ref.columns()[q]), q
