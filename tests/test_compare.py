"""granmix compare: two conditions' replicates, the test of "same rates", ratios with
intervals, model-free mixing times, JSON, table and figure; its size and power."""

import dataclasses
import json
import math
import os
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from granmix.cli import main
from granmix.errors import ParameterError
from granmix.fit.compare import (
    columns_noise,
    compare,
    crossing_time,
    replicate_sigma,
    superposition_shifts,
)
from granmix.fit.data import series_from_arrays
from granmix.fit.synthetic import DRUM_NOISE, synthetic_series

TRUTH = {"alpha": 10.0, "beta_eff": 0.05, "c00": 1 / 400}
T = np.linspace(0.0, 4.0, 40)


def group(tau, seed, n=3, t=T, sigma=None, rho=0.0, quantities=("S",), columns=None,
          case=(0.0, 0.0), truth=None):
    """n replicates of ``case`` (default 0:0, TRUTH) with AR(1) noise of sd ``sigma``; their
    sigma columns say ``columns`` (default: the true sd)."""
    sigma = sigma or {"S": 0.03}
    out = []
    for k in range(n):
        s = synthetic_series(*case, tau=tau, **(truth or TRUTH), t=t, quantities=quantities,
                             sigma=sigma, rho=rho, seed=seed + k)
        if columns is not None:
            s = series_from_arrays(s.t, {c.quantity: c.measured for c in s.channels},
                                   {q: np.full(s.t.size, columns[q]) for q in quantities})
        s.source = f"g{seed}_{k}.csv"
        out.append(s)
    return out


def write(path, s):
    ch = s.channels[0]
    path.write_text("t,S,sigma_S\n" + "".join(
        f"{a:.9g},{b:.9g},{c:.9g}\n" for a, b, c in zip(s.t, ch.measured, ch.sigma,
                                                       strict=True)))


def test_crossing_time_of_a_monotone_curve_is_exact():
    t = np.linspace(0.0, 1.0, 11)
    assert crossing_time(t, t, 0.55) == pytest.approx(0.55)
    assert crossing_time(t, t, 2.0) is None
    noisy = t + np.where(np.arange(11) % 2, 0.05, -0.05)  # isotonic regression pools these
    assert 0.4 < crossing_time(t, noisy, 0.5) < 0.6


def _curves(shifts, sd, column, seed=0, n=240):
    """Replicates of S = 1 - exp(-(t - shift)) (0 before), iid N(0, sd) noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 6.0, n)
    out = []
    for k, shift in enumerate(shifts):
        S = 1.0 - np.exp(-4.0 * np.maximum(t - shift, 0.0)) + sd * rng.standard_normal(n)
        s = series_from_arrays(t, {"S": S}, {"S": np.full(n, column)})
        s.source = f"r{k}.csv"
        out.append(s)
    return out


def test_replicate_sigma_is_the_scatter_between_aligned_replicates():
    # the sample variance over replicates is unbiased for the noise variance: 240 times of
    # 4 replicates give 720 degrees of freedom, the sd within ~3 % (1 sd)
    reps = _curves([0.0, 0.0, 0.0, 0.0], 0.05, 0.01)
    sig, summary = replicate_sigma(reps)
    assert summary["S"]["replicate_sd"] == pytest.approx(0.05, rel=0.1)
    assert summary["S"]["sigma_columns_rms"] == pytest.approx(0.01)
    assert summary["S"]["from_replicates"] > 0.95
    assert all(np.all(d["S"] >= 0.01) for d in sig)
    # columns above the scatter are kept: sigma = max(replicates, columns)
    sig, summary = replicate_sigma(_curves([0.0, 0.0, 0.0], 0.05, 0.3))
    assert all(np.allclose(d["S"], 0.3) for d in sig)
    assert summary["S"]["from_replicates"] == 0.0
    # runs that start at other times are aligned on their onsets: the steep rise no longer
    # counts as scatter
    shifted = _curves([0.0, 0.5, 1.0, 0.25], 0.05, 0.01, seed=1)
    assert replicate_sigma(shifted)[1]["S"]["replicate_sd"] > 0.15
    assert replicate_sigma(shifted, [0.1, 0.6, 1.1, 0.35])[1]["S"]["replicate_sd"] == \
        pytest.approx(0.05, rel=0.12)
    with pytest.raises(ParameterError, match="one onset per series"):
        replicate_sigma(shifted, [0.0])


def test_superposition_shifts_align_replicates_without_a_fit():
    # replicates of one curve started 0.5, 1.0 and 0.25 later, with noise of sd 0.05: the
    # shifts come back to within a sampling interval (0.025), and aligned on them the
    # scatter is the noise
    reps = _curves([0.0, 0.5, 1.0, 0.25], 0.05, 0.01, seed=1)
    shifts = superposition_shifts(reps)
    np.testing.assert_allclose(shifts, [0.0, 0.5, 1.0, 0.25], atol=0.025)
    assert replicate_sigma(reps, shifts)[1]["S"]["replicate_sd"] == pytest.approx(0.05, rel=0.12)
    # runs that all start together need no shift
    assert np.max(np.abs(superposition_shifts(_curves([0.0, 0.0, 0.0], 0.05, 0.01)))) <= 0.025


def test_same_rates_test_takes_the_replicates_as_the_unit():
    """Δχ² between the groups over the within-group Δχ² (joint minus single fits), on
    d and Σ d (n_g − 1) degrees of freedom; the points' test where a group has no
    replicates."""
    from types import SimpleNamespace

    from scipy import stats

    from granmix.fit.compare import _p_same_warning, same_rates_test, within_groups

    def fit(chi2, rates=("tau", "alpha", "beta_eff"), dof=200, n=210):
        return SimpleNamespace(gof={"chi2": chi2, "dof": dof, "lag1": 0.0},
                               params={p: None for p in (*rates, "t0")},
                               criteria=SimpleNamespace(n_points=n))

    h1 = [fit(100.0), fit(90.0)]
    singles = [[fit(30.0), fit(31.0), fit(33.0)], [fit(40.0), fit(44.0)]]
    assert within_groups(h1, singles) == (6.0 + 6.0, 3 * 2 + 3 * 1)
    t = same_rates_test(fit(220.0), h1, True, None, singles=singles)
    assert t["df"] == 3 and t["df_within"] == 9 and t["delta_chi2"] == 30.0
    assert t["p_same"] == pytest.approx(stats.f.sf((30.0 / 3) / (12.0 / 9), 3, 9))
    assert t["p_points"] == pytest.approx(stats.chi2.sf(30.0, 3))  # s2 = 1 here
    one = same_rates_test(fit(220.0), h1, True, None, singles=[[h1[0]], [h1[1]]])
    assert "df_within" not in one and one["p_same"] == pytest.approx(stats.chi2.sf(30.0, 3))
    # each test's p_same comes with what the size study found for it; no p, no warning
    # the replicates' test is sized right; where it does not reject, its power is the news
    assert t["p_same"] < 0.05 and _p_same_warning(t) is None
    # with fitted onsets epsilon is its lower bound 1/d: F on (1, 9/3) df
    fitted = same_rates_test(fit(260.0), h1, True, None, singles=singles, onsets_fitted=True)
    assert fitted["epsilon"] == pytest.approx(1 / 3) and fitted["epsilon_estimate"] == 1.0
    assert fitted["p_same"] == pytest.approx(stats.f.sf((70.0 / 3) / (12.0 / 9), 1, 3))
    assert "lower bound" in fitted["test"] and _p_same_warning(fitted) is None
    weak = same_rates_test(fit(194.0), h1, True, None, singles=singles)
    assert weak["p_same"] >= 0.05 and "little power" in _p_same_warning(weak)
    assert "onset fitted" in _p_same_warning(dict(weak, onsets_fitted=True))
    assert "independent evidence" in _p_same_warning(one)
    assert _p_same_warning(same_rates_test(fit(220.0), [fit(220.0)], True, None)) is None


def test_sphericity_epsilon_is_greenhouse_geissers_of_the_gram_matrix():
    """ε = (tr G)²/(d tr G²) of the deviations' Gram matrix, clipped to [1/d, 1]; the
    inner product of series on other times reads each at the other's times."""
    from granmix.fit.compare import sphericity

    t = np.linspace(0.0, 1.0, 50)
    basis = [np.sin(np.pi * (j + 1) * t) for j in range(3)]  # orthogonal on the grid
    norms = [float(b @ b) for b in basis]

    def vecs(lams):
        return [(t, {"S": math.sqrt(lam / n) * b}) for lam, n, b in
                zip(lams, norms, basis, strict=True)]

    for lams in ([4.0, 4.0, 4.0], [9.0, 1.0, 1.0], [1e6, 1.0, 1.0]):
        eps, eig = sphericity(vecs(lams), 3)
        np.testing.assert_allclose(eig, sorted(lams, reverse=True), rtol=1e-9)
        assert eps == pytest.approx(max(sum(lams) ** 2 / (3 * sum(v * v for v in lams)),
                                        1 / 3))
    # one direction: epsilon 1/d, F(1, nu_w/d); two replicates along one curve on different
    # grids: their inner product is that of the curve read at each grid
    eps, eig = sphericity([(t, {"S": basis[0]}), (t[::2], {"S": -2.0 * basis[0][::2]})], 3)
    assert eps == pytest.approx(1 / 3)
    assert eig[0] == pytest.approx(norms[0] + 4.0 * float(basis[0][::2] @ basis[0][::2]),
                                   rel=0.05)


def test_epsilon_corrected_f_has_its_size_in_the_linear_model():
    """The Box/Greenhouse-Geisser reference F(εd, εν_w) in the model the test assumes: each
    replicate's deviation is Gaussian along d = 3 directions of unequal variance λ, 3 + 3
    replicates. F(d, ν_w) is liberal there (13 % at λ = 100, 1, 1), the corrected F is not."""
    from scipy import stats

    from granmix.fit.compare import sphericity

    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1.0, 30)
    basis = np.array([np.sin(np.pi * (j + 1) * t) for j in range(3)])
    basis /= np.sqrt((basis * basis).sum(axis=1))[:, None]
    lam = np.sqrt([100.0, 1.0, 1.0])
    n_trials, reject, reject_nominal = 1000, 0, 0
    for _ in range(n_trials):
        x = rng.standard_normal((2, 3, 3)) * lam  # group, replicate, direction
        m = x.mean(axis=1)
        dev = x - m[:, None, :]
        B = float(np.sum((m[0] - m[1]) ** 2)) * 3 / 2
        W = float(np.sum(dev * dev))
        F = (B / 3) / (W / 12)
        eps, _ = sphericity([(t, {"S": v @ basis}) for v in dev.reshape(6, 3)], 3)
        reject += stats.f.sf(F, 3 * eps, 12 * eps) < 0.05
        reject_nominal += stats.f.sf(F, 3, 12) < 0.05
    assert stats.binom.cdf(reject_nominal, n_trials, 0.05) > 0.999  # liberal: ~13 %
    assert stats.binom.cdf(reject, n_trials, 0.05) > 0.005    # not below 5 % at the 1 % level
    assert stats.binom.sf(reject - 1, n_trials, 0.05) > 0.005  # nor above


def test_mixing_time_intervals_take_the_replicates_as_the_unit():
    """value × exp(± t_{n−1} s/√n) of the logs of the series' own times; Welch's t for the
    difference; open where a series does not reach the level."""
    from scipy import stats

    from granmix.fit.compare import difference_interval, replicate_interval

    each = [1.0, 1.2, 0.9]
    r = replicate_interval(1.05, each)
    se = np.std(np.log(each), ddof=1) / math.sqrt(3)
    f = math.exp(stats.t.ppf(0.975, 2) * se)
    assert r["ci95"] == pytest.approx([1.05 / f, 1.05 * f])
    assert r["interval"] == "replicates: t on 2 df" and r["df"] == 2
    assert replicate_interval(1.05, [1.0, None, 0.9])["ci95"] == [None, None]
    other = replicate_interval(2.0, [1.8, 2.2, 2.1, 1.9])
    va, vb = r["se"] ** 2, other["se"] ** 2
    df = (va + vb) ** 2 / (va * va / 2 + vb * vb / 3)
    half = stats.t.ppf(0.975, df) * math.sqrt(va + vb)
    assert difference_interval(r, other, None, None) == pytest.approx([-0.95 - half,
                                                                       -0.95 + half])
    assert difference_interval(r, replicate_interval(2.0, [None, 2.0]), None, None) == \
        [None, None]


def test_ratio_interval_takes_the_replicates_as_the_unit():
    """exp(ln r ± t_ν s √(1/n1 + 1/n2)), s² the single fits' ln scatter about their group's
    joint value on ν = Σ (n_g − 1); the groups' standard errors without replicates."""
    from scipy import stats

    from granmix.fit.compare import _ratio
    from granmix.fit.core import Estimate

    a, b = Estimate(2.0, 0.2), Estimate(1.0, 0.1)
    singles = [[1.8, 2.2, 2.0], [0.9, 1.1]]
    r = _ratio(a, b, singles)
    ss = sum((math.log(v) - math.log(2.0)) ** 2 for v in singles[0]) + \
        sum((math.log(v) - 0.0) ** 2 for v in singles[1])
    half = stats.t.ppf(0.975, 3) * math.sqrt(ss / 3 * (1 / 3 + 1 / 2))
    assert r["value"] == 2.0 and r["interval"] == "replicates: t on 3 df"
    assert r["ci95"] == pytest.approx([2.0 * math.exp(-half), 2.0 * math.exp(half)])
    se = half / stats.t.ppf(0.975, 3)  # its t test of ln r = 0 excludes 1 at p < 0.05 only
    assert r["p_equal"] == pytest.approx(2 * stats.t.sf(math.log(2.0) / se, 3))
    assert (r["p_equal"] < 0.05) == (r["ci95"][0] > 1.0)
    one = _ratio(a, b, [[2.0], [0.9, 1.1]])  # a group of one series: the standard errors
    assert one["ci95"] == pytest.approx([2.0 * math.exp(-1.96 * math.sqrt(0.02)),
                                         2.0 * math.exp(1.96 * math.sqrt(0.02))], rel=1e-3)
    assert _ratio(a, Estimate(1.0, math.inf, identified=False), singles)["ci95"] == [None, None]


def test_mixing_time_beyond_the_data_is_a_warning():
    from granmix.fit.compare import _mixing_warnings, mixing_times

    slow = _curves([0.0, 0.0], 0.01, 0.01, n=40)
    for s in slow:  # S only reaches 1 - exp(-0.6) = 0.45 by t = 6
        s.channels[0].z[:] = np.exp(-0.1 * s.t)
    mixing, boots = mixing_times(slow, n_boot=40)
    assert mixing["t50"]["value"] is None
    text = _mixing_warnings(mixing, boots, slow)
    assert text[0].startswith("S does not reach 0.5 within the data (last time 6)")


def test_compare_tells_a_tau_difference_and_gives_intervals(capsys):
    kw = {"sigma": {"S": 0.03, "scale": 0.004}, "quantities": ("S", "scale")}
    r = compare({"slow": group(0.006, 0, **kw), "fast": group(0.003, 10, **kw)}, "0:0",
                onset=0.0, n_boot=60, progress=True)
    # one progress line per stage on stderr (the fits' bars are tqdm's)
    stages = [ln for ln in capsys.readouterr().err.splitlines()
              if ln.startswith("granmix compare:")]
    assert stages == ["granmix compare: fitting group slow (3 series)",
                      "granmix compare: fitting group fast (3 series)",
                      "granmix compare: the shared-rates fit of 0:0 (6 series)",
                      "granmix compare: mixing times t50, t90 (60 bootstrap resamples per "
                      "group)"]
    assert r.case == "0:0" and r.p_same < 1e-3
    assert r.noise["source"] == "replicates"
    assert set(r.noise["groups"]["slow"]) == {"S", "scale"}
    assert "pooled over both groups" in r.to_text()
    # one sigma per quantity for every series of both groups (at least its column)
    pooled = r.noise["groups"]["slow"]["S"]["sigma_pooled"]
    assert pooled == r.noise["groups"]["fast"]["S"]["sigma_pooled"]
    for g in ("slow", "fast"):
        for s in r.groups[g].members:
            np.testing.assert_allclose(s.channels[0].sigma, max(pooled, 0.03))
    lo, hi = r.ratios["tau"]["ci95"]
    assert lo < r.ratios["tau"]["value"] < hi
    d = r.to_dict()
    assert set(d) >= {"p_same", "ratios", "mixing_times", "groups"}
    assert set(d["ratios"]) == {"tau", "alpha", "beta_eff"}
    for name in ("t50", "t90"):
        m = d["mixing_times"][name]
        assert set(m) == {"slow", "fast"}
        assert m["slow"]["value"] > m["fast"]["value"]  # the slow group mixes later
        lo, hi = m["slow"]["ci95"]
        assert lo <= m["slow"]["value"] <= hi
    assert d["groups"]["slow"]["cases"][0]["model"] == "moments"
    assert "p_same" in r.to_text()


def test_cli_compare_json_figure_and_bad_input(tmp_path, capsys):
    files = {}
    # S alone: 0:0's tau, alpha and beta_eff trade off along a valley; the dry group's
    # joint fit (seed 20) ends where none is identified, the open intervals checked below
    for name, tau, seed in (("wet", 0.006, 0), ("dry", 0.003, 20)):
        files[name] = []
        for k, s in enumerate(group(tau, seed, n=2)):
            p = tmp_path / f"{name}{k}.csv"
            write(p, s)
            files[name].append(str(p))
    out, fig = tmp_path / "c.json", tmp_path / "c.png"
    assert main(["compare", "--group", "wet", *files["wet"], "--group", "dry", *files["dry"],
                 "--cases", "0:0", "--onset", "0", "--bootstrap", "40", "--noise", "columns",
                 "--json", str(out), "--plot", str(fig)]) == 0
    cap = capsys.readouterr()
    text = cap.out
    assert "same rates?" in text and "noise: the sigma columns (asked for)" in text
    d = json.loads(out.read_text())
    # the warnings reach stderr and the JSON, one spelling of an open interval end
    assert cap.err.splitlines() == [f"granmix: warning: {w}" for w in d["warnings"]]
    assert any(w.startswith("dry: tau of 0:0 is not identified by the data: its 95 % "
                            "interval is [open, open]") for w in d["warnings"])
    assert "[-," not in cap.err + text and "-]" not in cap.err + text
    assert d["ratio_of"] == "wet / dry"
    t50 = d["mixing_times"]["t50"]
    assert t50["wet"]["value"] > t50["dry"]["value"]  # S alone: the model-free times tell
    # two series per group: the intervals take the replicates as the unit (t on 1 df)
    assert t50["wet"]["interval"] == "replicates: t on 1 df"
    assert len(t50["wet"]["per_series"]) == 2
    assert d["noise"]["source"] == "columns"
    assert fig.stat().st_size > 1000
    for args in (["--group", "wet", *files["wet"]],                       # one group
                 ["--group", "a", *files["wet"], "--group", "a", *files["dry"]],
                 ["--group", files["wet"][0], files["wet"][1], "--group", "dry",
                  *files["dry"]],                                          # no name
                 ["--group", "wet", "--group", "dry", *files["dry"]],     # no files
                 ["--group", "wet", str(tmp_path / "none.csv"), "--group", "dry",
                  *files["dry"]]):
        assert main(["compare", *args, "--cases", "0:0"]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_one_series_group_and_noise_columns_keep_the_sigma_columns():
    two, one = group(0.006, 0, n=2), group(0.003, 10, n=1)
    assert columns_noise({"a": two, "b": two}, "replicates") is None
    assert "one series" in columns_noise({"a": two, "b": one}, "replicates")["why"]
    assert columns_noise({"a": two, "b": two}, "columns") == {"source": "columns",
                                                              "why": "asked for"}
    with pytest.raises(ParameterError, match="noise must be one of"):
        columns_noise({"a": two, "b": two}, "guess")


#: Run-to-run noise of the scale at 400 tracers as a multiple of its sigma column
#: (DRUM_NOISE's 4e-4): the example's replicate drums (examples/drum/README.md, 3 per
#: condition, 8 revolutions, 82 tracers) scatter 19 times their sigma_scale (rms), while
#: their S scatters less than sigma_S (0.8 times), so S keeps its column. The fifth round's
#: trials used it (``kinetic=False``); the kinetic scatter of a real 400-tracer run is larger
#: (the scale's sd is 0.04-0.25 over the trials' window, 100-600 times its column).
SCALE_FACTOR = 20.0
#: Runs of the finite batch behind the ensemble mean the kinetic deviations are taken from.
KINETIC_MEAN_RUNS = 400
KINETIC_MEAN_SEED = 90_400


@dataclass(frozen=True)
class Design:
    """A size and power design: the case, its alpha, beta_eff and C0_0, the first group's
    tau, the times (60 over ``t_end``) and the measurement noise added to a run's kinetic
    scatter, as a multiple of the drum's (DRUM_NOISE: its sd, which the sigma columns say,
    and its lag-1 correlation 0.42)."""

    nu: float = 0.0
    lam: float = 0.0
    truth: tuple = tuple(TRUTH.items())
    tau: float = 0.005
    t_end: float = 4.0
    measurement: float = 1.0

    @property
    def case(self):
        return (self.nu, self.lam)

    @property
    def values(self) -> dict:
        return dict(self.truth)

    @property
    def label(self) -> str:
        return f"{self.nu:g}:{self.lam:g}"

    @property
    def columns(self) -> dict:
        """The measurement noise's sd per quantity (the series' sigma columns)."""
        return {q: self.measurement * DRUM_NOISE["sigma"][q] for q in ("S", "scale")}

    @property
    def id(self) -> str:
        return self.label + ("" if self.measurement == 1.0 else f"-m{self.measurement:g}")


#: The trials' design since the fifth round: case 0:0, tau 0.005 s, 4 s.
D00 = Design()
#: Case 0:1 at the example drum's cohesive fit with S and scale by the fourth round's
#: compare (tau 1.76 s, alpha 32.6, beta_eff 2.17; 8 revolutions, 8 s; the current compare
#: prefers 0:0 on those drums: examples/drum/README.md), a lump of 400.
D01 = Design(0.0, 1.0, (("alpha", 32.56), ("beta_eff", 2.168), ("c00", 1 / 400)), 1.764, 8.0)
#: The same two with the noise of the 400-tracer run itself: its kinetic scatter, and a
#: measurement noise a tenth of the drum's (whose sigma_S overstates a snapshot's own noise
#: before full mixing 1.6-5 times: granmix.particles.noise).
D00K = dataclasses.replace(D00, measurement=0.1)
D01K = dataclasses.replace(D01, measurement=0.1)


def kinetic_mean(theta, runs=KINETIC_MEAN_RUNS, design=D00):
    """Ensemble mean of S and of the scale C1/(C0 n0) over ``runs`` kmc runs of one lump of
    400 tracers (the design's case, alpha and beta_eff) at the sorted ``theta``; the scale's
    mean over the runs that still have a cluster."""
    from granmix.fit.kinetic import batch_runs

    S, C0, C1 = batch_runs(*design.case, design.values, theta, 400, runs=runs,
                           seed=KINETIC_MEAN_SEED)
    alive = C0 > 0
    scale = np.where(alive, C1 / np.where(alive, C0, 1.0) / 400, 0.0)
    return S.mean(axis=0), scale.sum(axis=0) / np.maximum(alive.sum(axis=0), 1)


def kinetic_group(tau, seed, mean, n=3, t=T, design=D00):
    """n replicates with the noise of a 400-tracer run: the moment model's S and scale of
    the design's case (tau, its alpha and beta_eff), plus one kmc run's deviation from the
    ensemble mean (the kinetic scatter of granmix.fit.kinetic, here drawn whole: a run's
    deviation persists in time), plus the drum's measurement noise (AR(1), lag-1 0.42, the
    sigma columns σ_S 0.063, σ_scale 4e-4, which the series carry; times the design's
    ``measurement``). ``mean``: (theta grid,
    mean S, mean scale) of :func:`kinetic_mean`, holding t/tau. A run's times after its
    last cluster dissolved are dropped (it has no mean cluster size), as a measured series
    would have no scale."""
    from granmix.fit.kinetic import batch_runs

    theta = t / tau
    grid, mean_S, mean_scale = mean
    at = np.searchsorted(grid, theta)
    assert np.allclose(grid[at], theta, rtol=1e-12, atol=0.0)
    S, C0, C1 = batch_runs(*design.case, design.values, theta, 400, runs=n,
                           seed=10**6 + int(seed))
    cols = design.columns
    out = []
    for k, base in enumerate(group(tau, seed, n=n, t=t, sigma=cols, rho=DRUM_NOISE["rho"],
                                   quantities=("S", "scale"), case=design.case,
                                   truth=design.values)):
        keep = C0[k] > 0
        dev = {"S": S[k] - mean_S[at], "scale": C1[k] / np.where(keep, C0[k], 1.0) / 400
               - mean_scale[at]}
        values = {c.quantity: (c.measured + dev[c.quantity])[keep] for c in base.channels}
        s = series_from_arrays(t[keep], values, {q: np.full(keep.sum(), cols[q])
                                                 for q in cols})
        s.source = f"k{seed}_{k}.csv"
        out.append(s)
    return out


def _trials(n_trials, ratio, seed0=0, noises=("replicates",), onset=0.0, kinetic=True,
            n_rep=3, design=D00):
    """p_same over trials: two groups of ``n_rep`` replicates, S and scale at 60 times, tau
    differing by ``ratio``, with the noise of a 400-tracer run (:func:`kinetic_group`: the
    kinetic scatter of one kmc run of 400 tracers plus the drum's AR(1) measurement noise of
    the sigma columns; ``kinetic=False``: the fifth round's design, the scale's kinetic
    part stood in for by AR(1) noise SCALE_FACTOR times its column, S's by nothing).
    One column of p per noise source of compare; ``onset="fit"`` fits each series' onset
    (compare then aligns the replicates on them before it measures their scatter)."""
    t = np.linspace(0.0, design.t_end, 60)
    cols = {q: DRUM_NOISE["sigma"][q] for q in ("S", "scale")}
    true = {"S": cols["S"], "scale": SCALE_FACTOR * cols["scale"]}
    kw = {"t": t, "sigma": true, "rho": DRUM_NOISE["rho"], "quantities": ("S", "scale"),
          "columns": cols, "case": design.case, "truth": design.values}
    taus = (design.tau, design.tau * ratio)
    if kinetic:
        grid = np.unique(np.concatenate([t / tau for tau in taus]))
        mean = (grid, *kinetic_mean(grid, design=design))
    ps = []
    for k in range(n_trials):
        seed = seed0 + 100 * k
        if kinetic:
            a, b = (kinetic_group(tau, seed + d, mean, n=n_rep, t=t, design=design)
                    for tau, d in zip(taus, (0, 50), strict=True))
        else:
            a, b = (group(tau, seed + d, n=n_rep, **kw)
                    for tau, d in zip(taus, (0, 50), strict=True))
        reports = [compare({"a": a, "b": b}, design.label, onset=onset, n_boot=20,
                           noise=noise, progress=False, lump_size=400) for noise in noises]
        # then the first noise's replicate test (the seventh round's p_same), the kinetic
        # covariance's test of tau alone, and the points' test (the fifth round's p_same)
        t0 = reports[0].test
        ps.append([r.p_same for r in reports] + [
            t0.get("p_replicates", t0["p_same"]), t0.get("kinetic", {}).get("p_tau"),
            t0.get("p_points", math.nan)])
        print(f"trial {k + 1}/{n_trials}: p_same " + ", ".join(f"{p:.3g}" for p in ps[-1][:-3])
              + f"; replicates' test {ps[-1][-3]:.3g}; kinetic tau test {ps[-1][-2]}; "
              f"points' test {ps[-1][-1]:.3g}", file=sys.stderr, flush=True)
    return np.array(ps, dtype=float)


def _n_trials(default):
    return int(os.environ.get("GRANMIX_COMPARE_TRIALS", default))


@pytest.mark.slow
@pytest.mark.parametrize("design", [
    D00, D01, D00K, D01K],
    ids=lambda d: d.id)
def test_size_same_parameters_give_p_above_005_in_about_95_percent(design):
    """Tenth round (BENCHMARKS.md), p >= 0.05 with the kinetic covariance's p_same, then
    its test of tau alone, with a tenth of the drum's measurement noise: 191/200 and
    199/200 (0:0), 94/100 and 91/100 (0:1 at the drum's point); with the drum's noise
    24/25 and 24/25 (0:0), 25/25 and 25/25 (0:1). Seventh round (the replicate test, then p_same): 188 of 200 (0:0), 186/200
    (0:1)."""
    from scipy import stats

    # GRANMIX_COMPARE_CONTRAST=1: also the same trials with the sigma columns as the noise
    contrast = os.environ.get("GRANMIX_COMPARE_CONTRAST") == "1"
    ps = _trials(_n_trials(100), 1.0, design=design,
                 noises=("replicates", "columns") if contrast else ("replicates",))
    accepted = [int(v) for v in np.sum(ps >= 0.05, axis=0)]
    accept = accepted[0]
    print(f"size, {design.id}, S and scale: p_same >= 0.05 in {accept}/{len(ps)} with "
          "the replicates' noise"
          + (f", {accepted[1]}/{len(ps)} with the sigma columns" if contrast else "")
          + f"; the replicates' test {accepted[-3]}/{len(ps)}, the kinetic tau test "
          f"{accepted[-2]}/{len(ps)}, the points' test {accepted[-1]}/{len(ps)}")
    # not fewer acceptances than a 95 % test allows at the 1 % level: p_same (the kinetic
    # covariance's test) and the kinetic test of tau alone
    assert stats.binom.cdf(accept, len(ps), 0.95) > 0.01
    assert stats.binom.cdf(accepted[-2], len(ps), 0.95) > 0.01


@pytest.mark.slow
def test_size_with_the_onsets_fitted_and_the_replicates_aligned():
    """Seventh round (BENCHMARKS.md): with each series' onset fitted the test takes epsilon
    at its lower bound 1/d; p >= 0.05 in 192 of 200 trials (96 %, binomial P = 0.79) (with the estimated
    epsilon it had accepted 176/200, 88 %)."""
    from scipy import stats

    ps = _trials(_n_trials(40), 1.0, onset="fit")[:, 0]
    accept = int(np.sum(ps >= 0.05))
    print(f"size, S and scale, onsets fitted: p >= 0.05 in {accept}/{ps.size}")
    assert stats.binom.cdf(accept, ps.size, 0.95) > 0.01


#: Power at a tau ratio of 1.3 (BENCHMARKS.md): (design, replicates per group) -> told apart
#: / trials by the test of tau alone with the kinetic covariance (ninth round, onsets fixed;
#: p_same, every rate on F(3, 12), in brackets); the seventh round's replicate test for
#: 5 + 5 and with the onsets fitted, where p_same is still that test.
POWER_MEASURED = {("0:0", 3): "17/25 (p_same 11/25; tenth round)",
                  ("0:1", 3): "17/25 (p_same 13/25; tenth round)",
                  ("0:0-m0.1", 3): "169/200 (p_same 125/200; tenth round)",
                  ("0:1-m0.1", 3): "84/100 (p_same 64/100; tenth round)",
                  ("0:0", 5): "27/30 (p_same 24/30, the replicate test 13/30; tenth round)",
                  ("0:0", 3, "fit"): "14/50 (replicate test, seventh round)"}


def _not_met(why):
    return pytest.mark.xfail(strict=False, reason="not met: " + why + " (BENCHMARKS.md)")


@pytest.mark.slow
@pytest.mark.parametrize("design, n_rep, onset", [
    pytest.param(D00K, 3, 0.0, id="0:0-m0.1-3"),
    pytest.param(D01K, 3, 0.0, id="0:1-m0.1-3"),
    pytest.param(D00, 3, 0.0, marks=_not_met(
        "the kinetic test of tau alone finds 17/25 at 0:0 with the drum's measurement noise (p_same 11/25); an oracle that knows alpha, beta_eff and the covariance "
        "finds 0.77"), id="0:0-3"),
    pytest.param(D01, 3, 0.0, marks=_not_met(
        "17/25 at 0:1 with the drum's measurement noise (p_same 13/25); the oracle 0.85"), id="0:1-3"),
    pytest.param(D00, 5, 0.0, id="0:0-5"),
    pytest.param(D00, 3, "fit", marks=_not_met(
        "14/50 with each series' onset fitted, where the kinetic test is not run and "
        "epsilon is its lower bound 1/d (seventh round)"), id="0:0-3-onsets-fitted")])
def test_power_tau_30_percent_apart_told_apart_in_80_percent(design, n_rep, onset):
    """The groups differ in tau alone, so the test that asks that question is the one
    held to 80 %: the kinetic covariance's test of tau alone where it runs (onsets fixed),
    else p_same (the replicate test)."""
    both = _trials(_n_trials(100), 1.3, seed0=7, n_rep=n_rep, design=design, onset=onset)
    same, tau = both[:, 0], both[:, -2]
    told = tau if np.all(np.isfinite(tau)) else same
    power = float(np.mean(told < 0.05))
    key = (design.id, n_rep) + (("fit",) if onset == "fit" else ())
    print(f"power at tau ratio 1.3, {design.id}, S and scale, {n_rep} + {n_rep} replicates"
          f"{', onsets fitted' if onset == 'fit' else ''}: {power:.2f} over {told.size} "
          f"trials (measured: {POWER_MEASURED[key]}); p_same {float(np.mean(same < 0.05)):.2f}"
          f", the replicates' test {float(np.mean(both[:, -3] < 0.05)):.2f}, the points' "
          f"test {float(np.mean(both[:, -1] < 0.05)):.2f}")
    assert power >= 0.8


@pytest.mark.slow
def test_default_candidates_moment_cases_then_the_discrete_twin_of_the_best(monkeypatch):
    # series that say they come from granmix particles (metadata: a lump of 8 tracers, so
    # that the discrete model is cheap): no cases given, onsets fitted, replicate noise.
    # The defaults are cut to the two nu = 0 cases of each model (the staging is the same
    # as for the four, at a fraction of the time)
    from granmix.fit import compare as cmp
    from granmix.fit.discrete_case import parse_candidates

    monkeypatch.setattr(cmp, "_default_specs",
                        lambda groups: parse_candidates("0:0,0:1,d0:0,d0:1"))

    def particles_group(tau, seed):
        out = group(tau, seed, n=2, t=np.linspace(0.0, 4.0, 30))
        for k, s in enumerate(out):
            s.metadata = {"lump_size": 8, "format": "granmix-particles-1"}
            s.channels[0].measured[:] = 1.0 - s.channels[0].z  # S as measured
            s.source = f"p{seed}_{k}.csv"
        return out

    r = compare({"a": particles_group(0.006, 0), "b": particles_group(0.003, 10)},
                n_boot=20, progress=False)
    moments = ["0:0", "0:1"]
    for g in ("a", "b"):
        labels = [c.label for c in r.groups[g].cases]
        assert labels[:2] == moments and len(labels) == 3  # one discrete case, fitted last
    twin = r.groups["a"].cases[2]
    best = min(moments, key=lambda m: sum(next(c for c in r.groups[g].cases if c.label == m)
                                          .criteria.aic for g in ("a", "b")))
    assert twin.model_kind == "discrete" and twin.label == "d" + best
    assert r.case in moments + [twin.label]
    assert any(n.startswith("candidates: the moment model's four integer cases") for n in r.notes)
    assert set(r.noise["shifts"]["a"]) == {"p0_0.csv", "p0_1.csv"}


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    out = capsys.readouterr().out
    for opt in ("--group", "--cases", "--bootstrap", "--json", "--plot", "--onset", "--noise"):
        assert opt in out


def test_one_panel_function_draws_series_and_fits_for_fit_and_compare():
    from granmix.plotting import pyplot
    from granmix.plotting.fit import series_and_fits

    plt = pyplot()
    fig, ax = plt.subplots()
    t = np.linspace(0.1, 1.0, 5)
    series_and_fits(ax, t, t, [(t, t, {"ls": "-", "label": "a"}), (t, 2 * t, {"ls": "--"})],
                    sigma=0.1 * t, label="data")
    assert len(ax.containers) == 1  # the error bars
    assert len(ax.lines) == 3  # the points and the two curves
    series_and_fits(ax, t, t, label=None)  # points only, no legend entry
    assert len(ax.lines) == 4
    assert [h.get_label() for h in ax.get_legend_handles_labels()[0]] == ["a", "data"]
    plt.close(fig)
