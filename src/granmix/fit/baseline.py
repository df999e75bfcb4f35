r"""The practitioners' exponential mixing curves, ranked with the rate laws.

:math:`M(t) = 1 - (1 - M_0)e^{-kt}`: each quantity's z decays as :math:`z_0 e^{-kt}` with its
own :math:`z_0` and k (for S, :math:`z = 1 - M` and :math:`z_0 = 1 - M_0`). Its delayed
form waits an onset :math:`t_0` (one for all quantities):
:math:`z = z_0 e^{-k\max(t - t_0, 0)}`. Both are fitted like any candidate
(:func:`granmix.fit.core.fit_candidate`: the same objective, noise, goodness of fit and
intervals, a Wald interval that does not identify its parameter reported open by
:func:`granmix.fit.uncertainty.open_unidentified`), so that they stand in the same ranked
table.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from . import uncertainty as unc
from .cases import Prediction
from .core import CaseFit as BaselineFit
from .core import Estimate, assess, case_warnings, fit_candidate, split
from .data import MeasuredSeries
from .objective import LINEAR, Candidate
from .starts import ONSET_GRID

FORMULA = "M(t) = 1 - (1 - M0) exp(-k t); z = z0 exp(-k t) for scale and clusters"
FORMULA_ONSET = ("M(t) = 1 - (1 - M0) exp(-k max(t - t0, 0)); the same delay t0 for every "
                 "quantity")


def _names(q: str) -> tuple[str, str]:
    """Reported names of z0 and k of quantity q (M0 = 1 - z0 for S and intensity)."""
    if q in ("S", "intensity"):
        return "M0", "k"
    return f"{q}0", f"k_{q}"


def _candidate(series: MeasuredSeries, onset: bool) -> Candidate:
    qs = series.quantities
    free = [n for q in qs for n in (f"z0:{q}", f"k:{q}")] + (["t0"] if onset else [])

    def predict_exp(values, t_eff):
        return Prediction(z={q: values[f"z0:{q}"] * np.exp(-values[f"k:{q}"] * t_eff)
                             for q in qs})

    return Candidate(label="exp+onset" if onset else "exp", free=free, fixed={},
                     predict=predict_exp, time_scale=None)


def _start(series: MeasuredSeries, t0: float) -> dict:
    """z0 and k of each quantity from a straight line through ln z after t0."""
    t = series.t
    v = {"t0": t0}
    t_max = float(t.max()) or 1.0
    for c in series.channels:
        keep = (c.z > 0) & (t >= t0)
        if np.count_nonzero(keep) >= 2 and np.ptp(t[keep]) > 0:
            slope, icpt = np.polyfit(t[keep] - t0, np.log(c.z[keep]), 1)
        else:
            slope, icpt = -1.0 / t_max, 0.0
        v[f"z0:{c.quantity}"] = float(min(max(math.exp(icpt), 1e-6), 10.0))
        v[f"k:{c.quantity}"] = float(min(max(-slope, 1e-3 / t_max), 1e3 / t_max))
    return v


def _rename(text: str, names: dict) -> str:
    for key, name in names.items():
        text = text.replace(key, name)
    return text


def fit_baseline(series: MeasuredSeries, onset: bool = False) -> BaselineFit:
    """Fit the exponential curve (with ``onset``: its delayed form) to ``series``."""
    cand = _candidate(series, onset)
    k = len(cand.free)
    if series.n_points - series.n_censored <= k:
        raise ParameterError(f"{series.source}: {series.n_points} data points but {k} baseline "
                             "parameters; need more points than parameters")
    onsets = [f * float(series.t.max()) for f in ONSET_GRID] if onset else [0.0]
    starts = [cand.to_x(_start(series, t0)) for t0 in onsets]
    fitted = fit_candidate(series, cand, starts, h=1e-7, k_eff=k, max_nfev=200)
    a = assess(series, fitted, k, central=True)
    unc.open_unidentified(a.params, cand.free, LINEAR)  # the candidates' rule: open, not raw
    params = {}
    for q in series.quantities:
        n0, nk = _names(q)
        z0 = a.params[f"z0:{q}"]
        if q in ("S", "intensity"):
            lo, hi = z0.ci95
            params[n0] = Estimate(1.0 - z0.value, z0.stderr,
                                  [None if hi is None else 1.0 - hi,
                                   None if lo is None else 1.0 - lo], z0.identified)
        else:
            params[n0] = z0
        params[nk] = a.params[f"k:{q}"]
    if onset:
        params["t0"] = a.params["t0"]
    names = {f"z0:{q}": _names(q)[0] for q in series.quantities}
    names.update({f"k:{q}": _names(q)[1] for q in series.quantities})
    warnings = [_rename(w, names) for w in case_warnings(fitted, a, [], None,
                                                         series.quantities, None)]
    return BaselineFit(nu=None, lam=None, method="exponential", params=params, fixed={},
                       not_identifiable=[], criteria=a.criteria, correlation=a.corr,
                       z=fitted.z, residuals=split(series, fitted.r), gof=a.gof,
                       warnings=warnings, success=bool(fitted.result.success),
                       message=str(fitted.result.message), nfev=fitted.obj.nfev,
                       starts=fitted.starts, model_kind="exponential", name=cand.label,
                       predictor=lambda values, te, _c=cand, _a=a: _c.predict(
                           {n: e.value for n, e in _a.params.items()}, te))
