"""The small traps a new user met (issue 15), one test each, and CF attributes in every
netCDF file granmix writes, read back with xarray."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import granmix
from granmix.cli import main


def run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, text):
    assert code == 2, err
    assert text in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


# --- the output's format follows its name, never CSV in a .nc file nor netCDF in a .csv -----

def test_distribution_to_csv_writes_csv(tmp_path, capsys):
    out = tmp_path / "d.csv"
    code, _, err = run(["distribution", "--c00", "0.05", "--theta", "0,1", "--exact-max", "8",
                        "--max-size", "80", "-o", str(out)], capsys)
    assert code == 0, err
    rows = out.read_text().splitlines()
    assert rows[0] == "theta,size,width,C" and "(CSV)" in err
    assert not out.read_bytes().startswith(b"CDF")


def test_solve_to_nc_writes_netcdf_with_cf_attributes(tmp_path, capsys):
    xr = pytest.importorskip("xarray")
    out = tmp_path / "s.nc"
    code, stdout, err = run(["solve", "--theta", "0,1,10", "-o", str(out)], capsys)
    assert code == 0 and stdout == "", err
    assert out.read_bytes().startswith(b"CDF")
    with xr.open_dataset(out, engine="scipy") as ds:
        _assert_cf(ds)
        ref = granmix.solve(granmix.MixingModel(), [0, 1, 10])
        np.testing.assert_array_equal(ds["C1"].values, ref.C1)  # float64, not text
        assert ds.attrs["method"] == "analytic" and ds.attrs["Conventions"].startswith("CF-")
    one_line_error(*run(["solve", "--theta", "0,1", "--format", "netcdf"], capsys)[::2],
                   "give -o FILE.nc")


# --- python -m granmix.studies.discrete_vs_moments ------------------------------------------

def test_study_help_prints_help_and_runs_nothing(tmp_path):
    p = subprocess.run([sys.executable, "-m", "granmix.studies.discrete_vs_moments", "--help"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.startswith("usage:"), p.stderr
    assert "--case" in p.stdout and "progress bar" in p.stdout
    assert list(tmp_path.iterdir()) == []  # no figure named --help, nothing written


def test_study_shows_a_progress_bar(capsys, monkeypatch):
    """On a terminal the study draws a tqdm bar on stderr, advanced case by case."""
    from granmix.studies import discrete_vs_moments as study

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    code = study.main(["--case", "0,1", "--cavg0", "10", "--theta-max", "5", "--points", "8"])
    assert code == 0
    bar = term.getvalue()
    assert "discrete vs moments" in bar and "1/1" in bar, bar
    assert capsys.readouterr().out.startswith("| ν | λ |")


# --- "did you mean" ----------------------------------------------------------------------

@pytest.mark.parametrize("args,hint", [
    (["solve", "--alpah", "3"], "did you mean --alpha?"),
    (["distribution", "--theta-maxx", "3"], "did you mean --theta-max?"),
    (["fit", "x.csv", "--lump-sise", "82"], "did you mean --lump-size?"),
])
def test_unknown_flag_gets_did_you_mean(capsys, args, hint):
    one_line_error(*run(args, capsys)[::2], hint)


# --- an initial size below one particle (two for discrete and kmc) ------------------------

def test_c00_1000_is_refused_with_the_reason(capsys):
    code, _, err = run(["solve", "--c00", "1000", "--theta", "0,1"], capsys)
    one_line_error(code, err, "below one particle")
    assert "0.001" in err  # a thousandth of a particle per cluster


@pytest.mark.parametrize("cmd", [["solve", "--method", "discrete"], ["solve", "--method", "kmc"],
                                 ["distribution", "-o", "x.nc"]])
def test_single_particle_clusters_are_refused_for_whole_particle_methods(capsys, tmp_path, cmd,
                                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run([*cmd, "--c00", "1", "--theta", "0,1"], capsys)
    one_line_error(code, err, ">= 2 particles")
    assert "a single particle is a free particle" in err
    assert list(tmp_path.iterdir()) == []


# --- the default --log grid starts before the first dynamics -------------------------------

def test_distribution_log_grid_starts_before_breakage_acts(tmp_path, capsys):
    """ν = 1: breakage acts from θ ≈ 1/((N−1)β C^avg_0) on (2e-2 for C^avg_0 = 1e3), before
    θ_max × 1e-4 for a long θ_max (at θ_max = 1e4 and C^avg_0 = 1e4 the first positive θ
    was 1, where the lump had already broken up to a few hundred particles)."""
    xr = pytest.importorskip("xarray")
    out = tmp_path / "d.nc"
    code, _, err = run(["distribution", "--nu", "1", "--lam", "0", "--c00", "1e-3",
                        "--theta-max", "100", "--log", "--points", "3", "--exact-max", "8", "--sections-per-doubling",
                        "4", "-o", str(out)], capsys)
    assert code == 0, err
    with xr.open_dataset(out, engine="scipy") as ds:
        theta = ds["theta"].values
        assert theta[0] == 0 and theta[1] == pytest.approx(0.01 / (0.05 * 1e3))
        assert ds["Cavg_norm"].values[1] > 0.98  # the lump is still whole at the first row


def test_physical_log_grid_starts_before_the_first_dynamics():
    from granmix import physical

    m = physical.mixer(lump_size=1e4, bulk_volume=0.02, kappa_d=0.3, kappa_b=3e3, k_a=6e-6,
                       particle_diameter=2e-3, particle_density=2500, nu=1)
    t = physical.time_grid(3000.0, 10, log=True, model=m)
    res = physical.solve_dimensional(m, t=t)
    assert t[0] == 0 and t[1] < 1e-4 * 3000
    assert 0.98 < res.Cavg_norm[1] < 1.0  # the first positive time: the breakup has begun


# --- CF units and long names in every netCDF file -----------------------------------------

def _assert_cf(ds):
    for name, var in ds.variables.items():
        assert var.attrs.get("long_name"), name
        assert "units" in var.attrs or "flag_values" in var.attrs, name
    assert ds.attrs["Conventions"] == "CF-1.8"


def test_cf_attributes_in_every_netcdf_file(tmp_path, capsys, monkeypatch):
    xr = pytest.importorskip("xarray")
    from granmix import example_data

    monkeypatch.chdir(tmp_path)
    physical = ["--physical", "--particle-diameter", "2e-3", "--particle-density", "2500",
                "--lump-size", "1e4", "--bulk-volume", "0.02", "--kappa-d", "0.3",
                "--kappa-b", "0.015", "--k-a", "6e-6", "--t", "0,10,100"]
    dumps = sorted(str(p) for p in example_data.path("drum").glob("dump*.gz"))[:3]
    commands = {
        "solve.nc": ["solve", "--theta", "0,1,10", "-o", "solve.nc"],
        "physical.nc": ["solve", *physical, "-o", "physical.nc"],
        "kmc.nc": ["solve", "--method", "kmc", "--particles", "1e3", "--runs", "2", "--c00",
                   "0.01", "--theta", "0,1", "--seed", "1", "--workers", "1",
                   "--trajectories", "runs.nc", "-o", "kmc.nc"],
        "distribution.nc": ["distribution", "--c00", "0.05", "--theta", "0,1", "--exact-max",
                            "8", "--max-size", "80", "-o", "distribution.nc"],
        "map.nc": ["map", "--axis", "beta=0.01,0.1", "--axis", "alpha=1,10", "--theta-max",
                   "100", "--points", "20", "-o", "map.nc"],
        "sizes.nc": ["particles", *dumps, "--tracer-type", "2", "--dt", "2e-5", "-R", "2",
                     "-o", "series.csv", "--netcdf", "sizes.nc", "--no-progress"],
    }
    for name, args in commands.items():
        code, _, err = run(args, capsys)
        assert code == 0, (name, err)
    for name in [*commands, "runs.nc"]:
        with xr.open_dataset(name, engine="scipy") as ds:
            _assert_cf(ds)
            if name == "physical.nc":
                assert ds["t"].attrs["units"] == "s" and ds["c1"].attrs["units"] == "kg m-3"
            if name == "sizes.nc":
                assert ds["t"].attrs["units"] == "s"
            if name == "map.nc":
                assert "flag_meanings" in ds["mixing_status"].attrs
                assert "Eq. 22" in ds["alpha"].attrs["long_name"]


def test_physical_netcdf_recovers_csv_numbers(tmp_path, capsys):
    """The netCDF file holds the same numbers as the CSV (t in seconds first)."""
    xr = pytest.importorskip("xarray")
    args = ["solve", "--physical", "--particle-mass", "1e-5", "--lump-size", "100",
            "--bulk-volume", "0.01", "--kappa-d", "0.3", "--kappa-b", "0.015", "--k-a", "6e-6",
            "--t", "0,1,10"]
    code, out, _ = run(args, capsys)
    assert code == 0
    df = pd.read_csv(io.StringIO(out))
    assert run([*args, "-o", str(tmp_path / "p.nc")], capsys)[0] == 0
    with xr.open_dataset(tmp_path / "p.nc", engine="scipy") as ds:
        for col in df.columns:
            values = ds[col].values if col != "theta" else ds["theta"].values
            np.testing.assert_array_equal(values, df[col].to_numpy())
