"""Parameter maps: values against direct solves and closed forms, schedulers agree."""

import numpy as np
import pytest

import granmix
from granmix.cli import main
from granmix.errors import ParameterError
from granmix.sweep import parameter_map, parse_axis

BASE = granmix.MixingModel(nu=0, lam=1)


def test_parse_axis():
    name, v = parse_axis("beta=0.01:1:3:log")
    assert name == "beta" and np.allclose(v, [0.01, 0.1, 1.0])
    assert parse_axis("N=2,4")[0] == "daughters"
    for bad in ("beta", "beta=1:2", "beta=0:1:3:log", "gamma=1", "beta=x,y"):
        with pytest.raises(ParameterError):
            parse_axis(bad)


def test_mixing_time_lam1_is_eq29():
    # lam = 1: S = theta/(1+theta) (Eq. 29) whatever alpha and beta: S = 0.99 at theta = 99
    ds = parameter_map(BASE, {"alpha": [1.0, 100.0], "beta": [0.01, 0.2]}, points=400,
                       progress=False)
    np.testing.assert_allclose(ds["mixing_time"].values, 99.0, rtol=1e-12)
    # Table 1: C1 ~ theta^-1 for lam = 1, labelled as a power law
    np.testing.assert_allclose(ds["tail_exponent"].values, -1.0, rtol=2e-4)
    assert np.isnan(ds["tail_rate"].values).all()
    np.testing.assert_allclose(ds["intensity_end"].values, 1 / (1 + 1e4), rtol=1e-10)
    assert ds["mixing_time"].dims == ("alpha", "beta")


def test_point_matches_direct_solve_and_schedulers_agree():
    axes = {"beta": [0.02, 0.1], "daughters": [2, 5]}
    base = granmix.MixingModel(nu=1, lam=0)
    serial = parameter_map(base, axes, progress=False, chunk_size=1)
    pooled = parameter_map(base, axes, progress=False, scheduler="processes", workers=2)
    for name in serial.data_vars:
        np.testing.assert_array_equal(serial[name].values, pooled[name].values)
    theta = np.concatenate([[0], np.geomspace(1e-4, 1e4, 20001)])
    res = granmix.solve(base.with_(beta=0.1, daughters=5), theta)
    assert serial["horizon"].sel(beta=0.1, daughters=5) == pytest.approx(res.horizon, rel=1e-6)
    assert serial["clusters_max"].sel(beta=0.1, daughters=5) == pytest.approx(res.C0.max(),
                                                                              rel=1e-6)


def test_exponential_tail_reports_a_rate():
    # nu = lam = 0: C1 ~ exp[-theta (N-1) beta/alpha] (Table 1), a rate, no exponent
    ds = parameter_map(granmix.MixingModel(), {"alpha": [5.0, 10.0]}, progress=False)
    np.testing.assert_allclose(ds["tail_rate"].values, [0.01, 0.005], rtol=1e-6)
    assert np.isnan(ds["tail_exponent"].values).all()


def test_theta_min_option_and_default():
    base = granmix.MixingModel(nu=1)
    ds = parameter_map(base, {"beta": [0.05]}, progress=False)
    assert ds.attrs["theta_min"] == pytest.approx(1e-4)  # 0.05 / ((N-1) beta Cavg_0 = 500)
    ds = parameter_map(base, {"beta": [0.05]}, theta_min=1e-2, progress=False)
    assert ds.attrs["theta_min"] == 1e-2
    assert main(["map", "--axis", "beta=0.05", "--theta-min", "20", "--theta-max", "10",
                 "--scheduler", "serial"]) == 2


def test_dask_cluster_address():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        ds = parameter_map(BASE, {"beta": [0.05, 0.1, 0.2]}, scheduler=cluster.scheduler_address,
                           chunk_size=1, progress=False)
    ref = parameter_map(BASE, {"beta": [0.05, 0.1, 0.2]}, progress=False)
    np.testing.assert_array_equal(ds["horizon"].values, ref["horizon"].values)


def test_bad_inputs():
    with pytest.raises(ParameterError, match="daughters"):
        parameter_map(BASE, {"daughters": [1, 2]}, progress=False)
    with pytest.raises(ParameterError, match="integers"):
        parameter_map(BASE, {"daughters": [2.5]}, progress=False)
    with pytest.raises(ParameterError, match="scheduler"):
        parameter_map(BASE, {"beta": [0.1]}, scheduler="gpu", progress=False)
    with pytest.raises(ParameterError, match="target"):
        parameter_map(BASE, {"beta": [0.1]}, target_S=1.5, progress=False)
    with pytest.raises(ParameterError, match="Zarr"):
        parameter_map(BASE, {"beta": [0.1]}, output="m.nc", progress=False)


def test_cli_map_writes_netcdf_and_figure(tmp_path, capsys):
    import xarray as xr

    out, fig = tmp_path / "m.nc", tmp_path / "m.png"
    code = main(["map", "--axis", "beta=0.01:0.1:2:log", "--axis", "alpha=1,10", "--lam", "1",
                 "--scheduler", "serial", "-o", str(out), "--plot", str(fig)])
    assert code == 0
    ds = xr.open_dataset(out, engine="scipy")
    assert ds["mixing_time"].shape == (2, 2)
    assert fig.stat().st_size > 5000
    assert main(["map", "--axis", "beta=1", "--axis", "beta=2"]) == 2
    assert "one --axis" in capsys.readouterr().err


def test_progress_lines_count_chunks_and_points(monkeypatch):
    # off a terminal the map reports progress as lines: chunks, points, time so far and left
    from granmix import sweep

    monkeypatch.setattr(sweep, "PROGRESS_EVERY", 0.0)
    lines = []
    parameter_map(BASE, {"beta": [0.05, 0.1, 0.2]}, chunk_size=1, progress="lines",
                  report=lines.append)
    assert lines[0].startswith("1 of 3 chunks, 1 of 3 points (33 %) in ")
    assert "left" in lines[0] and lines[-1].startswith("3 of 3 chunks, 3 of 3 points (100 %)")
    lines.clear()
    parameter_map(BASE, {"beta": [0.05]}, progress=False, report=lines.append)
    assert lines == []
