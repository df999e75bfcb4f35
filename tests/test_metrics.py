"""Mixing measures, final states, mixing time, Table 1 data and the slope/rate estimators."""

import math

import numpy as np
import pytest

import granmix
from granmix import metrics
from granmix.errors import ParameterError
from granmix.model import MixingModel


def test_measures_and_zero_clusters():
    C0 = np.array([1e-4, 0.5, 0.0])
    C1 = np.array([1.0, 0.25, 0.0])
    assert metrics.mixing_effectiveness(C1).tolist() == [0.0, 0.75, 1.0]
    np.testing.assert_array_equal(metrics.scale_of_segregation(C0, C1), [1e4, 0.5, 0.0])
    np.testing.assert_array_equal(metrics.polydispersity(C0, C1, np.array([1e4, 0.25, 0])),
                                  [1.0, 2.0, 0.0])  # no clusters left: 0, like Cavg
    # C1 underflowed to 0 while clusters remain: missing, not a spurious 0
    assert np.isnan(metrics.polydispersity([1e-3], [0.0], [1e-300])[0])
    assert "1 row(s)" in metrics.polydispersity_note(metrics.polydispersity([1], [0], [1]))


def test_polydispersity_in_log_space_where_c1_squared_underflows():
    # C1 = 1e-167: C1^2 underflows to 0, but the ratio 1e-10 * 1e-300 / 1e-334 = 1e24 is finite
    p = metrics.polydispersity(np.array([1e-10]), np.array([1e-167]), np.array([1e-300]))
    assert p[0] == pytest.approx(1e24, rel=1e-12)
    assert np.isnan(metrics.polydispersity([1.0], [1e-200], [1.0])[0])  # 1e400: missing
    assert metrics.polydispersity_note(p) is None


def test_mixing_time_lam1_closed_form():
    # S = theta/(1+theta) (Eq. 29): S reaches 0.9 at theta = 9; C1 = 1e-2 at theta = 99
    res = granmix.solve(MixingModel(nu=0, lam=1), np.linspace(0, 200, 2001))
    assert metrics.mixing_time(res, S=0.9) == pytest.approx(9.0, rel=1e-3)
    assert metrics.mixing_time(res, intensity=1e-2) == pytest.approx(99.0, rel=1e-4)
    assert metrics.mixing_time(res, S=0.999) is None
    with pytest.raises(ParameterError):
        metrics.mixing_time(res)


def test_final_states_eq31_eq37_eq21():
    m = MixingModel(nu=0, alpha=10, beta=0.05, daughters=3)
    assert metrics.final_state(m) == {"S": 1.0, "C1": 0.0, "C0": pytest.approx(0.01)}
    res = granmix.solve(m, [0, 1e5])
    assert res.C0[-1] == pytest.approx(0.01, rel=1e-12)  # Eq. 37: (N-1) beta/alpha
    m1 = MixingModel(nu=1, c10=1.5, alpha=10, beta=0.05)
    f = metrics.final_state(m1)
    assert f["C1"] == pytest.approx(0.5) and f["C0"] == pytest.approx(math.sqrt(0.05 * 0.5 / 10))
    res = granmix.solve(m1, [0, 1e5])
    assert res.C0[-1] == pytest.approx(f["C0"], rel=1e-8)  # Eq. 21


def test_table1_data():
    t = metrics.TABLE1
    assert set(t) == {(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)}
    assert t[(1.0, 0.0)]["C1"].value == -2.0 and t[(1.0, 1.0)]["C0"].value == -0.5
    assert t[(0.0, 0.0)]["C1"].kind == "exp_rate"
    assert t[(0.0, 0.0)]["C1"].value == pytest.approx(0.005)
    with pytest.raises(ParameterError):
        metrics.table1(0.5, 0)


def test_estimators_on_exact_laws():
    th = np.geomspace(10, 1e4, 50)
    assert metrics.local_slope(th, 3 * th ** -1.7, 10, 1e4) == pytest.approx(-1.7, abs=1e-12)
    assert metrics.exponential_rate(th, 2 * np.exp(-0.003 * th), 10, 1e4) == pytest.approx(0.003)
    with pytest.raises(ParameterError, match="at least 3"):
        metrics.local_slope(th, th, 1e5, 1e6)


def test_validity_horizon_interpolates():
    th = np.array([0.0, 1.0, 2.0])
    C0 = np.array([1.0, 1.0, 1.0])
    C1 = np.array([4.0, 2.0, 0.5])
    # log Cavg: ln 2 at 1, ln 0.5 at 2 -> crosses zero half-way
    assert metrics.validity_horizon(th, C0, C1) == pytest.approx(1.5)
    assert metrics.validity_horizon(th, C0, C1 * 10) is None


@pytest.mark.parametrize("c10", [0.5, 1.0, 1.5])
def test_final_state_without_attachment_disperses_all_mass(c10):
    """Attachment off: dC1/dθ = -C^(λ) (Eq. 24), so every detached particle stays free and
    S_f = C1_0 (not min(C1_0, 1)). For ν = λ = 0 the mass runs out where
    I(θ) = ∫C0 = ln(1 + α C0_0 (e^{bθ} - 1)/b)/α (Eq. 30 integrated) reaches C1_0."""
    alpha, beta, c00 = 10.0, 0.05, 1e-4
    m = MixingModel(nu=0, lam=0, alpha=alpha, beta=beta, c00=c00, c10=c10, attachment=False)
    assert metrics.final_state(m) == {"S": c10, "C1": 0.0, "C0": 0.0}
    b = beta  # (N - 1) beta with N = 2
    theta_d = math.log1p(b * math.expm1(alpha * c10) / (alpha * c00)) / b  # I(θ_d) = C1_0
    res = granmix.solve(m, [0.0, 0.5 * theta_d, 2.0 * theta_d])
    assert res.dispersal_time == pytest.approx(theta_d, rel=1e-12)
    assert (res.S[-1], res.C1[-1], res.C0[-1]) == (c10, 0.0, 0.0)
    # λ = 1: C1 = C1_0 e^{-θ}, no finite dispersal; C0 keeps its ν = 0 limit (Eq. 37)
    m1 = m.with_(lam=1.0)
    f = metrics.final_state(m1)
    assert (f["S"], f["C1"]) == (c10, 0.0) and f["C0"] == pytest.approx(b / alpha)
    res = granmix.solve(m1, [0.0, 10.0, 800.0])
    assert res.C1[1] == pytest.approx(c10 * math.exp(-10.0), rel=1e-12)
    assert res.S[-1] == pytest.approx(c10, rel=1e-15) and res.C0[-1] == pytest.approx(f["C0"])
    # detachment off too: nothing leaves the clusters
    assert metrics.final_state(m.with_(detachment=False))["S"] == 0.0
