"""Table 1 in the particle-resolved model (paper/McCoy_Madras_2005/particle_resolved.py).

Known answers: synthetic laws; the moment model's own solutions, where Table 1 is exact
(closed forms for ν = 0, the moment ODEs for ν = 1); and the discrete model's late decay,
whose rate and plateau of C^avg are the leading eigenpair of the linear operator at C = 0
(S = C1_0), built here independently with dense linear algebra on every integer size.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg
from threadpoolctl import threadpool_limits

from granmix import metrics
from granmix.model import MixingModel
from granmix.paper.McCoy_Madras_2005 import particle_resolved as PR
from granmix.paper.McCoy_Madras_2005 import settings as S
from granmix.paper.McCoy_Madras_2005.simulation import table1_grid
from granmix.solvers import solve


def eigenmode(nu, lam, beta=0.05, max_size=300):
    """Leading eigenvalue -μ and eigenvector mean size of dC_i/dθ = (L C)_i at C = 0.

    Sizes 2..max_size. Detachment i -> i-1 at rate i^λ (a pair gives two free particles),
    attachment i -> i+1 at rate S i^λ with S = 1 (none past the top), random binary breakage
    at rate β i^ν: the parts (k, i - k), k uniform on 0..i, so each size j in 2..i receives
    2/(i+1) parts per break (j = i: the split that changes nothing).
    """
    i = np.arange(2, max_size + 1, dtype=float)
    g, b = i**lam, beta * i**nu
    up = np.where(i < max_size, g, 0.0)
    L = np.diag(-(g + up + b)) + np.diag(up[:-1], -1) + np.diag(g[1:], 1)
    L += np.triu(np.ones((i.size, i.size))) * (b * 2.0 / (i + 1.0))[None, :]
    with threadpool_limits(1):  # a small dense problem: threads only contend on a busy machine
        w, V = linalg.eig(L)
    k = int(np.argmax(w.real))
    v = np.abs(V[:, k].real)
    return -float(w[k].real), float(i @ v / v.sum())


# --- the classification -----------------------------------------------------------------
THETA = np.geomspace(1.0, 1e4, 400)


@pytest.mark.parametrize("y,kind,value", [
    (3.0 * THETA**-0.5, "power", -0.5),
    (np.exp(-0.01 * THETA), "exp_rate", 0.01),
    (7.0 + np.exp(-THETA), "plateau", 7.0),
    (THETA**-2.0, "power", -2.0),
])
def test_classify_synthetic_laws(y, kind, value):
    f = PR.classify(THETA, y, 100.0, 1000.0)
    assert f.kind == kind
    assert f.value == pytest.approx(value, rel=1e-9)
    assert f.rms < 1e-9 and f.window == (100.0, 1000.0)


def test_a_slow_power_law_is_not_a_plateau_and_a_flat_one_is():
    assert PR.classify(THETA, THETA**-0.01, 100.0, 1000.0).kind == "power"
    assert PR.classify(THETA, THETA**-1e-5, 100.0, 1000.0).kind == "plateau"


@pytest.mark.parametrize("nu,lam", S.TABLE1_CASES)
def test_classify_recovers_table1_from_the_moment_model(nu, lam):
    """Where Table 1 is exact (the moment model's own long-time laws), the classifier finds
    each entry's kind and value without being told the kind."""
    model = PR.base_model(nu, lam)
    method = "analytic" if nu == 0 else "moments"
    res = solve(model, table1_grid(), method=method)
    lo, hi = (1e4, 1e5) if nu == 0 else (1e4, 1e6)
    for q, law in metrics.table1(nu, lam, model).items():
        f = PR.classify(res.theta, getattr(res, q), lo, hi)
        assert f.kind == ("plateau" if law.kind == "limit" else law.kind), q
        tol = S.TABLE1_TOLERANCE[law.kind]
        if law.kind == "power":
            assert abs(f.value - law.value) <= tol, q
        else:
            assert abs(f.value / law.value - 1) <= max(tol, 1e-9), q


def test_crossing_and_windows():
    theta = np.array([1.0, 10.0, 100.0, 1000.0])
    y = np.log10(theta)  # linear in log θ: the interpolation is exact
    assert PR.crossing(theta, y, 1.5) == pytest.approx(10**1.5)
    assert PR.crossing(theta, y, 9.0) is None
    assert PR.crossing(theta, -y, -2.5, falling=True) == pytest.approx(10**2.5)
    t = np.geomspace(1.0, 1e3, 301)
    # ln C0 falls by 30 at θ = 301; interpolated in log θ on a 2 % grid
    lo, hi, reached = PR.late_window(t, np.exp(-0.1 * (t - 1.0)), drop=np.exp(-30.0), span=3.0)
    assert reached and hi == pytest.approx(301.0, rel=1e-3) and lo == pytest.approx(hi / 3)
    assert PR.departure(t, 1.02 * np.ones_like(t), np.ones_like(t), 0.01) == t[0]
    assert PR.departure(t, 1 + t / 1e3, np.ones_like(t), 0.1) == pytest.approx(100.0, rel=1e-3)


def test_eigenmode_reference_is_converged_in_the_top_size():
    a, b = eigenmode(1.0, 0.0, max_size=60), eigenmode(1.0, 0.0, max_size=120)
    assert a == pytest.approx(b, rel=1e-10)


# --- the discrete late decay against the eigenpair (small initial state) ------------------
def small_model(c00=0.25):
    """ν = 1, λ = 0 at C^avg_0 = 1/c00: the late law does not depend on the initial state."""
    return MixingModel(alpha=10.0, beta=0.05, daughters=2, nu=1.0, lam=0.0, c00=c00)


def test_discrete_late_laws_are_the_leading_eigenpair():
    mu, cavg = eigenmode(1.0, 0.0, max_size=120)
    theta = np.concatenate([[0.0], np.geomspace(1.0, 1200.0, 80)])
    r = solve(small_model(), theta, method="discrete", **S.TABLE1_PARTICLE_RESOLVED["solver"])
    lo, hi, reached = PR.late_window(r.theta, r.C0)
    assert reached and 300 < lo < hi < 1200
    laws = {q: PR.classify(r.theta, PR._quantity(r.C0, r.C1, q), lo, hi) for q in PR.QUANTITIES}
    assert laws["C0"].kind == laws["C1"].kind == "exp_rate"
    assert laws["Cavg"].kind == "plateau"
    assert laws["C0"].value == pytest.approx(mu, rel=1e-4)
    assert laws["C1"].value == pytest.approx(mu, rel=1e-4)
    assert laws["Cavg"].value == pytest.approx(cavg, rel=1e-4)


def _hand_made_case():
    """A CaseResult with round numbers, for the writers."""
    win = (300.0, 900.0)
    laws = {"C0": PR.LawFit("exp_rate", 0.04, win, 1e-7),
            "C1": PR.LawFit("exp_rate", 0.04, win, 1e-7),
            "Cavg": PR.LawFit("plateau", 5.0, win, 1e-8)}
    moment = metrics.table1(1.0, 0.0)
    kmc = [PR.KMCCheck(q, f.kind, (150.0, 220.0), f.value, f.value * 1.01, f.value * 0.02,
                       f.kind) for q, f in laws.items()]
    return PR.CaseResult(1.0, 0.0, laws, {"C0": moment["C0"], "C1": moment["C1"],
                                          "Cavg": moment["Cavg_norm"]}, True,
                         [{"level": 0.01, "theta": 0.1, "theta_coarse": 0.1,
                           "cavg_discrete": 200.0, "cavg_moments": 198.0},
                          {"level": 0.1, "theta": None, "theta_coarse": None}],
                         kmc, {"clusters_per_batch": [400.0, 20.0], "runs": 8})


def test_sentence_counts_the_entries():
    text = PR.sentence([_hand_made_case()])
    assert text.startswith("Of the 3 entries of Table 1, 0 keep their kind")
    assert "levels off at 5 to 5 particles" in text
    assert PR.survival([_hand_made_case()])["kind_kept"] == []


def test_report_section_and_csv():
    from granmix.paper.McCoy_Madras_2005 import report, simulation

    case = _hand_made_case()
    assert all(k.agrees for k in case.kmc)  # z = 0.5
    run = simulation.PaperRun({}, (), [], [], {}, [case])
    # the section follows the checks of the text unless asked for or against
    assert simulation.steps(("fig4",), claims=True) == \
        simulation.steps(("fig4",), claims=True, particle_resolved=False) + len(S.TABLE1_CASES)
    assert simulation.steps(("fig4",), claims=False, particle_resolved=True) == \
        simulation.steps(("fig4",), claims=False) + len(S.TABLE1_CASES)
    text = report.table1_particle_resolved_csv(run).splitlines()
    assert text[0] == "nu,lam,quantity,kind,value,window_lo,window_hi"
    assert text[1:] == ["1,0,C0,exp_rate,0.040000000000000001,300,900",
                        "1,0,C1,exp_rate,0.040000000000000001,300,900",
                        "1,0,Cavg,plateau,5,300,900"]
    html = report._table1_pr_html(run)
    assert "levels off at 5" in html and "never" in html and "z = +0.50" in html
    assert "<span class=\"pass\">agrees</span>" in html and "is an exponential" in html
    assert run.numbers()["table1_particle_resolved"][0]["laws"]["Cavg"]["kind"] == "plateau"
    assert "Not measured" in report._table1_pr_html(simulation.PaperRun({}, (), [], [], {}))


SMALL_KMC = {"particles": 2000, "runs": 4, "seed": 7, "counts": (200.0, 20.0), "points": 12,
             "bootstrap": 60, "z_max": 3.0}


@pytest.mark.slow
def test_departures_and_kmc_check_of_a_small_case():
    """The whole measurement of one case at C^avg_0 = 20 with a batch of 100 clusters."""
    case = PR.measure_case(1.0, 0.0, model=small_model(0.05), kmc_cfg=SMALL_KMC)
    d1, d10 = case.departures
    assert d1["level"] == 0.01 and d10["level"] == 0.1
    assert 0 < d1["theta"] < d10["theta"]
    assert d10["theta"] == pytest.approx(d10["theta_coarse"], rel=0.01)
    assert d10["cavg_discrete"] > d10["cavg_moments"]  # fewer clusters in the discrete model
    assert len(case.kmc) == 3
    for c in case.kmc:
        assert np.isfinite(c.se) and c.se > 0 and c.agrees, c


# --- the paper's table (slow: about a minute) ---------------------------------------------
@pytest.mark.slow
def test_the_particle_resolved_table1():
    cases = PR.run()
    for c in cases:
        mu, cavg = eigenmode(c.nu, c.lam, max_size=2400 if (c.nu, c.lam) == (0, 1) else 300)
        assert c.reached
        assert c.laws["C0"].kind == c.laws["C1"].kind == "exp_rate"
        assert c.laws["Cavg"].kind == "plateau"
        # ν = 0, λ = 1: the eigenvector reaches far up; the 2400-size reference is 1e-3 off
        tol = 2e-3 if (c.nu, c.lam) == (0, 1) else 1e-4
        assert c.laws["C0"].value == pytest.approx(mu, rel=tol)
        assert c.laws["Cavg"].value == pytest.approx(cavg, rel=tol)
        d1, d10 = c.departures
        assert d1["theta"] < d10["theta"]
        assert d10["theta"] == pytest.approx(d10["theta_coarse"], rel=0.01)
        assert all(k.agrees for k in c.kmc), c.kmc
    assert len(PR.rows(cases)) == 12
