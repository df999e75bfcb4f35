"""Replicate series fitted jointly (granmix fit A1.csv A2.csv ...): shared rates, an onset
per series, and the noise from the scatter between replicates."""

import json

import numpy as np
import pytest

from granmix.cli import main
from granmix.errors import ParameterError
from granmix.fit.replicates import fit_replicates, replicate_noise
from granmix.fit.synthetic import synthetic_series

ONSETS = (0.5, 0.8, 1.1)


def replicates(n=3, sigma=0.03, seed=0, t=None):
    t = np.linspace(0.0, 20.0, 40) if t is None else t
    out = []
    for k in range(n):
        s = synthetic_series(0.0, 0.0, tau=0.5, alpha=10.0, beta_eff=0.05, c00=1 / 400, t=t,
                             quantities=("S", "scale"), sigma={"S": sigma, "scale": 0.004},
                             seed=seed + k, t0=ONSETS[k])
        s.source = f"A{k + 1}.csv"
        out.append(s)
    return out


def write(path, s):
    S, scale = s.channels
    rows = ["t,S,scale,sigma_S,sigma_scale"] + [
        ",".join(f"{v:.9g}" for v in row) for row in
        zip(s.t, S.measured, scale.measured, S.sigma, scale.sigma, strict=True)]
    path.write_text("\n".join(rows) + "\n")


def test_joint_fit_shares_the_rates_and_recovers_each_onset():
    reps = replicates()
    r = fit_replicates(reps, "0:0", onset="fit", progress=False)
    joint = r.cases[0]
    assert joint.params["tau"].identified is not None
    for k, t0 in enumerate(ONSETS):
        est = joint.params[f"t0:A{k + 1}.csv"]
        lo, hi = est.ci95
        assert lo <= t0 <= hi and abs(est.value - t0) < 0.1
    # the joint χ² is the sum over series at the joint optimum: one likelihood
    assert joint.gof["dof"] == 3 * 2 * 40 - 6
    noise = r.noise["S"]
    assert noise["sigma_columns_rms"] == pytest.approx(0.03)
    assert 0.6 < noise["ratio"] < 1.4  # the scatter between runs is the added noise


def test_replicate_noise_measures_the_scatter_not_the_columns():
    t = np.linspace(0.0, 12.0, 200)
    reps = replicates(3, sigma=0.05, t=t)
    for s in reps:  # columns that understate the noise by 5x
        s.channels[0].sigma = s.channels[0].sigma / 5
    n = replicate_noise(reps, {f"A{k + 1}.csv": t0 for k, t0 in enumerate(ONSETS)})["S"]
    assert n["replicate_sd"] == pytest.approx(0.05, rel=0.15)
    assert n["ratio"] == pytest.approx(5.0, rel=0.15)


def test_cli_replicates_json_and_bad_input(tmp_path, capsys):
    paths = []
    for k, s in enumerate(replicates(2)):
        p = tmp_path / f"A{k + 1}.csv"
        write(p, s)
        paths.append(str(p))
    out = tmp_path / "r.json"
    assert main(["fit", *paths, "--quantity", "S,scale", "--cases", "0:0", "--onset", "fit",
                 "--lump-size", "400",
                 "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert set(d["replicates"]["onsets"]) == {"A1.csv", "A2.csv"}
    assert d["replicates"]["noise"]["S"]["replicate_sd"] > 0
    assert d["cases"][0]["model"] == "moments"
    capsys.readouterr()
    bad = tmp_path / "B.csv"
    bad.write_text("t,S\n0,0\n1,0.5\n")
    assert main(["fit", paths[0], str(bad), "--quantity", "S,scale"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["fit", *paths, "--plot", str(tmp_path / "f.png")]) == 2
    with pytest.raises(ParameterError, match="two or more"):
        fit_replicates(replicates(1), "0:0")
