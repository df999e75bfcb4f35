"""granmix compare: two conditions' replicates, the test of "same rates", ratios with
intervals, model-free mixing times, JSON, table and figure; its size and power."""

import json
import os

import numpy as np
import pytest

from granmix.cli import main
from granmix.fit.compare import compare, crossing_time
from granmix.fit.synthetic import DRUM_NOISE, synthetic_series

TRUTH = {"alpha": 10.0, "beta_eff": 0.05, "c00": 1 / 400}
T = np.linspace(0.0, 4.0, 40)


def group(tau, seed, n=3, t=T, sigma=None, rho=0.0, quantities=("S",)):
    sigma = sigma or {"S": 0.03}
    out = []
    for k in range(n):
        s = synthetic_series(0.0, 0.0, tau=tau, **TRUTH, t=t, quantities=quantities,
                             sigma=sigma, rho=rho, seed=seed + k)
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


def test_compare_tells_a_tau_difference_and_gives_intervals():
    kw = {"sigma": {"S": 0.03, "scale": 0.004}, "quantities": ("S", "scale")}
    r = compare({"slow": group(0.006, 0, **kw), "fast": group(0.003, 10, **kw)}, "0:0",
                onset=0.0, n_boot=60, progress=False)
    assert r.case == "0:0" and r.p_same < 1e-3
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
    for name, tau, seed in (("wet", 0.006, 0), ("dry", 0.003, 10)):
        files[name] = []
        for k, s in enumerate(group(tau, seed, n=2)):
            p = tmp_path / f"{name}{k}.csv"
            write(p, s)
            files[name].append(str(p))
    out, fig = tmp_path / "c.json", tmp_path / "c.png"
    assert main(["compare", "--group", "wet", *files["wet"], "--group", "dry", *files["dry"],
                 "--cases", "0:0", "--onset", "0", "--bootstrap", "40", "--json", str(out),
                 "--plot", str(fig)]) == 0
    assert "same rates?" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["ratio_of"] == "wet / dry"
    t50 = d["mixing_times"]["t50"]
    assert t50["wet"]["value"] > t50["dry"]["value"]  # S alone: the model-free times tell
    assert d["mixing_time_differences"]["t50"]["ci95"][0] > 0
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


def _trials(n_trials, ratio, seed0=0):
    """p_same over trials: two groups of 3 replicates with the noise of a 400-tracer drum
    run (granmix.fit.synthetic.DRUM_NOISE: sigma_S 0.063, AR(1) lag-1 0.42), tau differing by
    ``ratio``."""
    t = np.linspace(0.0, 4.0, 60)
    ps = []
    for k in range(n_trials):
        seed = seed0 + 100 * k
        a = group(0.005, seed, t=t, sigma={"S": DRUM_NOISE["sigma"]["S"]}, rho=DRUM_NOISE["rho"])
        b = group(0.005 * ratio, seed + 50, t=t, sigma={"S": DRUM_NOISE["sigma"]["S"]},
                  rho=DRUM_NOISE["rho"])
        ps.append(compare({"a": a, "b": b}, "0:0", onset=0.0, n_boot=20,
                          progress=False).p_same)
    return np.array(ps)


def _n_trials(default):
    return int(os.environ.get("GRANMIX_COMPARE_TRIALS", default))


@pytest.mark.slow
def test_size_same_parameters_give_p_above_005_in_about_95_percent():
    from scipy import stats

    ps = _trials(_n_trials(100), 1.0)
    accept = int(np.sum(ps >= 0.05))
    print(f"size: p >= 0.05 in {accept}/{ps.size}")
    # not fewer acceptances than a 95 % test allows at the 1 % level
    assert stats.binom.cdf(accept, ps.size, 0.95) > 0.01


@pytest.mark.slow
def test_power_tau_30_percent_apart_told_apart_in_80_percent():
    ps = _trials(_n_trials(50), 1.3, seed0=7)
    power = float(np.mean(ps < 0.05))
    print(f"power at tau ratio 1.3: {power:.2f} over {ps.size} trials")
    assert power >= 0.8


def test_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    out = capsys.readouterr().out
    for opt in ("--group", "--cases", "--bootstrap", "--json", "--plot", "--onset"):
        assert opt in out
