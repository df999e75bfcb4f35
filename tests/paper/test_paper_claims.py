"""The checks of the claims of the paper's text: the verdicts, and the numbers behind them
against closed forms computed here."""

import math

import numpy as np
import pytest

from granmix.paper.McCoy_Madras_2005 import claims, settings


@pytest.fixture(scope="module")
def checked():
    return {c.key: c for c in (check() for check in claims.CHECKS)}


def test_every_claim_is_reported_with_numbers(checked):
    assert list(checked) == [c.__name__ for c in claims.CHECKS]
    for c in checked.values():
        assert c.claim and c.source and c.rows
        assert any(ch.isdigit() for ch in c.summary)
        d = c.to_dict()
        assert d["passed"] is bool(c.passed)


@pytest.mark.parametrize("key", ["fig5a_maximum", "fig5c_slope", "lambda1_independent",
                                 "final_cluster_number", "michaels_puzinauskas"])
def test_claims_borne_out(checked, key):
    assert checked[key].passed, checked[key].summary


def test_fig5a_peak_against_the_early_asymptote(checked):
    # before the maximum C0 ~ C0_0 + (N-1) beta theta; at it dC0/dtheta = 0, i.e.
    # (N-1) beta C1 = alpha C0^2 with C1 < 1, so C0_peak < sqrt((N-1) beta / alpha)
    fam = settings.FAMILIES["fig5"]
    for curve, row in zip(fam.curves, checked["fig5a_maximum"].rows, strict=True):
        b = curve["beta"]
        assert row["C0_peak"] < math.sqrt(b / 10.0)
        assert row["C0_peak"] > 0.5 * math.sqrt(b / 10.0)
        assert 0.9 < row["slope_before"] < 1.0


def _closed_form_theta_t(alpha, beta, N, band):
    """Settling time of Cavg/Cavg_0 into theta^-1 for nu = 0, lam = 1 (Eqs. 28, 30)."""
    b, c00 = (N - 1) * beta, 1e-4
    t = np.geomspace(1e-3, 1e6, 20001)
    y = (np.exp(-b * t) + alpha * c00 * (-np.expm1(-b * t)) / b) / (1 + t)
    s = np.gradient(np.log(y), np.log(t))
    k = np.nonzero(np.abs(-s - 1) > band)[0][-1] + 1
    return t[k]


def test_transition_time_against_closed_form(checked):
    band = settings.CLAIMS["transition"]["band"]
    rows = [r for r in checked["transition_time"].rows if r["case"].startswith("ν = 0, λ = 1")]
    assert len(rows) == 3
    for r in rows:
        for v, tt in zip(r["values"], r["theta_t"], strict=True):
            p = {"alpha": 10.0, "beta": 0.05, "N": 2}
            p[{"β": "beta", "N": "N", "α": "alpha"}[r["varied"]]] = v
            assert tt == pytest.approx(_closed_form_theta_t(p["alpha"], p["beta"], p["N"],
                                                            band), rel=0.02)


def test_transition_time_moves_as_the_equations_say(checked):
    """For nu = 0, lam = 1 the transition ends near ln(b/(alpha C0_0))/b, which *decreases*
    with alpha: the paper's 'increasing alpha increases the time' does not hold there."""
    rows = {(r["case"], r["varied"]): r for r in checked["transition_time"].rows}
    assert rows[("ν = 1, λ = 0, C1", "α")]["passed"]
    assert rows[("ν = 1, λ = 0, C1", "β")]["passed"]
    assert rows[("ν = 1, λ = 0, C1", "N")]["passed"]
    a = rows[("ν = 0, λ = 1, Cavg_norm", "α")]
    assert not a["passed"] and a["theta_t"] == sorted(a["theta_t"], reverse=True)
    assert not checked["transition_time"].passed
    assert "not for" in checked["transition_time"].summary


def test_transition_shape_exponential_then_power(checked):
    rows = checked["transition_shape"].rows
    for r in rows:
        assert r["power_late"], r  # every late regime is a power law
        if r["case"].startswith(("ν = 1, λ = 0", "ν = 0, λ = 1")):
            assert r["exponential_early"], r
        else:  # nu = lam = 1: two power-law regimes (as the paper says of Fig. 6b)
            assert not r["exponential_early"], r


def test_lambda1_intensity_is_eq28(checked):
    assert all(r["max_rel_deviation"] < 1e-8 for r in checked["lambda1_independent"].rows)
    assert {r["method"] for r in checked["lambda1_independent"].rows} >= {"moments"}


def test_final_cluster_number_eq37(checked):
    for r in checked["final_cluster_number"].rows:
        assert r["C0_final"] == pytest.approx(r["theory"], rel=1e-9)


def test_claims_table_in_the_report(checked):
    from granmix.paper.McCoy_Madras_2005 import report, simulation

    run = simulation.PaperRun({}, (), [], list(checked.values()), {})
    html = report._claims_html(run)
    assert html.count('class="pass"') == sum(c.passed for c in checked.values())
    assert html.count('class="fail"') == sum(not c.passed for c in checked.values())
    for c in checked.values():
        assert report._e(c.summary) in html
