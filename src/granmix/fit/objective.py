r"""The objective of a fit: weighted residuals of one candidate as a function of its parameters.

A candidate (a rate law (ν, λ) of the moment model, or an exponential baseline) is a
:class:`Candidate`: the names of its free parameters, the values held fixed, and a function
that predicts each measured quantity's z at effective times. The parameter vector is
:math:`x = \ln p`, except for the onset :math:`t_0` (:data:`LINEAR`), fitted as itself.

The onset (``--onset``): the model starts at :math:`t_0`, :math:`t = t_0 + \tau\theta`
(Eq. 22 shifted), and z keeps its initial value before it: the effective time is
:math:`\max(t - t_0, 0)`.

Residuals are those of :meth:`granmix.fit.data.MeasuredSeries.residuals` (linear or log
objective) times a per-quantity weight :math:`1/s_q` where the noise level is estimated.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import GranmixError
from .data import MeasuredSeries

#: Parameters fitted as themselves (not as their logarithm).
LINEAR = frozenset({"t0"})
#: Residual returned for parameters at which the solver fails (a rejected step).
FAIL_RESIDUAL = 1e4


@dataclass
class Candidate:
    """What a fit needs of a candidate model.

    Attributes
    ----------
    label : str
        Its name in the ranking (``"1:0"``, ``"exp"``, ``"exp+onset"``).
    free : list of str
        Fitted parameters, in vector order.
    fixed : dict
        Inputs held fixed (passed to ``predict`` with the fitted ones).
    predict : callable
        ``predict(values, t_eff) -> granmix.fit.cases.Prediction`` at sorted effective
        times ``t_eff`` (the onset already subtracted).
    time_scale : str or None
        The parameter that scales time (τ: z depends on t/τ only), whose Jacobian column
        comes from one shifted solve.
    """

    label: str
    free: list[str]
    fixed: dict
    predict: Callable
    time_scale: str | None = None
    extra: dict = field(default_factory=dict)
    #: ``predict_many(values_list, t_eff_list) -> list of Prediction``: many parameter sets
    #: in one call (the compiled batch integrator of the moment ODEs), for the Jacobian.
    predict_many: Callable | None = None

    def values(self, x) -> dict[str, float]:
        v = dict(self.fixed)
        for name, xi in zip(self.free, x, strict=True):
            v[name] = float(xi) if name in LINEAR else float(math.exp(xi))
        return v

    def to_x(self, values: dict) -> np.ndarray:
        return np.array([values[n] if n in LINEAR else math.log(values[n]) for n in self.free])


def effective_time(t: np.ndarray, values: dict) -> np.ndarray:
    """max(t − t0, 0): the time since the onset (t itself without one)."""
    t0 = values.get("t0", 0.0)
    return np.maximum(t - t0, 0.0) if t0 else t


class Objective:
    """Residuals of one candidate as a function of x, with a cached τ-shifted solve.

    Each evaluation also solves at :math:`t_\\mathrm{eff}e^{h}` (ln τ decreased by h) on the
    same call, so the τ column of a forward-difference Jacobian costs no extra solve.
    """

    def __init__(self, series: MeasuredSeries, candidate: Candidate, h: float):
        self.series, self.candidate, self.h = series, candidate, h
        self.free = list(candidate.free)
        self.n = series.n_points
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray | None]] = {}
        self.nfev = 0
        self.held = 0
        self.stopped_at = None
        self.weights = np.ones(len(series.channels))
        self._row_weights = np.ones(self.n)
        t_span = float(series.t.max()) or 1.0
        self._steps = np.array([h * t_span if n in LINEAR else h for n in self.free])

    @property
    def row_weights(self) -> np.ndarray:
        return self._row_weights

    def set_weights(self, weights) -> None:
        """Per-quantity weights 1/s_q of the residuals (their estimated noise levels)."""
        self.weights = np.asarray(weights, dtype=float)
        self._row_weights = np.repeat(self.weights, len(self.series.t))
        self._cache.clear()

    def values(self, x) -> dict[str, float]:
        return self.candidate.values(x)

    def predict(self, x, times, *, record: list | None = None) -> dict[str, np.ndarray] | None:
        """Model z at ``times`` (sorted), or None where the solver fails.

        While fitting, a solver warning counts as a failure (the step is rejected); with
        ``record`` (the final evaluation) warnings are collected there instead.
        """
        values = self.values(x)
        return self.predict_values(values, effective_time(np.asarray(times), values), record)

    def predict_values(self, values: dict, t_eff, record: list | None = None):
        """Model z at effective times ``t_eff`` (sorted), or None where the solver fails."""
        try:
            with warnings.catch_warnings(record=record is not None) as caught:
                warnings.simplefilter("error" if record is None else "always")
                pred = self.candidate.predict(values, t_eff)
        except (GranmixError, RuntimeError, FloatingPointError, ZeroDivisionError,
                OverflowError, ValueError, Warning):
            return None
        if record is not None:
            record.extend(str(w.message).splitlines()[0] for w in caught)
        self.nfev += 1
        self.held, self.stopped_at = pred.held, pred.stopped_at
        return pred.z

    def _residuals_of(self, z) -> np.ndarray:
        if z is None:
            return np.full(self.n, FAIL_RESIDUAL)
        r = self.series.residuals(z) * self._row_weights
        return r if np.all(np.isfinite(r)) else np.full(self.n, FAIL_RESIDUAL)

    def _pair(self, x):
        key = np.asarray(x, dtype=float).tobytes()
        if key in self._cache:
            return self._cache[key]
        if self.candidate.time_scale is None:
            out = (self._residuals_of(self.predict(x, self.series.t)), None)
        else:
            out = self._shifted_pair(x)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = out
        return out

    def _shifted_pair(self, x):
        """Residuals at x and at ln τ − h, from one solve on both effective time grids."""
        values = self.values(x)
        te = effective_time(self.series.t, values)
        m = te.size
        both = np.concatenate([te, te * math.exp(self.h)])
        order = np.argsort(both, kind="stable")
        z = self.predict_values(values, both[order])
        if z is None:
            fail = np.full(self.n, FAIL_RESIDUAL)
            return fail, fail
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        zz = {q: v[inv] for q, v in z.items()}
        return (self._residuals_of({q: v[:m] for q, v in zz.items()}),
                self._residuals_of({q: v[m:] for q, v in zz.items()}))

    def __call__(self, x) -> np.ndarray:
        return self._pair(x)[0]

    def _prefetch(self, xs) -> None:
        """Residuals at every uncached x of ``xs`` from one ``predict_many`` call."""
        many = self.candidate.predict_many
        xs = [x for x in xs if np.asarray(x, dtype=float).tobytes() not in self._cache]
        if many is None or len(xs) < 2:
            return
        values = [self.values(x) for x in xs]
        t_eff = [effective_time(self.series.t, v) for v in values]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                preds = many(values, t_eff)
        except (GranmixError, RuntimeError, FloatingPointError, ZeroDivisionError,
                OverflowError, ValueError, Warning):
            return  # one of them fails: each is evaluated on its own
        if len(self._cache) > 64:
            self._cache.clear()
        for x, pred in zip(xs, preds, strict=True):
            self.nfev += 1
            self._cache[np.asarray(x, dtype=float).tobytes()] = (
                self._residuals_of(pred.z), None)

    def jacobian(self, x, central: bool = False) -> np.ndarray:
        """d residuals / d x by forward (or central) differences; τ from the cached shift."""
        x = np.asarray(x, dtype=float)
        base, shifted = self._pair(x)
        J = np.empty((self.n, x.size))
        trials = []
        for j, name in enumerate(self.free):
            if name == self.candidate.time_scale and shifted is not None and not central:
                continue
            for sign in ((1.0, -1.0) if central else (1.0,)):
                xp = x.copy()
                xp[j] += sign * self._steps[j]
                trials.append(xp)
        self._prefetch(trials)
        for j, name in enumerate(self.free):
            h = self._steps[j]
            if name == self.candidate.time_scale and shifted is not None and not central:
                J[:, j] = (base - shifted) / h  # shifted = residuals at ln τ - h
                continue
            xp = x.copy()
            xp[j] += h
            if central:
                xm = x.copy()
                xm[j] -= h
                J[:, j] = (self._pair(xp)[0] - self._pair(xm)[0]) / (2 * h)
            else:
                J[:, j] = (self._pair(xp)[0] - base) / h
        return J
