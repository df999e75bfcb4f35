"""`granmix fit` ranks the cases it can fit and reports the ones it cannot."""

import json

import numpy as np
import pytest

import granmix.fit as gf
from granmix.errors import ParameterError
from granmix.fit.core import CaseFitError
from granmix.fit.synthetic import BASE_TIMES, BASE_TRUTH, synthetic_series


def test_a_failing_case_is_reported_and_the_others_ranked(monkeypatch, tmp_path):
    series = synthetic_series(0.0, 0.0, **BASE_TRUTH, t=BASE_TIMES, quantities=("S", "scale"))
    real = gf.fit_case

    def flaky(series, nu, lam, **kw):
        if (nu, lam) == (1.0, 1.0):
            raise CaseFitError("case 1:1: the solver failed at every scan point")
        return real(series, nu, lam, **kw)

    monkeypatch.setattr(gf, "fit_case", flaky)
    report = gf.fit(series, "0:0,1:1", c00=1e-4, progress=False)
    assert [(c.nu, c.lam) for c in report.cases] == [(0.0, 0.0)]
    assert report.failed == [{"nu": 1.0, "lam": 1.0,
                              "message": "case 1:1: the solver failed at every scan point"}]
    doc = json.loads(json.dumps(report.to_dict(arrays=False), default=float))
    assert doc["best"]["label"] == "0:0" and doc["failed"][0]["lam"] == 1.0
    assert "not fitted: case 1:1" in report.to_text()


def test_all_cases_failing_is_one_error(monkeypatch):
    series = synthetic_series(0.0, 0.0, **BASE_TRUTH, t=BASE_TIMES)

    def broken(series, nu, lam, **kw):
        raise CaseFitError(f"case {nu:g}:{lam:g}: no")

    monkeypatch.setattr(gf, "fit_case", broken)
    with pytest.raises(ParameterError, match="no case could be fitted: 0:0: .*; 0:1: "):
        gf.fit(series, "0:0,0:1", progress=False)
    with pytest.raises(ParameterError, match="^case 0:0: no$"):
        gf.fit(series, "0:0", progress=False)
    assert np.isfinite(series.t).all()
