"""Reading and validating measured series for ``granmix fit``; censoring; case parsing."""

import math

import numpy as np
import pytest

from granmix.errors import GranmixError, InputFileError, ParameterError
from granmix.fit import fit_case, parse_cases, read_series, series_from_arrays
from granmix.fit.data import Channel, parse_quantities


def write(tmp_path, text, name="d.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_columns_in_any_order_ignores_extras_and_comments(tmp_path):
    p = write(tmp_path, "# from a DEM run\nscale,t,S,note,clusters\n"
                        "0.5,2,0.4,a,0.001\n1.0,0,0.0,b,0.001\n0.2,5,0.7,c,0.002\n")
    s = read_series(p, "S,scale", time_column="t")
    assert s.t.tolist() == [0.0, 2.0, 5.0]  # sorted by time
    assert s.quantities == ["S", "scale"]
    S, scale = s.channels
    assert S.measured.tolist() == [0.0, 0.4, 0.7]
    np.testing.assert_allclose(S.z, [1.0, 0.6, 0.3])  # z = 1 - S, the fitted variable
    assert scale.z.tolist() == [1.0, 0.5, 0.2]
    alias = read_series(p, "S=clusters")
    assert alias.channels[0].column == "clusters"


def test_particles_style_columns_work_directly(tmp_path):
    # granmix particles writes t, S, intensity, scale, clusters and more
    p = write(tmp_path, "t,S,intensity,scale,clusters,lacey\n0,0,1,1,1e-3,0\n1,0.5,0.5,0.3,"
                        "2e-3,0.4\n2,0.8,0.2,0.1,3e-3,0.7\n")
    s = read_series(p, "S,scale")
    assert s.quantities == ["S", "scale"]
    np.testing.assert_allclose(s.channels[0].z, read_series(p, "intensity").channels[0].z)


@pytest.mark.parametrize("text, match", [
    ("t,S\n0,0\n1,nan\n", "NaN"),
    ("t,S\n0,0\n1,\n", "not a number"),
    ("t,S\n-1,0\n1,0.5\n", "negative"),
    ("t,S\n0,0\n1,1.3\n", "far outside"),
    ("t,S\n0,0\n1,-0.25\n", "far outside"),
    ("t,X\n0,0\n1,0.5\n", "no column 'S'"),
    ("t,S\n0,0\n1,0.5,7\n", "fields"),
    ("", "empty"),
])
def test_bad_files_are_refused_with_one_line(tmp_path, text, match):
    p = write(tmp_path, text)
    with pytest.raises(InputFileError, match=match) as exc:
        read_series(p, "S")
    assert "\n" not in str(exc.value)
    assert str(p) in str(exc.value)


def test_bad_sigma_and_quantity_options(tmp_path):
    p = write(tmp_path, "t,S,dS,scale\n0,0,0.01,1\n1,0.5,0,0.5\n")
    with pytest.raises(InputFileError, match="sigma column 'dS'"):
        read_series(p, "S", sigma_columns="dS")
    with pytest.raises(ParameterError, match="one column name per quantity"):
        read_series(p, "S,scale", sigma_columns="dS")
    with pytest.raises(ParameterError, match="invalid quantity"):
        parse_quantities("S,mixedness")
    with pytest.raises(ParameterError, match="same measurement"):
        parse_quantities("S,intensity")
    with pytest.raises(InputFileError, match="cannot read"):
        read_series(tmp_path / "missing.csv", "S")
    with pytest.raises(InputFileError, match="below -0.2"):
        series_from_arrays([0, 1], {"scale": [1.0, -0.3]})
    with pytest.raises(InputFileError, match="negative"):
        series_from_arrays([0, 1], {"clusters": [1e-3, -1e-4]})
    # a scale just below 0 (random-baseline corrected) is noise around 0: censored
    ok = series_from_arrays([0, 1, 2], {"scale": [1.0, 0.3, -0.01]})
    assert ok.channels[0].censored.tolist() == [False, False, True]


def test_fewer_points_than_parameters_is_refused():
    s = series_from_arrays([0.0, 1.0, 2.0], {"S": [0.0, 0.3, 0.5]})
    with pytest.raises(ParameterError, match="3 data points but 3 parameters"):
        fit_case(s, 0.0, 0.0, c00=1e-4)
    assert issubclass(ParameterError, GranmixError)


def test_censoring_without_sigma_is_one_sided_at_the_smallest_positive_value():
    S = np.array([0.0, 0.9, 0.99, 1.003, 1.0])  # the last two: noise around full mixing
    s = series_from_arrays(np.arange(5.0), {"S": S}, objective="log")
    ch = s.channels[0]
    assert ch.censored.tolist() == [False, False, False, True, True]
    np.testing.assert_allclose(ch.limit[3:], 0.01)  # smallest resolved 1 - S
    # a model below the limit costs nothing; above it, the log excess
    below = ch.residuals(np.array([1.0, 0.1, 0.01, 0.001, 0.005]), "log")
    assert below[3] == 0.0 and below[4] == 0.0
    above = ch.residuals(np.array([1.0, 0.1, 0.01, 0.1, 0.01]), "log")
    assert above[3] == pytest.approx(math.log(10.0))
    assert above[4] == 0.0


def test_censoring_with_sigma_below_two_sigma():
    z = np.array([0.5, 0.05, 0.015, -0.01])
    sigma = np.full(4, 0.01)
    ch = Channel("intensity", "I", z, z, sigma)
    assert ch.censored.tolist() == [False, False, True, True]
    np.testing.assert_allclose(ch.limit, [0.5, 0.05, 0.035, 0.02])
    # resolved points: log-space sigma by the delta method
    np.testing.assert_allclose(ch.log_sigma[:2], [0.02, 0.2])


def test_parse_cases():
    assert parse_cases("0:0,0:1, 1:0 ,1:1") == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert parse_cases("0.5:0.667") == [(0.5, 0.667)]
    for bad, match in [("0", "nu:lam pairs"), ("a:b", "not a pair"), ("-1:0", ">= 0"),
                       ("0:0,0:0", "twice"), ("", "at least one")]:
        with pytest.raises(ParameterError, match=match):
            parse_cases(bad)


def test_linear_objective_keeps_S_above_one_as_an_ordinary_observation():
    S = np.array([0.0, 0.9, 0.99, 1.003, 1.0])
    s = series_from_arrays(np.arange(5.0), {"S": S}, {"S": np.full(5, 0.01)})
    assert s.n_censored == 0
    r = s.residuals({"S": np.zeros(5)})            # model z = 1 - S = 0: fully mixed
    np.testing.assert_allclose(r, -(1.0 - S) / 0.01)
    # within 5 sigma of the accepted range: noise, not refused; beyond it: refused
    series_from_arrays([0.0, 1.0], {"S": [0.0, 1.24]}, {"S": [0.01, 0.01]})
    with pytest.raises(GranmixError, match="widened by 5 sigma"):
        series_from_arrays([0.0, 1.0], {"S": [0.0, 1.26]}, {"S": [0.01, 0.01]})
