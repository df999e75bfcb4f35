"""The discrete candidates' checks of issue 12: finite-batch (kmc) data at P = 400, models
told apart on discrete data, noise-free recovery at a lump of 400, and --option reaching the
discrete and replicate fits."""

import json

import numpy as np
import pytest
from scipy import stats

from granmix.cli import main
from granmix.errors import ParameterError
from granmix.fit import fit
from granmix.fit.discrete_case import CandidateSpec, fit_settings
from granmix.fit.discrete_checks import (
    TRUTH,
    discrete_series,
    discrete_values,
    moment_gap,
    ranking_study,
)
from granmix.fit.finite_batch import binomial_p, finite_batch_coverage, kmc_series
from granmix.fit.synthetic import DRUM_NOISE


def test_kmc_series_is_one_run_with_the_drum_noise():
    """No noise: S is the run's free fraction and scale its mean cluster size over P; the
    drum noise added is AR(1) with the σ of the series' columns."""
    quiet = {"sigma": {"S": 1e-13, "scale": 1e-13}, "rho": 0.0}
    t = np.linspace(0.0, 40.0, 21)
    s = kmc_series(0.0, 1.0, seed=3, quantities=("S", "scale"), noise=quiet, t=t)
    S, scale = (c.measured for c in s.channels)
    # at t = 0 one lump of 400: no free tracer, scale 1; S grows, the lump loses mass
    assert abs(S[0]) < 1e-11 and abs(scale[0] - 1.0) < 1e-11 and S[-1] > 0.3
    # one cluster until the first break (rate beta = 0.05 for nu = 0): scale = its mass
    one = np.flatnonzero(np.isclose(scale, 1.0 - S, rtol=0.0, atol=1e-11))
    assert one[0] == 0 and one.size >= 2
    # S counts whole tracers: multiples of 1/400
    np.testing.assert_allclose(S * 400, np.round(S * 400), atol=1e-8)
    noisy = kmc_series(0.0, 1.0, seed=3, quantities=("S", "scale"), t=t)
    d = noisy.channels[0].measured - S
    assert np.all(noisy.channels[0].sigma == DRUM_NOISE["sigma"]["S"])
    assert 0.02 < np.std(d) < 0.15  # sigma_S 0.063 over 21 correlated draws


def test_binomial_acceptance_rule():
    # 200 trials: 183 inside (91.5 %) is still consistent with 95 % at the 1 % level
    assert binomial_p(183, 200) > 0.01 > binomial_p(181, 200)
    assert binomial_p(183, 200) == pytest.approx(stats.binom.cdf(183, 200, 0.95))


def test_coverage_counts_an_open_end_as_covering():
    """An open end is -inf or +inf: an interval open at both ends (an unidentified Wald
    interval, as both models report it) and one open on the side of the truth hold it; a
    closed interval beside the truth, or one open on the other side, does not."""
    from granmix.fit.finite_batch import summarise

    tau = TRUTH["tau"]
    intervals = [[None, None], [None, 2 * tau], [tau / 2, None], [tau / 4, tau / 2],
                 [None, tau / 2], [2 * tau, None]]
    records = [{m: {"params": {"tau": [tau, lo, hi, lo is not None and hi is not None]},
                    "chi2_dof": 1.0} for m in ("discrete", "moments")}
               for lo, hi in intervals]
    out = summarise(records, truth={"tau": tau})
    for m in ("discrete", "moments"):
        assert out[m]["inside"] == {"tau": 3} and out[m]["identified"] == {"tau": 1}
    assert out["trials"] == 6


def test_discrete_fit_takes_its_solver_options_and_refuses_the_others(tmp_path, capsys):
    cfg = fit_settings({"sections_per_doubling": 16, "rtol": 1e-7, "nodes": 4})
    assert cfg["sections_per_doubling"] == 16 and cfg["rtol"] == 1e-7  # nodes: QMOM's
    assert fit_settings(None)["sections_per_doubling"] == 8
    with pytest.raises(ParameterError, match="fixed grid"):
        fit_settings({"accuracy": 1e-3})
    with pytest.raises(ParameterError, match="sections_per_doubling"):
        fit_settings({"sections_per_doubling": 0})
    path = tmp_path / "d.csv"
    path.write_text("t,S\n" + "".join(f"{k},{k / 20}\n" for k in range(20)))
    for args in (["--option", "accuracy=1e-3"], ["--option", "sections-per-doubling=0"]):
        assert main(["fit", str(path), "--onset", "0", "--cases", "d1:0", "--lump-size", "6",
                     *args]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    # replicates: the options are checked, and refused, the same way (it used to ignore them)
    assert main(["fit", str(path), str(path), "--onset", "0", "--cases", "d1:0",
                 "--lump-size", "6", "--option", "accuracy=1e-3"]) == 2
    assert "fixed grid" in capsys.readouterr().err


def test_replicate_fits_use_the_given_solver_options(tmp_path):
    from granmix.fit.synthetic import synthetic_series

    paths = []
    for k in range(2):
        s = synthetic_series(1.0, 1.0, tau=2.0, alpha=10.0, beta_eff=0.05, c00=1 / 400,
                             t=np.linspace(0.0, 20.0, 15), sigma={"S": 0.03}, seed=k)
        p = tmp_path / f"A{k}.csv"
        p.write_text("t,S,sigma_S\n" + "".join(
            f"{a:.9g},{b:.9g},0.03\n" for a, b in zip(s.t, s.channels[0].measured,
                                                      strict=True)))
        paths.append(str(p))
    out = tmp_path / "r.json"
    assert main(["fit", *paths, "--cases", "1:1", "--lump-size", "400", "--onset", "0",
                 "--option", "rtol=1e-6", "--json", str(out), "--quiet"]) == 0
    case = json.loads(out.read_text())["cases"][0]
    assert case["solver_options"]["rtol"] == 1e-6


# ---------------------------------------------------------------------------------------
# Finite-batch data: kmc at P = 400 (slow; the numbers are in the closing note)


@pytest.mark.slow
@pytest.mark.parametrize("nu,lam", [(0.0, 0.0), (0.0, 1.0)])
def test_kmc_coverage_of_the_discrete_candidates_on_S(nu, lam):
    """200 kmc runs of 400 tracers with drum noise on S (the fit's default quantity), fitted
    with the kinetic noise term (granmix.fit.kinetic): the discrete candidate's 95 %
    intervals hold the truth, not below 95 % at the 1 % level."""
    r = finite_batch_coverage(nu, lam, trials=200, progress=False)
    print(nu, lam, {m: (r[m]["inside"], r[m]["identified"]) for m in ("discrete", "moments")})
    for name, p in r["discrete"]["p_binomial"].items():
        assert p > 0.01, (name, r["discrete"]["inside"])


@pytest.mark.slow
def test_kmc_with_scale_fits_within_its_noise_only_with_the_kinetic_term():
    """With scale, whose σ (4e-4, the relabelling floor) is far below the run-to-run
    scatter of one lump's size, the discrete fit's χ²/dof is tens; with the kinetic term
    (σ² + σ_kin²) it is of order one: the noise model, not the discrete model, failed."""
    from granmix.fit.finite_batch import coverage_trial

    bare = [coverage_trial(1.0, 0.0, k, quantities=("S", "scale"), kinetic=False)
            for k in range(3)]
    kin = [coverage_trial(1.0, 0.0, k, quantities=("S", "scale")) for k in range(3)]
    print([r["discrete"]["chi2_dof"] for r in bare], [r["discrete"]["chi2_dof"] for r in kin],
          [r["sigma_kin_ratio"] for r in kin])
    assert np.median([r["discrete"]["chi2_dof"] for r in bare]) > 10
    assert np.median([r["discrete"]["chi2_dof"] for r in kin]) < 2.5
    assert min(r["sigma_kin_ratio"]["scale"] for r in kin) > 5  # measured: 15x at t = 15


# ---------------------------------------------------------------------------------------
# Models told apart, noise-free recovery (slow)

#: Δχ² of the moment model on the noise-free discrete data above which the two differ by
#: more than the noise: the spread of the cross term 2 r·d is 2 sqrt(gap (1+ρ)/(1-ρ)) for
#: AR(1) noise, so at 16 (1+ρ)/(1-ρ) the moment case wins with probability about Φ(-2).
DIFFER = 16 * (1 + DRUM_NOISE["rho"]) / (1 - DRUM_NOISE["rho"])


@pytest.mark.slow
@pytest.mark.parametrize("nu,lam", [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)])
def test_discrete_data_rank_the_discrete_case_first_where_the_models_differ(nu, lam):
    gap = moment_gap(nu, lam)
    r = ranking_study(nu, lam, trials=50, progress=False)
    bad = max(r["chi2_dof_discrete"])
    print(f"{nu}:{lam} gap {gap} wins {r['wins']}/{r['trials']} worst chi2/dof {bad:.2f} "
          f"cpu {r['cpu_seconds']:.0f}")
    assert bad < 2.0  # no trial stops at a bad local optimum (d0:1 reached 19)
    if gap["moments"] > DIFFER:  # ranked by QAIC, as granmix fit ranks
        assert r["wins"] >= 45, r["delta_qaic"]


@pytest.mark.slow
def test_lump_400_recovery_error_is_the_fit_grids_and_falls_with_it():
    """ν = λ = 0 at a lump of 400, noise-free S and scale from a 128-per-doubling grid. The
    fit's error is its grid's: it falls at about second order in the section density
    (measured: 2.5-3.1 % at 8, 0.87-1.09 % at 16, 0.23-0.29 % at 32), so 1e-4 would take
    some 200 sections per doubling, beyond what a fit can afford (31 s of CPU at 32)."""
    from granmix.fit.discrete_checks import recovery_convergence

    r = recovery_convergence(0.0, 0.0, ladder=((8, 1e-5), (16, 1e-7), (32, 1e-8)))
    print(r)
    e = r["errors"]
    for name in TRUTH:
        assert e[32][name] < e[16][name] < e[8][name], (name, e)
        assert r["order"][name] > 1.6, (name, r["order"])
        assert e[8][name] < 0.05, (name, e)


def test_reference_values_are_the_discrete_solution():
    """The generated data are the public discrete solver's (S + C1 = C1_0 = 1, Eq. 26)."""
    from granmix.model import MixingModel
    from granmix.solvers import solve

    t = np.linspace(0.0, 10.0, 6)
    v = discrete_values(1.0, 0.0, 20, t)
    m = MixingModel(alpha=10.0, beta=0.05, daughters=2, nu=1.0, lam=0.0, c00=1 / 20, c10=1.0)
    r = solve(m, t / 2.0, method="discrete", mode="full", rtol=1e-8)
    np.testing.assert_allclose(v["S"], 1.0 - r.C1, atol=1e-7)
    np.testing.assert_allclose(v["scale"], r.C1 / r.C0 / 20, rtol=1e-9)


@pytest.mark.slow
def test_fit_ranks_discrete_first_on_one_small_discrete_series():
    """The default-suite version of the ranking check: a lump of 20, one seed; the study's
    trial ranks as granmix fit ranks (QAIC at the report's own c-hat, not AIC)."""
    from granmix.fit.discrete_checks import rank_trial

    s = discrete_series(1.0, 0.0, n0=20, t=np.linspace(0.0, 30.0, 16), seed=1)
    r = fit(s, [CandidateSpec("moments", 1.0, 0.0), CandidateSpec("discrete", 1.0, 0.0)],
            lump_size=20, onset=0.0, progress=False)
    qaic = {c.label: r.qaic(c) for c in r.cases}
    assert qaic["d1:0"] < qaic["1:0"], qaic
    trial = rank_trial(s, 1.0, 0.0, 20)
    assert trial["c_hat"] == pytest.approx(r.c_hat, rel=1e-6)
    assert trial["delta_qaic"] == pytest.approx(qaic["1:0"] - qaic["d1:0"], rel=1e-6)
    assert trial["best"] == r.best.label
