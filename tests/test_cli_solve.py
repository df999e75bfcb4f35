"""`granmix solve`: output format, warnings, and one-line errors with exit status 2."""

import io
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import granmix
from granmix.cli import main


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_csv_output_matches_library_at_full_precision(capsys):
    code, out, err = run(["solve", "--nu", "0", "--lam", "1", "--theta", "0,1,10,100"], capsys)
    assert code == 0
    df = pd.read_csv(io.StringIO(out))
    assert list(df.columns)[:6] == ["theta", "C0", "C1", "S", "Cavg", "Cavg_norm"]
    assert "C2" in df.columns
    ref = granmix.solve(granmix.MixingModel(nu=0, lam=1), [0, 1, 10, 100])
    np.testing.assert_array_equal(df["C1"].to_numpy(), ref.C1)  # %.17g round-trips exactly
    np.testing.assert_allclose(df["C1"], 1 / (1 + df["theta"]), rtol=1e-14)  # Eq. 28


def test_log_grid_has_theta_zero_row(capsys):
    code, out, _ = run(["solve", "--theta-max", "1000", "--points", "5", "--log"], capsys)
    df = pd.read_csv(io.StringIO(out))
    assert code == 0 and len(df) == 6
    assert df["theta"].iloc[0] == 0 and df["theta"].iloc[1] == pytest.approx(0.1)  # 1e-4 θ_max
    assert df["theta"].iloc[-1] == pytest.approx(1000)


@pytest.mark.parametrize("nu", ["0", "1"])
def test_log_grid_starts_before_the_first_dynamics(capsys, nu):
    """The default --log grid starts before C0 has moved by 1 %: its first rows show the
    start of the dynamics (for nu = 1 breakage acts from theta ~ 1/((N-1) beta C^avg_0))."""
    code, out, _ = run(["solve", "--nu", nu, "--theta-max", "1e4", "--points", "60", "--log"],
                       capsys)
    df = pd.read_csv(io.StringIO(out))
    assert code == 0
    c0 = df["C0"].to_numpy()
    assert abs(c0[1] / c0[0] - 1) < 0.011  # the first positive theta: moved by about 1 %
    assert np.max(np.abs(c0 / c0[0] - 1)) > 1  # and the grid reaches the change


def test_horizon_warning_keeps_all_rows(capsys):
    code, out, err = run(["solve", "--theta-max", "2000", "--points", "11"], capsys)
    assert code == 0
    assert len(pd.read_csv(io.StringIO(out))) == 11
    assert "validity horizon at theta = 1137.9" in err


def test_nu1_has_no_c2_and_json_output(capsys, tmp_path):
    target = tmp_path / "out.json"
    code, out, err = run(["solve", "--nu", "1", "--theta", "0,5", "--format", "json",
                          "-o", str(target)], capsys)
    assert code == 0 and out == ""
    doc = json.loads(target.read_text())
    assert "C2" not in doc["columns"]
    assert doc["metadata"]["method"] == "moments"
    assert doc["columns"]["theta"] == [0.0, 5.0]


def test_dispersal_warning(capsys):
    code, out, err = run(["solve", "--c10", "0.5", "--theta", "0,100,1000"], capsys)
    df = pd.read_csv(io.StringIO(out))
    assert code == 0 and "dispersed at theta" in err
    assert df["C1"].iloc[-1] == 0 and df["S"].iloc[-1] == 0.5


@pytest.mark.parametrize("argv,needle", [
    (["--daughters", "1", "--theta", "1"], "daughters"),
    (["--beta", "-1", "--theta", "1"], "beta"),
    (["--alpha", "nan", "--theta", "1"], "alpha"),
    (["--q", "0", "--theta", "1"], "q must be > 0"),
    (["--c00", "0", "--theta", "1"], "c00"),
    (["--theta", "a,b"], "--theta"),
    (["--theta", "3,1"], "sorted"),
    (["--theta=-1,1"], ">= 0"),
    ([], "--theta"),
    (["--theta-max", "0"], "theta-max"),
    (["--theta-max", "10", "--log", "--theta-min", "20"], "theta-min"),
    (["--nu", "0.5", "--method", "moments", "--theta", "1"], "nu"),
    (["--lam", "0.5", "--method", "analytic", "--theta", "1"], "lam"),
    (["--kernel", "triangle", "--theta", "1"], "kernel"),
    (["--daughters", "two", "--theta", "1"], "daughters"),
    (["--method", "analytic", "--rtol", "1", "--theta", "1,2"], "rtol"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, capsys):
    try:
        code = main(["solve", *argv])
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err


def test_real_entry_point_help_and_error():
    help_text = subprocess.run([sys.executable, "-m", "granmix", "solve", "--help"],
                               capture_output=True, text=True, check=True).stdout
    for option in ("--nu", "--lam", "--alpha", "--beta", "--daughters", "--kernel", "--q",
                   "--c00", "--c10", "--theta", "--theta-max", "--points", "--log",
                   "--theta-min", "--method", "--format", "--output"):
        assert option in help_text
    top = subprocess.run([sys.executable, "-m", "granmix", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "solve" in top
    bad = subprocess.run([sys.executable, "-m", "granmix", "solve", "--daughters", "1",
                          "--theta", "1"], capture_output=True, text=True)
    assert bad.returncode == 2
    assert bad.stderr.strip() == ("granmix solve: error: daughters (N) must be an integer "
                                  ">= 2, got 1")


def test_failed_run_leaves_no_output_file(tmp_path, capsys):
    target = tmp_path / "never.csv"
    code, _, _ = run(["solve", "--beta", "-1", "--theta", "1", "-o", str(target)], capsys)
    assert code == 2 and not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_kmc_extinction_is_reported(capsys):
    code, out, err = run(["solve", "--method", "kmc", "--particles", "1e5", "--runs", "2",
                          "--seed", "1", "--workers", "1", "--theta", "0,100,20000"], capsys)
    df = pd.read_csv(io.StringIO(out))
    assert code == 0 and "2 of 2 run(s) lost their last cluster" in err
    assert df["C0"].iloc[-1] == 0 and df["C1_hi"].iloc[-1] == 0
