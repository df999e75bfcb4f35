"""Particle-resolved (discrete) candidates of granmix fit: parsing, predictions, recovery,
ranking against the moment model, and the CLI."""

import json
import math

import numpy as np
import pytest

from granmix.cli import main
from granmix.errors import ParameterError
from granmix.fit.data import series_from_arrays
from granmix.fit.discrete_case import (
    CandidateSpec,
    fit_discrete_case,
    lump_particles,
    parse_candidates,
    predict_discrete,
)
from granmix.model import MixingModel
from granmix.solvers import solve

TRUTH = {"tau": 2.0, "alpha": 10.0, "beta_eff": 0.05}


def reference(nu, lam, n0, t, tau=2.0, alpha=10.0, beta=0.05):
    """S (free fraction) and C1/C0/n0 of the discrete solver's public path: in full mode
    (every integer size) for small lumps, else with 32 sections per doubling (4x the fit's)."""
    m = MixingModel(alpha=alpha, beta=beta, daughters=2, nu=nu, lam=lam, c00=1 / n0, c10=1.0)
    grid = {"mode": "full"} if n0 <= 50 else {"sections_per_doubling": 32}
    r = solve(m, np.asarray(t) / tau, method="discrete", rtol=1e-8, **grid)
    assert r.theta.size == np.size(t), r.message
    return r.extra["S_free"], r.C1 / r.C0 / n0, r.C0


def test_parse_candidates_prefixes():
    specs = parse_candidates("0:1,m1:0,d0:1,d0.5:0.667")
    assert specs == [CandidateSpec("moments", 0.0, 1.0), CandidateSpec("moments", 1.0, 0.0),
                     CandidateSpec("discrete", 0.0, 1.0), CandidateSpec("discrete", 0.5, 0.667)]
    assert [s.label for s in specs] == ["0:1", "1:0", "d0:1", "d0.5:0.667"]
    assert parse_candidates([(1, 1)]) == [CandidateSpec("moments", 1.0, 1.0)]
    for bad, match in [("x0:1", "prefix"), ("k0:1", "kmc"), ("d0:1,d0:1", "twice"),
                       ("d0", "pairs"), ("", "at least one")]:
        with pytest.raises(ParameterError, match=match):
            parse_candidates(bad)
    assert lump_particles(400.0) == 400
    for bad in (None, 1.0, 20.5, math.inf):
        with pytest.raises(ParameterError):
            lump_particles(bad)


@pytest.mark.parametrize("nu,lam", [(0.0, 1.0)])
def test_prediction_is_the_discrete_solution_and_adds_the_random_baseline(nu, lam):
    t = np.linspace(0.0, 20.0, 11)
    S, scale, C0 = reference(nu, lam, 10, t)
    p = predict_discrete(nu, lam, TRUTH, t, ["S", "scale", "clusters"], 10)
    assert np.max(np.abs((1 - p.z["S"]) - S)) < 1e-4  # z of S is 1 - S
    assert np.max(np.abs(p.z["scale"] / scale - 1)) < 2e-3
    assert np.max(np.abs(p.z["clusters"] / C0 - 1)) < 2e-3
    # a random mixture where 60 % of tracers are single and chance clusters hold 2.5
    base = {"frac_single_random": np.full(t.size, 0.6),
            "mean_cluster_size_random": np.full(t.size, 2.5),
            "mean_cluster_size": np.r_[10.0, np.ones(t.size - 1)]}
    q = predict_discrete(nu, lam, TRUTH, t, ["S", "scale", "clusters"], 10, base, t)
    np.testing.assert_allclose(q.z["S"], p.z["S"])  # normalised S = the model's S
    Sq = 1 - q.z["S"]
    chance = Sq * 0.4
    C1 = p.z["scale"] * 10 * p.z["clusters"]  # C1 = Cavg C0
    np.testing.assert_allclose(q.z["clusters"], p.z["clusters"] + chance / 2.5)
    np.testing.assert_allclose(q.z["scale"], (C1 + chance) / (p.z["clusters"] + chance / 2.5)
                               / 10.0, rtol=1e-12)
    assert q.z["scale"][0] == pytest.approx(1.0)


def test_noise_free_discrete_data_are_recovered():
    """A small lump (5 particles), ν = 1, λ = 0: recovered to 1e-4 from data of a finer grid."""
    t = np.linspace(0.0, 30.0, 10)
    S, scale, _ = reference(1.0, 0.0, 5, t)
    s = series_from_arrays(t, {"S": S, "scale": scale},
                           {"S": np.full(t.size, 0.01), "scale": np.full(t.size, 0.001)})
    f = fit_discrete_case(s, 1.0, 0.0, n0=5, onset=0.0,
                          start={"tau": 2.5, "alpha": 7.0, "beta_eff": 0.07})
    assert f.model_kind == "discrete" and f.label == "d1:0"
    for name, v in TRUTH.items():
        assert f.params[name].value == pytest.approx(v, rel=1e-4)
        lo, hi = f.params[name].ci95
        assert lo < v < hi
    # unchecked intervals (compare's starting fits): the same values and chi2
    g = fit_discrete_case(s, 1.0, 0.0, n0=5, onset=0.0, intervals=False,
                          start={"tau": 2.5, "alpha": 7.0, "beta_eff": 0.07})
    assert g.gof["chi2"] == f.gof["chi2"]
    assert all(g.params[n].value == f.params[n].value for n in TRUTH)


def test_cli_refuses_bad_discrete_cases_with_one_line(tmp_path, capsys):
    path = tmp_path / "d.csv"
    path.write_text("t,S\n" + "".join(f"{k},{k / 20}\n" for k in range(20)))
    for args, match in [(["--cases", "d1:0"], "lump size"), (["--cases", "q1:0"], "prefix"),
                        (["--cases", "d1:0", "--lump-size", "6.5"], "whole lump"),
                        (["--cases", "k1:0", "--lump-size", "6"], "kmc")]:
        assert main(["fit", str(path), "--onset", "0", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and match in err, err


@pytest.mark.slow
def test_cli_ranks_discrete_and_moment_cases_together(tmp_path):
    t = np.linspace(0.0, 30.0, 16)
    S, scale, _ = reference(1.0, 0.0, 6, t)
    rng = np.random.default_rng(3)
    path = tmp_path / "d.csv"
    rows = ["t,S,scale,sigma_S,sigma_scale"] + [
        f"{a:.6g},{b + 0.01 * rng.standard_normal():.6g},"
        f"{c + 0.001 * rng.standard_normal():.6g},0.01,0.001"
        for a, b, c in zip(t, S, scale, strict=True)]
    path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "f.json"
    assert main(["fit", str(path), "--quantity", "S,scale", "--cases", "1:0,d1:0",
                 "--lump-size", "6", "--onset", "0", "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    models = {c["label"]: c["model"] for c in d["cases"]}
    assert models == {"1:0": "moments", "d1:0": "discrete"}
    assert {r["label"] for r in d["ranking"]} >= {"1:0", "d1:0", "exp"}
    assert d["best"]["label"] == "d1:0"


@pytest.mark.slow
@pytest.mark.parametrize("nu,lam", [(1.0, 0.0), (1.0, 1.0)])
def test_lump_400_noise_free_recovery(nu, lam):
    """ν = 1 at a lump of 400: recovered to 1e-4 on the fit's own grid (ν = 0 needs the
    reference grid: tests/test_fit_discrete_checks.py)."""
    from granmix.fit.discrete_checks import discrete_series

    s = discrete_series(nu, lam, t=np.linspace(0.0, 60.0, 200))
    f = fit_discrete_case(s, nu, lam, n0=400, onset=0.0,
                          start={"tau": 1.5, "alpha": 5.0, "beta_eff": 0.1})
    for name, v in TRUTH.items():
        assert f.params[name].value == pytest.approx(v, rel=1e-4), name


def test_onset_column_is_the_derivative_of_the_residuals():
    """The onset's column, from the shifted copy of the base solve, against a central
    difference of step 1e-4 τ (two more solves): within 2 %, where the old step of a
    hundredth of the data's span (0.3 τ here) was 10 % off."""
    from granmix.fit.discrete_case import FD_STEP, DiscreteObjective, discrete_candidate

    t = np.linspace(0.0, 60.0, 61)
    truth = dict(TRUTH, t0=3.5)
    p = predict_discrete(0.0, 1.0, truth, np.maximum(t - truth["t0"], 0.0), ["S"], 20)
    s = series_from_arrays(t, {"S": 1 - p.z["S"]}, {"S": np.full(t.size, 0.05)})
    cand = discrete_candidate(s, 0.0, 1.0, n0=20, onset="fit")
    obj = DiscreteObjective(s, cand, FD_STEP)
    x = cand.to_x(truth)
    col = obj.jacobian(x)[:, cand.free.index("t0")]
    h = 1e-4 * truth["tau"]
    xp, xm = x.copy(), x.copy()
    xp[-1] += h
    xm[-1] -= h
    central = (obj(xp) - obj(xm)) / (2 * h)
    assert np.linalg.norm(col - central) < 0.02 * np.linalg.norm(central)


def test_fit_and_ridge_profiles_start_from_one_generic_grid():
    """The fit's starts (after its three around the warm start) and a ridge profile's
    starts are the same generic grid, written out here by hand for a 50-time-unit series
    with a fitted onset: τ at the reference point's and at 0.1 × 50, α of 1, 10, 100,
    β_eff of 1e-3, 1e-2, 0.1, the onset at the reference point's; τ outermost. No solve:
    the objective is replaced by one of equal χ² everywhere (the sort is stable)."""
    from granmix.fit.discrete_case import _starts, discrete_candidate, generic_grid

    t = np.linspace(0.0, 50.0, 11)
    s = series_from_arrays(t, {"S": 1.0 - np.exp(-t / 10.0)}, {"S": np.full(t.size, 0.05)})
    cand = discrete_candidate(s, 0.0, 1.0, n0=20, onset="fit")

    class Flat:  # the objective's interface that the starts use, χ² = 0 everywhere
        candidate, series, free = cand, s, cand.free

        def __call__(self, x):
            return np.zeros(1)

    start = {"tau": 3.0, "alpha": 2.0, "beta_eff": 0.02, "t0": 1.5}
    ln = math.log

    def by_hand(tau, t0, alphas=(1.0, 10.0, 100.0)):  # alphas=(): α held by the profile
        return [[ln(tu), *(ln(a) for a in alpha), ln(b), t0]
                for tu in (tau, 5.0) for alpha in ([(a,) for a in alphas] or [()])
                for b in (1e-3, 1e-2, 1e-1)]

    fit = _starts(Flat(), start)
    assert len(fit) == 3 + 18
    around = [(2.0, 0.02), (0.2, 0.02), (2.0, 0.002)]
    assert [list(x) for x in fit[:3]] == [[ln(3.0), ln(a), ln(b), 1.5] for a, b in around]
    assert [list(x) for x in fit[3:]] == by_hand(3.0, 1.5)
    assert len(_starts(Flat(), start, generic=False)) == 3

    estimate = cand.to_x({"tau": 4.0, "alpha": 30.0, "beta_eff": 0.07, "t0": 2.5})
    ridge = generic_grid(Flat(), estimate, held=1)  # a profile of α: the others' starts
    assert [list(y) for y in ridge] == by_hand(4.0, 2.5, alphas=())
    assert [list(x) for x in generic_grid(Flat(), estimate)] == by_hand(4.0, 2.5)


def test_unidentified_moment_interval_is_reported_open_as_a_discrete_one(tmp_path, capsys):
    """The moment model reports an unidentified Wald interval open, on screen and in JSON,
    by the discrete candidates' rule: S alone over θ <= 10 of case 0:0 (truth α = 1,
    β_eff = 0.5, τ = 2) identifies τ and β_eff but not α, whose Wald interval in ln α
    (finite: its standard error is) spans a factor of about 1e5 (it was printed as
    [0.00196, 211]). The identified ones keep their finite ends."""
    t = np.linspace(0.0, 20.0, 20)
    m = MixingModel(alpha=1.0, beta=0.5, daughters=2, nu=0, lam=0, c00=1 / 400, c10=1.0)
    S = 1.0 - solve(m, t / 2.0, method="analytic").C1
    S = S + 0.02 * np.random.default_rng(1).standard_normal(t.size)
    path, out = tmp_path / "m.csv", tmp_path / "m.json"
    path.write_text("t,S,sigma_S\n" + "".join(f"{a:.6g},{b:.6g},0.02\n"
                                              for a, b in zip(t, S, strict=True)))
    assert main(["fit", str(path), "--cases", "0:0", "--lump-size", "400", "--onset", "0",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    p = json.loads(out.read_text())["cases"][0]["params"]
    alpha = p["alpha"]
    assert alpha["ci95"] == [None, None] and alpha["identified"] is False
    assert 0 < alpha["stderr"] / alpha["value"] < 10  # finite Wald ends, a factor > 1e4 apart
    assert 2 * 1.96 * alpha["stderr"] / alpha["value"] > math.log(1e4)
    for name, truth in (("tau", 2.0), ("beta_eff", 0.5)):
        lo, hi = p[name]["ci95"]
        assert p[name]["identified"] and lo < truth < hi
    row = next(line for line in text.splitlines() if line.startswith("0:0 "))
    assert row.count("[open, open]") == 1
    assert "alpha is not identified by the data: its 95 % interval is [open, open]" in text


def test_joint_fit_of_replicates_reports_an_unidentified_interval_open():
    """The joint fit of replicates (granmix fit A1.csv A2.csv, compare's groups) follows the
    single fits' rule: two series of S from 0:0 (α = 1, β_eff = 0.5, τ = 2, σ = 0.08)
    identify τ and β_eff but not α, whose finite Wald ends (its standard error is 11 times
    α) are reported open."""
    from granmix.fit.replicates import fit_replicates

    t = np.linspace(0.0, 20.0, 20)
    m = MixingModel(alpha=1.0, beta=0.5, daughters=2, nu=0, lam=0, c00=1 / 400, c10=1.0)
    S = 1.0 - solve(m, t / 2.0, method="analytic").C1
    reps = []
    for k in (1, 2):
        noise = 0.08 * np.random.default_rng(k).standard_normal(t.size)
        reps.append(series_from_arrays(t, {"S": S + noise}, {"S": np.full(t.size, 0.08)}))
        reps[-1].source = f"A{k}.csv"
    joint = fit_replicates(reps, "0:0", onset=0, c00=1 / 400, progress=False).cases[0]
    alpha = joint.params["alpha"]
    assert alpha.ci95 == [None, None] and not alpha.identified
    assert 2 * 1.96 * alpha.stderr / alpha.value > math.log(1e4)  # finite, but > 1e4 apart
    assert math.isfinite(alpha.stderr)
    for name in ("tau", "beta_eff"):
        assert joint.params[name].identified and None not in joint.params[name].ci95
    assert ("alpha is not identified by the joint data: its 95 % interval is [open, open]"
            in joint.warnings)
