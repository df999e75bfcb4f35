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
