"""The likelihood of ``granmix fit``: goodness of fit, intervals that cover, the onset and
rankings with the exponential baselines, on synthetic data with the noise of a DEM series
(additive, AR(1)-correlated, :data:`granmix.fit.synthetic.DRUM_NOISE`) at a lump of 400."""

import math
import os
import sys

import numpy as np
import pytest
from scipy import stats

from granmix import fit as gf
from granmix.fit import uncertainty as unc
from granmix.fit.synthetic import DRUM_NOISE, synthetic_series

LUMP = 400
#: A drum-like design: 80 snapshots over 4 s, tau = 0.5 s.
TIMES = np.linspace(0.0, 4.0, 81)
TRUTH = {"tau": 0.5, "alpha": 2.0, "beta_eff": 0.05, "c00": 1.0 / LUMP}


def drum_like(case, seed, quantities=("S",), t0=0.0, truth=TRUTH):
    return synthetic_series(*case, t=TIMES, quantities=quantities, seed=seed, t0=t0,
                            sigma=DRUM_NOISE["sigma"], rho=DRUM_NOISE["rho"], **truth)


# --- the statistics themselves, against closed forms -----------------------------------------
def test_runs_and_lag1_of_known_sequences():
    alternating = [np.array([1.0, -1.0] * 10)]
    assert unc.lag1(alternating) == pytest.approx(-0.95)
    assert unc.runs_z(alternating) > 3            # every sign change: too many runs
    blocks = [np.array([1.0] * 10 + [-1.0] * 10)]
    assert unc.runs_z(blocks) < -3                # two runs: a systematic misfit
    # runs z of white noise is standard normal: its mean and SD over 400 draws
    rng = np.random.default_rng(0)
    z = [unc.runs_z([rng.standard_normal(80)]) for _ in range(400)]
    assert abs(np.mean(z)) < 0.2 and abs(np.std(z) - 1.0) < 0.15


def test_chi2_p_value_is_uniform_for_ar1_noise_of_known_sigma():
    """With the Satterthwaite correction, p of correlated noise of the right sigma is not
    too small: at most about 1 % of draws fall below 0.01 (binomial 1 % level)."""
    from granmix.fit.synthetic import ar1_noise

    rng = np.random.default_rng(1)
    p = [unc.goodness([ar1_noise(rng, 81, DRUM_NOISE["rho"])], 79, True)["p_value"]
         for _ in range(400)]
    low = int(np.sum(np.array(p) < 0.01))
    assert stats.binomtest(low, 400, 0.01, alternative="greater").pvalue > 0.01, low


def test_expected_lag1_of_residuals_matches_simulated_ar1_noise():
    """The residuals of a least-squares fit are less correlated than the noise: the mean
    lag-1 of simulated residuals (AR(1) noise, 2 quantities x 81 points, 3 parameters)
    agrees with expected_lag1 within 3 standard errors, and noise_lag1 undoes the bias."""
    from granmix.fit.synthetic import ar1_noise

    rng = np.random.default_rng(4)
    m, t = 81, np.linspace(0.0, 4.0, 81)
    J = np.column_stack([np.r_[np.exp(-t), 0 * t], np.r_[t / (1 + t), np.exp(-2 * t)],
                         np.r_[0 * t, 1 / (1 + t)]])
    q = np.linalg.svd(J, full_matrices=False)[0]
    for rho in (0.0, 0.42, 0.8):
        vals = []
        for _ in range(600):
            e = np.r_[ar1_noise(rng, m, rho), ar1_noise(rng, m, rho)]
            r = e - q @ (q.T @ e)
            vals.append(unc.lag1([r[:m], r[m:]]))
        mean, se = np.mean(vals), np.std(vals) / math.sqrt(len(vals))
        assert abs(mean - unc.expected_lag1(rho, q, m)) < 3 * se, (rho, mean)
        assert mean < rho - 0.01                       # the bias that is corrected
        assert abs(unc.noise_lag1(mean, J, m) - rho) < 4 * se / 0.9, rho


def test_verdict_says_when_the_noise_columns_are_too_large():
    """sigma twice the real noise: chi2/dof near 1/4, the lower-tail p-value tiny, and the
    verdict and JSON say that the noise columns look too large."""
    rng = np.random.default_rng(8)
    z = np.exp(-1.5 * TIMES)
    s = gf.series_from_arrays(TIMES, {"S": 1 - z + 0.02 * rng.standard_normal(TIMES.size)},
                              {"S": np.full(TIMES.size, 0.04)})
    report = gf.fit(s, "0:1", c00=1.0 / LUMP, progress=False)
    d = report.to_dict(arrays=False)
    assert d["within_noise"] is True and "noise columns look too large" in d["verdict"]
    best = next(c for c in d["cases"] + [d["baseline"]] if c["label"] == d["best"]["label"])
    assert best["chi2_dof"] < 0.4 and best["p_value_low"] < 1e-3


# --- the S-only case of the issue: nu = 1, lam = 0, tau = 0.5 ------------------------------------
@pytest.mark.parametrize("seed", [3])
def test_S_only_nu1_lam0_interval_contains_truth_or_says_not_identified(seed):
    s = drum_like((1.0, 0.0), seed)
    f = gf.fit_case(s, 1.0, 0.0, c00=1.0 / LUMP)
    tau = f.params["tau"]
    lo, hi = tau.ci95
    assert (not tau.identified) or (lo <= 0.5 <= hi), (tau, f.warnings)
    assert f.gof["p_value"] is not None and f.gof["dof"] == 81 - 3


# --- the onset ---------------------------------------------------------------------------------
def test_onset_is_recovered_within_its_interval():
    truth = dict(TRUTH, alpha=10.0)
    s = drum_like((0.0, 0.0), 11, quantities=("S", "scale"), t0=0.5, truth=truth)
    f = gf.fit_case(s, 0.0, 0.0, c00=1.0 / LUMP, onset="fit")
    t0 = f.params["t0"]
    assert t0.ci95[0] <= 0.5 <= t0.ci95[1], t0
    assert t0.ci95[1] - t0.ci95[0] < 0.5
    # without the onset the same data fit worse, by far more than the extra parameter
    g = gf.fit_case(s, 0.0, 0.0, c00=1.0 / LUMP, onset=0)
    assert g.criteria.aic - f.criteria.aic > 10


# --- rankings with the baselines, verdict and JSON -------------------------------------------------
def test_exponential_data_rank_the_exponential_first_and_the_json_has_the_keys():
    rng = np.random.default_rng(5)
    z = np.exp(-1.5 * TIMES)
    sig = np.full(TIMES.size, 0.02)
    s = gf.series_from_arrays(TIMES, {"S": 1 - z + sig * rng.standard_normal(TIMES.size)},
                              {"S": sig})
    report = gf.fit(s, "0:0,1:0", c00=1.0 / LUMP, onset="fit", progress=False)
    assert report.best.is_baseline or any(d["model"] == "exponential"
                                          for d in report.indistinguishable)
    d = report.to_dict(arrays=False)
    assert {"verdict", "within_noise", "onset", "ranking"} <= set(d)
    assert d["within_noise"] is True and "within its noise" in d["verdict"]
    assert math.isclose(sum(r["aic_weight"] for r in d["ranking"]), 1.0)
    keys = {"chi2", "dof", "chi2_dof", "p_value", "lag1", "runs_z", "aic_weight"}
    for c in d["cases"] + [d["baseline"], d["baseline"]["delayed"]]:
        assert keys <= set(c), c["label"]
        for p in c["params"].values():
            assert len(p["ci95"]) == 2 and isinstance(p["identified"], bool)
    k = d["baseline"]["params"]["k"]
    assert k["ci95"][0] < 1.5 < k["ci95"][1]


def test_ranking_is_by_qaic_with_one_c_hat_from_the_lowest_aic_candidate():
    """QAIC = (AIC - 2K)/c + 2K with c = max(1, chi2/dof)(1+rho)/(1-rho) of the lowest-AIC
    candidate (Burnham & Anderson 2002, 2.5), recomputed here from the JSON's own numbers;
    c = 1 is plain AIC (checked on Criteria directly)."""
    from granmix.fit.core import information_criteria

    crit = information_criteria([100.0], [50], 4, has_sigma=True)
    assert crit.qaic(1.0) == crit.aic and crit.qaic(2.0) == 100.0 / 2 + 8
    crit = information_criteria([1.0, 2.0], [10, 10], 3, has_sigma=False)
    assert crit.k_penalty == 5 and math.isclose(crit.qaic(2.0), (crit.aic - 10) / 2 + 10)
    s = drum_like((1.0, 0.0), 2001, quantities=("S", "scale"))
    report = gf.fit(s, "1:0,1:1", c00=1.0 / LUMP, progress=False)
    d = report.to_dict(arrays=False)
    every = d["cases"] + [d["baseline"]] + (
        [d["baseline"]["delayed"]] if "delayed" in d["baseline"] else [])
    ref = min(every, key=lambda c: c["aic"])
    rho = min(max(ref["rho_noise"], 0.0), 0.9)
    c_hat = max(1.0, ref["chi2_dof"]) * (1 + rho) / (1 - rho)
    assert d["c_hat"] > 1.0 and math.isclose(d["c_hat"], c_hat)
    assert d["ranking_criterion"] == "QAIC"
    qaic = {c["label"]: (c["aic"] - 2 * c["k"]) / c_hat + 2 * c["k"] for c in every}
    ranked = [r["label"] for r in d["ranking"]]
    assert ranked == sorted(qaic, key=qaic.get)
    for r in d["ranking"]:
        assert math.isclose(r["delta_aic"], qaic[r["label"]] - qaic[ranked[0]],
                            rel_tol=1e-9, abs_tol=1e-9)


def test_wrong_case_is_not_within_noise_and_the_verdict_says_so():
    """0:0 data fitted by 1:1 alone, with a tenth of the drum's noise, where the curves
    differ by more than it: within_noise is false. (0:1 is not such a pair on this design:
    at large alpha and tau its S and scale follow 0:0's within a tenth of the noise.)"""
    truth = dict(TRUTH, alpha=10.0)
    s = synthetic_series(0.0, 0.0, t=TIMES, quantities=("S", "scale"), seed=2,
                         sigma={q: v / 10 for q, v in DRUM_NOISE["sigma"].items()},
                         rho=DRUM_NOISE["rho"], **truth)
    report = gf.fit(s, "1:1", c00=1.0 / LUMP, progress=False)
    assert report.cases[0].gof["within_noise"] is False
    assert report.to_text().count("verdict: ") == 1


def test_tail_check_uses_only_points_above_the_noise_floor():
    from granmix.fit.tail import tail_comparison

    z = 1.0 / (1.0 + TIMES / 0.5)
    big = gf.series_from_arrays(TIMES, {"intensity": z}, {"intensity": np.full(TIMES.size, 1.0)})
    (entry,) = tail_comparison(big)
    assert entry["window"] is None and "too few points above the noise floor" in entry["note"]
    small = gf.series_from_arrays(TIMES, {"intensity": z},
                                  {"intensity": np.full(TIMES.size, 1e-4)})
    (entry,) = tail_comparison(small)
    assert entry["points_above_noise"] == TIMES.size
    # over the last decade (0.4..4) the log-log slope of 1/(1 + t/tau) is close to the
    # secant ln(z(4)/z(0.4)) / ln 10
    lo, hi = entry["window"]
    secant = math.log((1 + lo / 0.5) / (1 + hi / 0.5)) / math.log(hi / lo)
    assert entry["data_power"] == pytest.approx(secant, rel=0.1)


# --- coverage over seeded trials ---------------------------------------------------------------
def coverage(case, trials, quantities=("S", "scale"), seed0=100, cases=gf.DEFAULT_CASES):
    """Trials in which each identified parameter's 95 % interval holds the truth."""
    truth = dict(TRUTH, alpha=10.0) if case[0] == 0 else dict(TRUTH)
    hits, counts, first = {}, {}, 0
    for k in range(trials):
        s = drum_like(case, seed0 + k, quantities=quantities, truth=truth)
        report = gf.fit(s, cases, c00=1.0 / LUMP, progress=False)
        gen = next(c for c in report.cases if (c.nu, c.lam) == case)
        first += report.best is gen or any(d["label"] == gen.label
                                           for d in report.indistinguishable)
        for name, e in gen.params.items():
            if not e.identified:
                continue
            lo, hi = e.ci95
            counts[name] = counts.get(name, 0) + 1
            hits[name] = hits.get(name, 0) + (lo <= truth[name] <= hi)
    return hits, counts, first


def _accept(hits, counts):
    for name in counts:
        p = stats.binomtest(hits[name], counts[name], 0.95, alternative="less").pvalue
        assert p > 0.01, (name, hits[name], counts[name])


def test_reduced_coverage_and_ranking():
    """CI: 4 trials of the 0:0 case against 0:1; the slow test runs 200 of every case
    against all four."""
    hits, counts, first = coverage((0.0, 0.0), 4, cases="0:0,0:1")
    _accept(hits, counts)
    assert first >= 3


def coverage_of_generating_case(case, trials, seed0=1000):
    """Coverage of the 95 % intervals when the generating case alone is fitted: τ in every
    trial (an open end counts as reaching the bound), the others where identified."""
    truth = dict(TRUTH, alpha=10.0) if case[0] == 0 else dict(TRUTH)
    hits, counts = {}, {}
    for k in range(trials):
        s = drum_like(case, seed0 + k, quantities=("S", "scale"), truth=truth)
        f = gf.fit_case(s, *case, c00=1.0 / LUMP)
        for name, e in f.params.items():
            if e.identified or name == "tau":
                lo, hi = (v if v is not None else d for v, d in zip(e.ci95, (0.0, math.inf),
                                                                      strict=True))
                counts[name] = counts.get(name, 0) + 1
                hits[name] = hits.get(name, 0) + (lo <= truth[name] <= hi)
    return hits, counts


#: Measured with the current method (seeds 1000-1199, drum noise at 400; the noise's lag-1
#: corrected for the fit, :func:`granmix.fit.uncertainty.noise_lag1`, t quantiles, profile
#: ends to 2 % of the threshold), tau in every trial and the others where identified:
#: 0:0 tau 186/200, alpha 146/155, beta_eff 145/151; 0:1 185/200, 182/198, 187/200 (it
#: failed before: 181/200, 179/198); 1:0 188/200, 187/200, 187/200; 1:1 196/200, 194/200,
#: 196/200. All pass the binomial test at the 1 % level (smallest p = 0.041, 0:1's alpha).
@pytest.mark.slow
@pytest.mark.parametrize("case", gf.DEFAULT_CASES)
def test_coverage_200_trials_binomial(case):
    """200 seeded trials per case (drum noise at a lump of 400): the coverage of every
    identified parameter's 95 % interval is not below 95 % at the 1 % level."""
    hits, counts = coverage_of_generating_case(case, 200)
    print(f"\ncoverage {case}: " + ", ".join(f"{n} {hits[n]}/{counts[n]}" for n in counts))
    _accept(hits, counts)


def _differs_beyond_noise(case, other, truth) -> float:
    """χ² of the best fit of ``other`` to noise-free data of ``case`` with the drum σ."""
    clean = synthetic_series(*case, t=TIMES, quantities=("S", "scale"), **truth)
    sig = {q: np.full(TIMES.size, DRUM_NOISE["sigma"][q]) for q in ("S", "scale")}
    s = gf.series_from_arrays(TIMES, {c.quantity: c.measured for c in clean.channels}, sig)
    return gf.fit_case(s, *other, c00=1.0 / LUMP).gof["chi2"]


@pytest.mark.slow
@pytest.mark.parametrize("case", gf.DEFAULT_CASES)
def test_ranking_and_within_noise_200_trials(case):
    """The generating case ranks first or indistinguishable in >= 90 % of 200 trials; each
    other case whose noise-free misfit is chi2 > 100 (its curves differ from the data's by
    more than the noise) gives within_noise false in >= 90 % of them. The pairs whose
    curves do not differ by more than the noise are printed with their noise-free chi2."""
    truth = dict(TRUTH, alpha=10.0) if case[0] == 0 else dict(TRUTH)
    others = [c for c in gf.DEFAULT_CASES if c != case]
    misfit = {o: _differs_beyond_noise(case, o, truth) for o in others}
    first, rejected = 0, dict.fromkeys(others, 0)
    trials = int(os.environ.get("GRANMIX_RANKING_TRIALS", "200"))
    for k in range(trials):
        s = drum_like(case, 2000 + k, quantities=("S", "scale"), truth=truth)
        report = gf.fit(s, gf.DEFAULT_CASES, c00=1.0 / LUMP, progress=False)
        gen = next(c for c in report.cases if (c.nu, c.lam) == case)
        first += report.best is gen or any(d["label"] == gen.label
                                           for d in report.indistinguishable)
        for c in report.cases:
            if (c.nu, c.lam) in rejected:
                rejected[(c.nu, c.lam)] += c.gof["within_noise"] is False
        print(f"ranking {case} trial {k + 1}/{trials}: first or indistinguishable {first}; "
              f"within_noise false {dict(rejected)}", file=sys.stderr, flush=True)
    print(f"\nranking {case}: first or indistinguishable {first}/{trials}; "
          + "; ".join(f"{o}: noise-free chi2 {misfit[o]:.3g}, within_noise false "
                      f"{rejected[o]}/{trials}" for o in others))
    assert first >= 0.9 * trials
    for o in others:
        if misfit[o] > 100:
            assert rejected[o] >= 0.9 * trials, (o, misfit[o], rejected[o])
