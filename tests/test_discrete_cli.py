"""``granmix distribution`` and ``granmix solve --method discrete``: files, figure, errors."""

from __future__ import annotations

import numpy as np
import pytest

from granmix.cli import main
from granmix.distribution import read_distribution, write_distribution
from granmix.errors import InputFileError
from granmix.model import MixingModel


def test_distribution_command_writes_netcdf_and_figure(tmp_path, capsys):
    nc, png = tmp_path / "d.nc", tmp_path / "d.png"
    rc = main(["distribution", "--nu", "1", "--lam", "0", "--c00", "0.01", "--theta-max", "50",
               "--points", "6", "--exact-max", "16", "--sections-per-doubling", "8", "--max-size", "400",
               "-o", str(nc), "--figure", str(png)])
    assert rc == 0
    ds = read_distribution(nc)
    dist = ds["distribution"]
    assert dist.dims == ("theta", "size")
    np.testing.assert_allclose(dist.sum("size").values, ds["C0"].values, rtol=1e-12)
    np.testing.assert_allclose((dist * dist["size"]).sum("size").values, ds["C1"].values,
                               rtol=1e-12)
    assert ds.attrs["method"] == "discrete" and ds.attrs["setting_mode"] == "sectional"
    assert png.stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.nc", "d.png"]  # no temp files


def test_distribution_command_refuses_fractional_clusters(tmp_path, capsys):
    out = tmp_path / "x.nc"
    rc = main(["distribution", "--c00", "0.3", "--theta-max", "1", "-o", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "not a whole number" in err and "Traceback" not in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_solve_method_discrete_options(capsys):
    rc = main(["solve", "--method", "discrete", "--c00", "0.02", "--theta", "0,1,10",
               "--mode", "full", "--max-size", "200", "--format", "csv"])
    assert rc == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("theta,C0,C1,S,Cavg")
    assert len(lines) == 4
    rc = main(["solve", "--method", "discrete", "--c00", "0.02", "--theta", "0,1",
               "--sections-per-doubling", "0"])
    assert rc == 2


def test_full_and_sectional_files_agree_within_the_error_estimate(tmp_path):
    """A sectional run (exact up to 8, sections above) against the full grid, both to 80."""
    m = MixingModel(nu=0, lam=1, c00=0.05)
    theta = [0.0, 1.0, 10.0]
    a = write_distribution(m, theta, output=tmp_path / "a.nc", mode="full", max_size=80)
    b = write_distribution(m, theta, output=tmp_path / "b.csv", exact_max=8, max_size=80,
                           sections_per_doubling=8)
    full = read_distribution(tmp_path / "a.nc")
    assert a.counters["classes"] == 79 and b.counters["classes"] < 40
    assert b.counters["exact_classes"] < 20
    for q in ("C0", "C1", "C2"):
        np.testing.assert_array_less(np.abs(getattr(b, q) - full[q].values),
                                     b.extra[f"{q}_err"] + 1e-12)
    assert 1e-4 < b.counters["error_estimate"] < 2e-2
    rows = (tmp_path / "b.csv").read_text().splitlines()
    assert rows[0] == "theta,size,width,C" and len(rows) == 1 + 3 * b.counters["classes"]


def test_read_distribution_rejects_other_files(tmp_path):
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf\n")
    with pytest.raises(InputFileError, match="bad.nc"):
        read_distribution(bad)
