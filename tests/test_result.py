"""The one result type: export to pandas/xarray/JSON, plotting, and its safety checks."""

import json

import numpy as np
import pytest

import granmix
from granmix import io
from granmix.model import MixingModel
from granmix.result import MixingResult


@pytest.fixture(scope="module")
def result():
    return granmix.solve(MixingModel(nu=0, lam=0), np.concatenate([[0], np.geomspace(1, 3e3, 30)]))


def test_dataframe_and_xarray(result):
    df = result.to_dataframe()
    assert list(df.columns) == ["theta", "C0", "C1", "S", "Cavg", "Cavg_norm", "C2",
                                "polydispersity"]
    np.testing.assert_allclose(df["S"] + df["C1"], 1.0, rtol=1e-15)  # Eq. 26
    ds = result.to_xarray()
    assert ds["C1"].dims == ("theta",)
    assert ds.attrs["method"] == "analytic" and ds.attrs["model_alpha"] == 10.0


def test_metadata_is_json_safe(result):
    doc = json.loads(io.to_json({"metadata": result.metadata(json_safe=True),
                                 "columns": result.columns()}))
    assert doc["metadata"]["horizon"] == pytest.approx(1137.9, abs=0.1)


def test_plot_marks_the_horizon(result, tmp_path):
    axes = result.plot(label="base").axes
    assert len(axes) == 3
    # one curve and one horizon marker per panel
    assert all(len(ax.lines) == 2 for ax in axes)
    axes[0].figure.savefig(tmp_path / "r.png")
    assert (tmp_path / "r.png").stat().st_size > 1000


def test_refuses_nan_and_negative():
    m = MixingModel()
    with pytest.raises(ValueError, match="not finite"):
        MixingResult(theta=[0, 1], C0=[1, np.nan], C1=[1, 1], model=m, method="x")
    with pytest.raises(ValueError, match="negative"):
        MixingResult(theta=[0, 1], C0=[1, 1], C1=[1, -1e-3], model=m, method="x")


def test_status_is_an_enum_that_compares_as_its_string(result):
    from granmix.result import Status

    assert result.status is Status.SUCCESS
    assert result.status == "success" and f"{result.status}" == "success"
    assert result.success and not Status.FAILED.covered


def test_frozen_once_built(result):
    with pytest.raises(AttributeError):
        result.status = "failed"
    with pytest.raises(ValueError):
        result.C0[0] = 1.0
    with pytest.raises(TypeError):
        result.counters["x"] = 1
    changed = result.replace(message="changed")
    assert changed.message == "changed" and result.message != "changed"
    assert changed.horizon == result.horizon


def test_validity_horizon_and_its_first_name(result):
    assert result.validity_horizon == result.horizon == pytest.approx(1137.9, abs=0.1)
    assert result.stopped_at is None and result.stop_reason is None
    m = MixingModel()
    r = MixingResult(theta=[0, 1], C0=[1, 1], C1=[1, 1], model=m, method="x", horizon=None)
    assert r.validity_horizon is None


def test_metadata_is_typed_not_strings(result):
    meta = result.metadata(json_safe=True)
    assert meta["stopped_at"] is None and meta["model_breakage"] is True
    doc = json.loads(io.to_json(meta))
    assert doc["dispersal_time"] is None and doc["setting_second_moment"] is True


def test_units_and_long_names(result, tmp_path):
    ds = result.to_xarray()
    for name in ("theta", "C0", "C1", "S", "Cavg", "Cavg_norm", "C2", "polydispersity"):
        assert ds[name].attrs["units"] == "1" and ds[name].attrs["long_name"]
    assert "stopped_at" not in ds.attrs and ds.attrs["model_breakage"] == 1  # netCDF-storable
    ds.to_netcdf(tmp_path / "r.nc", engine="scipy")
    df = result.to_dataframe()
    assert df.attrs["units"]["Cavg"] == "1" and "segregation" in df.attrs["long_names"]["Cavg"]


def test_repr_and_html(result):
    text = repr(result)
    assert text.startswith("MixingResult(method=analytic, status=success") and "horizon" in text
    assert len(text) < 400
    html = result._repr_html_()
    assert "<table>" in html and "validity horizon" in html and html.count("<tr>") >= 8


def test_every_solver_status_is_a_member():
    from granmix.result import Status
    from granmix.solvers.discrete import solver as discrete

    for text in (discrete.TRUNCATED, discrete.STOPPED_LIMIT, discrete.STOPPED_UNDERFLOW):
        assert Status(text) == text and not Status(text).covered
