"""The ν = 0 closed forms over a whole batch against the scalar analytic solver, point by point.

The batch evaluates Eqs. 28-33 over numpy arrays of points and inverts them for the mixing
time; the reference here is the scalar solver (``granmix.solve(method="analytic")``: its rows
and its Brent-refined validity horizon), with the mixing time found by Brent's method on the
scalar closed form of S and the tail rate by a central difference of the scalar ln C1.
"""

import math
import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

import granmix
from granmix.solvers import analytic
from granmix.solvers.batch import solve_batch

TARGET = 0.99


def random_nu0_models(n, seed):
    """ν = 0 points over both λ, C1_0 around 1, and each process switched off in turn
    (no aggregation only with λ = 1 or C1_0 < 1: without it C0 overflows, see below)."""
    rng = np.random.default_rng(seed)
    models = []
    for k in range(n):
        kw = dict(nu=0.0, lam=float(k % 2), alpha=float(10 ** rng.uniform(-1, 2)),
                  beta=float(10 ** rng.uniform(-2.3, 0.3)), daughters=int(rng.integers(2, 11)),
                  c00=float(10 ** rng.uniform(-5, -3)),
                  c10=1.0 if rng.random() < 0.5 else float(rng.uniform(0.6, 1.4)))
        switch = rng.integers(0, 8)
        if switch < 4:
            kw[("attachment", "detachment", "breakage", "aggregation")[switch]] = False
        models.append(granmix.MixingModel(**kw))
    return models


def reference(m, theta):
    """The measures of one point from the scalar closed forms."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = granmix.solve(m, theta, method="analytic", second_moment=False)
    dispersed = res.dispersal_time is not None and res.dispersal_time <= res.theta[-1]
    t_end = res.dispersal_time if dispersed else float(res.theta[-1])
    out = {"theta_end": t_end, "horizon": res.validity_horizon, "C1": res.C1,
           "C0": res.C0, "n": res.theta.size}

    def s_minus_target(t):
        return m.c10 - float(np.exp(analytic.log_mass(m, np.array([t]))[0])) - TARGET

    hit = np.nonzero(res.S >= TARGET)[0]
    out["mixing_time"] = (brentq(s_minus_target, res.theta[hit[0] - 1], res.theta[hit[0]],
                                 xtol=1e-300, rtol=1e-14) if hit.size and hit[0] > 0
                          else math.nan)
    # C0 is monotone (Eq. 30): its maximum is at an end, and no grid value lies above it
    ends = analytic.cluster_number(m, np.array([0.0, t_end * (1 - 1e-15)]))
    out["clusters_max"] = float(ends.max())
    assert np.all(res.C0 <= out["clusters_max"] * (1 + 1e-12))
    if not dispersed:
        h = 1e-6 * t_end
        lc1 = analytic.log_mass(m, np.array([t_end - 2 * h, t_end - h, t_end]))
        out["rate_end"] = -(3 * lc1[2] - 4 * lc1[1] + lc1[0]) / (2 * h)
    return out


def close(got, want, rtol):
    if want is None or (isinstance(want, float) and math.isnan(want)):
        return math.isnan(got)
    return abs(got - want) <= rtol * abs(want) + 1e-300


@pytest.mark.parametrize(("n", "seed"), [(120, 0), pytest.param(1000, 1,
                                                                 marks=pytest.mark.system)])
def test_vectorised_closed_forms_match_the_scalar_solver(n, seed):
    models = random_nu0_models(n, seed)
    theta = granmix.theta_grid(1e4, 200, log=True, theta_min=1e-5)
    ds = solve_batch(models, theta, second_moment=False)
    assert (ds["method"] == 1).all()
    bad = []
    for p, m in enumerate(models):
        ref = reference(m, theta)
        status = int(ds["status"][p])
        if status == 2:  # C0 = C0_0 e^{bθ} stops at ln C0 = 690 (exactly, not at a grid row)
            assert not m.aggregation
            assert float(ds["theta_end"][p]) == pytest.approx(
                (690 - math.log(m.c00)) / m.beta_eff, rel=1e-12)
            continue
        checks = {"theta_end": (ref["theta_end"], 1e-12), "horizon": (ref["horizon"], 1e-6),
                  "mixing_time": (ref["mixing_time"], 1e-4),
                  "clusters_max": (ref["clusters_max"], 1e-6)}
        if "rate_end" in ref and np.isfinite(float(ds["tail_rate"][p])):
            checks["tail_rate"] = (ref["rate_end"], 1e-6)
        if "rate_end" in ref and np.isfinite(float(ds["tail_exponent"][p])):
            checks["tail_exponent"] = (-ref["rate_end"] * ref["theta_end"], 1e-6)
        for name, (want, rtol) in checks.items():
            if not close(float(ds[name][p]), want, rtol):
                bad.append((p, name, float(ds[name][p]), want))
        live = slice(0, ref["n"])
        for name in ("C0", "C1"):
            got, want = ds[name].values[p, live], ref[name]
            if not np.allclose(got, want, rtol=1e-6, atol=1e-300):
                bad.append((p, name, got[~np.isclose(got, want, rtol=1e-6)][:2]))
    assert not bad, (len(bad), bad[:8])


def test_mixing_time_inverts_the_closed_forms():
    # λ = 1, C1_0 = 1: S = θ/(1+θ) (Eq. 29); λ = 0: I = ln 100 at S = 0.99 (Eq. 32)
    models = [granmix.MixingModel(nu=0, lam=1), granmix.MixingModel(nu=0, lam=0, alpha=0.5)]
    ds = solve_batch(models, granmix.theta_grid(1e4, 30, log=True, theta_min=1e-4),
                     second_moment=False)
    assert float(ds["mixing_time"][0]) == pytest.approx(99.0, rel=1e-13)
    t = float(ds["mixing_time"][1])
    assert float(analytic.cluster_number_integral(models[1], np.array([t]))[0]) == \
        pytest.approx(math.log(100), rel=1e-13)


def test_second_moment_matches_the_scalar_solver_and_is_zero_after_dispersal():
    # C2 has no closed form: the batch integrates its linear equation like the scalar solver
    models = [granmix.MixingModel(lam=0, c10=0.8), granmix.MixingModel(lam=1)]
    theta = granmix.theta_grid(1e3, 50, log=True, theta_min=1e-3)
    ds = solve_batch(models, theta)
    for p, m in enumerate(models):
        ref = granmix.solve(m, theta, method="analytic").C2
        np.testing.assert_allclose(ds["C2"].values[p], ref, rtol=1e-6, atol=1e-300)
    assert int(ds["status"][0]) == 1 and ds["C2"].values[0][-1] == 0.0
