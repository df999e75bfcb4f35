"""granmix solve reports the mixing time and the C0 maximum found as the map finds them."""

import json

import pytest

from granmix.cli import main


def solve_json(capsys, *args):
    assert main(["solve", *args, "--format", "json"]) == 0
    return json.loads(capsys.readouterr().out)["metadata"]


def test_solve_reports_the_true_c0_maximum(capsys):
    # issue 14: nu = 1, N = 16: the maximum is 0.2531 at theta = 0.842, between grid points
    meta = solve_json(capsys, "--nu", "1", "-N", "16", "--theta-max", "10", "--points", "11",
                      "--rtol", "1e-10")
    assert meta["clusters_max"] == pytest.approx(0.2531, rel=0.01)
    assert meta["theta_clusters_max"] == pytest.approx(0.842, rel=0.05)
    assert meta["mixing_time"] is None and meta["mixing_status"] == "not reached by theta_max"


def test_solve_reports_the_root_found_mixing_time(capsys):
    # issue 14: nu = lam = 0, beta = 50, N = 20, alpha = 0.01: S passes 0.99 at 0.0185, far
    # below the grid's first step (1); C1 = e^{-I} (Eq. 32), so S = 0.99 where I = ln 100
    meta = solve_json(capsys, "--beta", "50", "-N", "20", "--alpha", "0.01",
                      "--theta-max", "10", "--points", "11", "--no-second-moment")
    assert meta["mixing_time"] == pytest.approx(0.0185, rel=0.01)
    assert meta["mixing_target_S"] == 0.99
    t = meta["mixing_time"]
    assert main(["solve", "--beta", "50", "-N", "20", "--alpha", "0.01", "--theta",
                 f"0,{t!r}", "--no-second-moment"]) == 0
    header, *_, last = capsys.readouterr().out.strip().splitlines()
    assert float(last.split(",")[header.split(",").index("S")]) == pytest.approx(0.99, rel=1e-9)
    # a different target
    meta = solve_json(capsys, "--beta", "50", "-N", "20", "--alpha", "0.01",
                      "--theta-max", "10", "--points", "11", "--no-second-moment",
                      "--target-s", "0.5")
    assert meta["mixing_time"] < t
