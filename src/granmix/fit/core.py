r"""Least-squares fits of one candidate rate law, and of the exponential baseline.

For a candidate (ν, λ) the free parameters :math:`p` (τ, α, (N−1)β and optionally
:math:`C^{(0)}_0`) are fitted in log space, :math:`x = \ln p`, with bounds, by
:func:`scipy.optimize.least_squares` (trust-region reflective). The residuals are the
log-space residuals of :mod:`granmix.fit.data` (one-sided for censored points).

Starting points come from the data: for each point of a coarse (α, (N−1)β) grid the model
is solved once on a wide θ grid, and the data are compared with it for 61 values of τ by
interpolation in :math:`\ln\theta` (no further solves). Short local fits (a few
evaluations) start from the best few grid points, and the lowest of them is polished to
convergence.

Uncertainties come from the Jacobian :math:`J` at the optimum (central differences in x for
the closed forms, forward differences of step :math:`3\sqrt{\mathrm{rtol}}` for the ODE
solvers):
:math:`\mathrm{Cov}(x) = s^2 (J^TJ)^+`, with :math:`s^2` the residual variance
:math:`\mathrm{RSS}/(n - k)` when no sigma column is given and 1 otherwise, and
:math:`\mathrm{se}(p) = p\,\mathrm{se}(x)` (delta method). Directions that the data do not
determine (singular values below 1e-6 of the largest, and the exact invariances of
:data:`~granmix.fit.cases.DEGENERACIES`) get an infinite standard error (``null`` in JSON).

Without sigma each measured quantity q has its own unknown noise level :math:`s_q` (in log
space: a relative error): with several quantities the fit is repeated with residuals
weighted by :math:`1/s_q` estimated from the previous fit, until the weights settle
(feasible weighted least squares).

Information criteria, with :math:`n_q` residuals per quantity (n in all) and k effective
parameters (the fitted ones minus exact invariances): without sigma,
:math:`\mathrm{AIC} = \sum_q n_q\ln(\mathrm{RSS}_q/n_q) + 2(k+Q)` and
:math:`\mathrm{BIC} = \sum_q n_q\ln(\mathrm{RSS}_q/n_q) + (k+Q)\ln n` (the Q noise
variances count as parameters); with sigma, :math:`\chi^2 + 2k` and
:math:`\chi^2 + k\ln n`. Each :math:`\mathrm{RSS}_q` is floored at
:math:`n_q\,(10^{-15})^2` so that noise-free data give finite values.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .. import metrics
from ..errors import GranmixError, ParameterError
from ..model import MixingModel
from .cases import (
    case_label,
    exact_degeneracy,
    is_integer_case,
    method_for,
    predict,
    solver_options,
    structural_parameters,
)
from .data import MeasuredSeries

#: Bounds of the fitted parameters (tau relative to the last measured time).
BOUNDS = {"tau": (1e-8, 1e8), "alpha": (1e-8, 1e6), "beta_eff": (1e-10, 1e6),
          "c00": (1e-12, 1.0)}
#: Coarse grids of the starting-point scan.
ALPHA_GRID = (0.01, 0.1, 1.0, 10.0, 100.0)
BETA_GRID = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
#: Coarser grids where each solve integrates ODEs (moments: 4 x 4; qmom: 3 x 3).
SCAN_GRIDS = {"analytic": (ALPHA_GRID, BETA_GRID),
              "moments": ((0.03, 0.3, 3.0, 30.0), (3e-4, 3e-3, 3e-2, 3e-1)),
              "qmom": ((0.1, 1.0, 10.0), (1e-3, 1e-2, 1e-1))}
#: θ grid of the starting-point scan.
SCAN_THETA = np.concatenate([[0.0], np.geomspace(1e-4, 1e6, 241)])
#: Residual returned for parameters at which the solver fails (a rejected step).
FAIL_RESIDUAL = 1e4
#: Relative singular value below which a direction counts as undetermined.
RANK_TOL = 1e-6
_RSS_FLOOR = 1e-30
#: Residual evaluations of each probe fit before the best probe is polished.
PROBE_NFEV = 4
#: Rounds of reweighting by each quantity's noise level (several quantities, no sigma).
REWEIGHT_ROUNDS = 3
#: Relative change of the weights below which the reweighting stops.
REWEIGHT_TOL = 0.05


class CaseFitError(ParameterError):
    """One candidate case cannot be fitted (its solver fails), though the data are valid."""


@dataclass
class Estimate:
    """A fitted value and its standard error (``inf`` when the data do not determine it)."""

    value: float
    stderr: float

    def to_dict(self) -> dict:
        return {"value": self.value, "stderr": self.stderr}


@dataclass
class Criteria:
    """Goodness of fit: RSS (χ² with sigma), AIC, BIC, n points, k effective parameters and
    the residual standard deviation."""

    rss: float
    aic: float
    bic: float
    n_points: int
    k: int
    #: sqrt(RSS/(n_resolved - k)): the relative noise (no sigma) or sqrt(χ²/dof) (sigma).
    residual_sd: float = math.nan
    #: The same per measured quantity (its share k/Q of the parameters).
    residual_sd_by_quantity: dict = field(default_factory=dict)


def information_criteria(rss_q, n_q, k: int, has_sigma: bool) -> Criteria:
    """AIC and BIC of a least-squares fit (see the module docstring).

    ``rss_q`` and ``n_q`` are the residual sums of squares and point counts of each measured
    quantity; without sigma each quantity has its own unknown noise variance.
    """
    rss_q = [float(v) for v in np.atleast_1d(rss_q)]
    n_q = [int(v) for v in np.atleast_1d(n_q)]
    rss, n = sum(rss_q), sum(n_q)
    if has_sigma:
        return Criteria(rss, rss + 2 * k, rss + k * math.log(n), n, k)
    ll = sum(m * math.log(max(r, m * _RSS_FLOOR) / m) for r, m in zip(rss_q, n_q, strict=True))
    k_all = k + len(n_q)
    return Criteria(rss, ll + 2 * k_all, ll + k_all * math.log(n), n, k)


@dataclass
class CaseFit:
    """The fit of one candidate (ν, λ).

    Attributes
    ----------
    nu, lam : float
        Mass exponents of breakage and of attachment/detachment.
    method : str
        Solver used for the predictions.
    params : dict of Estimate
        The fitted parameters (tau, alpha, beta_eff and c00 when fitted).
    fixed : dict
        Inputs held fixed (c00 unless fitted, c10 = 1, daughters N = 2).
    not_identifiable : list of str
        Parameters that do not enter the measured quantities at all (not fitted).
    criteria : Criteria
    correlation : ndarray
        Correlation matrix of the fitted parameters (NaN where undetermined).
    z : dict of ndarray
        Fitted model values of each quantity's z at the data times.
    residuals : dict of ndarray
        Weighted log-space residuals per quantity.
    degeneracy : dict or None
        The exact invariance that applies, with the identified combinations.
    tail : list of dict
        Tail slopes of data and model against Table 1.
    warnings : list of str
        What the data cannot identify, parameters at bounds, held points.
    """

    nu: float
    lam: float
    method: str
    params: dict[str, Estimate]
    fixed: dict[str, float]
    not_identifiable: list[str]
    criteria: Criteria
    correlation: np.ndarray
    z: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    degeneracy: dict | None = None
    tail: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    success: bool = True
    message: str = ""
    nfev: int = 0
    starts: int = 0
    held: int = 0
    c00_input: float = 1e-4
    solver_options: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        return case_label(self.nu, self.lam)

    def predict_at(self, t, quantities=None) -> dict[str, np.ndarray]:
        """The fitted case's z of each quantity at times ``t`` (sorted), e.g. for a figure."""
        v = {"alpha": 1.0, "beta_eff": 1.0, "c00": self.c00_input, **self.values}
        return predict(self.nu, self.lam, v, np.asarray(t, dtype=float),
                       list(quantities or self.z), self.method, self.solver_options).z

    @property
    def values(self) -> dict[str, float]:
        """All model inputs: fitted values and fixed ones."""
        out = {k: v for k, v in self.fixed.items()}
        out.update({k: e.value for k, e in self.params.items()})
        return out

    def model(self) -> MixingModel:
        """The fitted :class:`~granmix.model.MixingModel` (N = 2, beta = beta_eff)."""
        v = self.values
        return MixingModel(alpha=v.get("alpha", 0.0), beta=v.get("beta_eff", 0.0), daughters=2,
                           nu=self.nu, lam=self.lam, c00=v.get("c00", self.c00_input), c10=1.0)


class _Objective:
    """Residuals of one case as a function of x = ln p, with a cached τ-shifted solve.

    Each evaluation also solves at θ e^{-h} (τ e^{h}) on the same call, so the τ column of a
    forward-difference Jacobian costs no extra solve.
    """

    def __init__(self, series: MeasuredSeries, nu, lam, free, fixed, method, options, h):
        self.series, self.nu, self.lam = series, nu, lam
        self.free, self.fixed = list(free), dict(fixed)
        self.method, self.options, self.h = method, options, h
        self.n = series.n_points
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.nfev = 0
        self.held = 0
        self.stopped_at = None
        self.weights = np.ones(len(series.channels))
        self._row_weights = np.ones(self.n)

    def set_weights(self, weights) -> None:
        """Per-quantity weights 1/s_q of the residuals (their noise levels, in log space)."""
        self.weights = np.asarray(weights, dtype=float)
        self._row_weights = np.repeat(self.weights, len(self.series.t))
        self._cache.clear()

    def values(self, x) -> dict[str, float]:
        v = dict(self.fixed)
        v.update({n: float(math.exp(xi)) for n, xi in zip(self.free, x, strict=True)})
        v.setdefault("alpha", 1.0)
        v.setdefault("beta_eff", 1.0)
        return v

    def predict(self, x, times, *, record: list | None = None) -> dict[str, np.ndarray] | None:
        """Model values at ``times``, or None where the solver fails.

        While fitting, a solver warning counts as a failure (the step is rejected); with
        ``record`` (the final evaluation) warnings are collected there instead.
        """
        try:
            with warnings.catch_warnings(record=record is not None) as caught:
                if record is None:
                    warnings.simplefilter("error")
                else:
                    warnings.simplefilter("always")
                pred = predict(self.nu, self.lam, self.values(x), times, self.series.quantities,
                               self.method, self.options)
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
        if key not in self._cache:
            t = self.series.t
            m = t.size
            both = np.concatenate([t, t * math.exp(self.h)])
            order = np.argsort(both, kind="stable")
            z = self.predict(x, both[order])
            if z is None:
                base = shifted = np.full(self.n, FAIL_RESIDUAL)
            else:
                inv = np.empty_like(order)
                inv[order] = np.arange(order.size)
                zz = {q: v[inv] for q, v in z.items()}
                base = self._residuals_of({q: v[:m] for q, v in zz.items()})
                shifted = self._residuals_of({q: v[m:] for q, v in zz.items()})
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = (base, shifted)
        return self._cache[key]

    def __call__(self, x) -> np.ndarray:
        return self._pair(x)[0]

    def at_times(self, x, times, record: list | None = None) -> dict[str, np.ndarray] | None:
        return self.predict(x, times, record=record)

    def jacobian(self, x, central: bool = False) -> np.ndarray:
        """d residuals / d x by forward (or central) differences; τ from the cached shift.

        Evaluating the data at t e^{h} is θ e^{h}/τ, i.e. ln τ decreased by h.
        """
        x = np.asarray(x, dtype=float)
        base, shifted = self._pair(x)
        J = np.empty((self.n, x.size))
        h = self.h
        for j, name in enumerate(self.free):
            if name == "tau" and not central:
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


def _bounds(free, t_max):
    lo, hi = [], []
    for n in free:
        a, b = BOUNDS[n]
        if n == "tau":
            a, b = a * t_max, b * t_max
        lo.append(math.log(a))
        hi.append(math.log(b))
    return np.array(lo), np.array(hi)


def scan_starts(obj: _Objective, start_values: dict, n_best: int, scan_options: dict,
                grid: tuple = (ALPHA_GRID, BETA_GRID)) -> list[np.ndarray]:
    """Data-driven starting points: coarse (α, β_eff) grid × 61 values of τ by interpolation.

    Returns up to ``n_best`` starting vectors x = ln p, best first.
    """
    series = obj.series
    t = series.t
    tpos = t[t > 0]
    if tpos.size == 0:
        raise ParameterError(f"{series.source}: all times are 0; nothing to fit")
    tau_lo = max(tpos.max() / SCAN_THETA[-1], BOUNDS["tau"][0] * tpos.max() * 10)
    tau_hi = min(tpos.min() / SCAN_THETA[1], BOUNDS["tau"][1] * tpos.max() / 10)
    taus = np.geomspace(tau_lo, max(tau_hi, tau_lo * 10), 61)
    alphas = grid[0] if "alpha" in obj.free else (start_values["alpha"],)
    betas = grid[1] if "beta_eff" in obj.free else (start_values["beta_eff"],)
    log_theta = np.log(SCAN_THETA[1:])
    candidates = []
    for a in alphas:
        for b in betas:
            vals = dict(start_values, alpha=a, beta_eff=b, tau=1.0)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("error")
                    pred = predict(obj.nu, obj.lam, vals, SCAN_THETA, series.quantities,
                                   obj.method, scan_options)
            except (GranmixError, RuntimeError, FloatingPointError, ValueError, Warning):
                continue
            logz = {q: np.log(np.maximum(v, 1e-300)) for q, v in pred.z.items()}
            for tau in taus:
                th = t / tau
                z = {}
                for q, lz in logz.items():
                    with np.errstate(divide="ignore"):
                        v = np.exp(np.interp(np.log(np.where(th > 0, th, 1.0)), log_theta,
                                             lz[1:]))
                    z[q] = np.where(th > 0, v, np.exp(lz[0]))
                r = series.residuals(z)
                if np.all(np.isfinite(r)):
                    candidates.append((float(r @ r), a, b, tau))
    if not candidates:
        raise CaseFitError(f"case {case_label(obj.nu, obj.lam)}: the solver failed at every "
                           "starting point of the scan")
    candidates.sort(key=lambda c: c[0])
    starts, seen = [], set()
    for _, a, b, tau in candidates:
        if (a, b) in seen:
            continue
        seen.add((a, b))
        v = dict(start_values, alpha=a, beta_eff=b, tau=tau)
        starts.append(np.array([math.log(v[n]) for n in obj.free]))
        if len(starts) >= n_best:
            break
    return starts


def _covariance(J: np.ndarray, null: np.ndarray | None):
    """(cov / s², undetermined mask, undetermined directions) from the Jacobian."""
    k = J.shape[1]
    if null is not None:
        J = J - np.outer(J @ null, null)
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    keep = s > RANK_TOL * (s[0] if s.size and s[0] > 0 else 1.0)
    if null is not None:  # the known invariance is dropped whatever its singular value
        keep &= np.abs(vt @ null) < 0.5
    v_keep, v_drop = vt[keep], vt[~keep]
    cov = (v_keep.T / s[keep] ** 2) @ v_keep if v_keep.size else np.zeros((k, k))
    undetermined = (np.any(np.abs(v_drop) > 1e-6, axis=0) if v_drop.size
                    else np.zeros(k, dtype=bool))
    return cov, undetermined, v_drop


def _combination_text(cov2: np.ndarray, name_i: str, name_j: str) -> str:
    """The well-determined combination p_j p_i^e of two correlated log-parameters.

    It is orthogonal to the poorly determined direction v (the covariance's leading
    eigenvector): ln p_j - (v_j/v_i) ln p_i.
    """
    _, vecs = np.linalg.eigh(cov2)
    v = vecs[:, -1]
    if abs(v[0]) < 1e-12:
        return f"{name_i}"
    e = -v[1] / v[0]
    if abs(e) < 0.05:
        return name_j
    op = "*" if e > 0 else "/"
    return f"{name_j}{op}{name_i}^{abs(e):.2g}"


def _direction_text(names, v) -> str:
    v = v / np.max(np.abs(v))
    terms = [f"{c:+.2g} ln {n}" for n, c in zip(names, v, strict=True) if abs(c) > 0.05]
    return " ".join(terms).lstrip("+")


def fit_case(series: MeasuredSeries, nu: float, lam: float, *, c00: float,
             fit_c00: bool = False, rtol: float = 1e-9, n_starts: int | None = None,
             max_nfev: int = 60) -> CaseFit:
    r"""Fit one candidate (ν, λ) to a measured series.

    Parameters
    ----------
    series : MeasuredSeries
        The data.
    nu, lam : float
        The candidate's mass exponents (Eq. 8).
    c00 : float
        :math:`C^{(0)}_0`: the fixed value, or the starting value when ``fit_c00``.
    fit_c00 : bool
        Fit :math:`C^{(0)}_0` too.
    rtol : float
        Relative (and absolute) tolerance of the moment ODEs or QMOM during the fit.
    n_starts : int, optional
        Probe fits started from the best points of the scan (default 3 for the closed
        forms, 2 where each solve integrates ODEs).
    max_nfev : int
        Residual evaluations per local fit.

    Returns
    -------
    CaseFit
    """
    method = method_for(nu, lam)
    if n_starts is None:
        n_starts = 3 if method == "analytic" else 2
    options = solver_options(method, rtol)
    scan_options = solver_options(method, max(rtol, 1e-6))
    quantities = series.quantities
    free, absent = structural_parameters(nu, lam, quantities, fit_c00)
    fixed = {"c10": 1.0, "daughters": 2}
    if not fit_c00:
        fixed["c00"] = c00
    start_values = {"alpha": 1.0, "beta_eff": 1e-2, "c00": c00, "tau": 1.0}
    n_free = len(free)
    degeneracy = exact_degeneracy(nu, lam, quantities, free)
    k_eff = n_free - (1 if degeneracy else 0)
    n = series.n_points
    if n <= n_free:
        raise ParameterError(f"{series.source}: {n} data points but {n_free} parameters to fit "
                             f"for case {case_label(nu, lam)}; need more points than parameters")
    n_resolved = n - series.n_censored
    if n_resolved <= n_free:
        raise ParameterError(f"{series.source}: only {n_resolved} resolved (uncensored) points "
                             f"for {n_free} parameters in case {case_label(nu, lam)}; need "
                             "more points than parameters")
    h = 1e-7 if method == "analytic" else max(3.0 * math.sqrt(rtol), 1e-6)
    obj = _Objective(series, nu, lam, free, {"c00": c00}, method, options, h)
    lo, hi = _bounds(free, float(series.t.max()))
    starts = scan_starts(obj, start_values, n_starts, scan_options,
                         SCAN_GRIDS.get(method, SCAN_GRIDS["qmom"]))

    def local_fit(x0, budget):
        return least_squares(obj, np.clip(x0, lo + 1e-9, hi - 1e-9), jac=obj.jacobian,
                             bounds=(lo, hi), method="trf", x_scale="jac", ftol=1e-6,
                             xtol=1e-10, gtol=1e-13, max_nfev=budget)

    # probe every start briefly, then polish the best probe
    probes = [local_fit(x0, PROBE_NFEV) for x0 in starts] if len(starts) > 1 else []
    x_best = min(probes, key=lambda r: r.cost).x if probes else starts[0]
    q_n = len(series.channels)
    reweight = not series.has_sigma and q_n > 1

    def update_weights(x_now) -> float:
        """Set the weights 1/s_q from the residuals at x_now; return their relative change."""
        z_now = obj.at_times(x_now, series.t)
        if z_now is None:
            return 0.0
        w_new = 1.0 / _channel_sd(series, series.residuals(z_now), k_eff)
        change = float(np.max(np.abs(w_new / obj.weights - 1.0)))
        obj.set_weights(w_new)
        return change

    if reweight:  # each quantity its own noise level, from the best probe
        update_weights(x_best)
    best = local_fit(x_best, max_nfev)
    for _ in range(REWEIGHT_ROUNDS if reweight else 0):
        if update_weights(best.x) < REWEIGHT_TOL:
            break
        best = local_fit(best.x, max_nfev)
    x = best.x
    values = obj.values(x)
    solver_warnings: list[str] = []
    z_fit = obj.at_times(x, series.t, record=solver_warnings)
    if z_fit is None:
        raise CaseFitError(f"case {case_label(nu, lam)}: the solver fails at the best fit")
    held, stopped_at = obj.held, obj.stopped_at
    r = series.residuals(z_fit)
    m = len(series.t)
    rss_q = [float(r[i * m:(i + 1) * m] @ r[i * m:(i + 1) * m]) for i in range(q_n)]
    rss = sum(rss_q)
    crit = information_criteria(rss_q, [m] * q_n, k_eff, series.has_sigma)

    # --- uncertainties -----------------------------------------------------------------
    case_warnings = [f"solver warning at the best fit: {w}" for w in dict.fromkeys(solver_warnings)]
    J = obj.jacobian(x, central=method == "analytic")
    null = None
    if degeneracy:
        e = np.array([degeneracy[0].get(name, 0.0) for name in free], dtype=float)
        null = e / np.linalg.norm(e)
    cov, undetermined, v_drop = _covariance(J, null)
    dof = n_resolved - k_eff
    crit.residual_sd = math.sqrt(rss / dof)  # dof > 0: checked above
    crit.residual_sd_by_quantity = dict(zip(series.quantities,
                                            (float(v) for v in _channel_sd(series, r, k_eff)),
                                            strict=True))
    rw = r * obj._row_weights  # the residuals the fit minimised (J is of these)
    s2 = 1.0 if series.has_sigma else float(rw @ rw) / dof
    var = np.diag(cov) * s2
    se_log = np.where(undetermined, np.inf, np.sqrt(np.maximum(var, 0.0)))
    params = {name: Estimate(values[name], float(values[name] * se_log[j]))
              for j, name in enumerate(free)}
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.sqrt(np.diag(cov))
        corr = cov / np.outer(d, d)
    corr[undetermined, :] = np.nan
    corr[:, undetermined] = np.nan
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)

    # --- what the data cannot tell -------------------------------------------------------
    if absent:
        case_warnings.append(f"{', '.join(absent)} do not enter {'/'.join(quantities)} for lam = 1 "
                             "(C1 = 1/(1 + theta) whatever nu, alpha, beta and N, Eq. 28): not "
                             "identifiable, not fitted; measure the scale of segregation or the "
                             "cluster number")
    deg_out = None
    if degeneracy:
        exps, text, combos = degeneracy
        combo_est = {}
        for cname, cexp in combos.items():
            w = np.array([cexp.get(name, 0.0) for name in free])
            val = float(math.exp(w @ x))
            sw = float(math.sqrt(max(w @ cov @ w, 0.0) * s2))
            combo_est[cname] = Estimate(val, val * sw)
        deg_out = {"transform": text, "exponents": exps, "exact": True,
                   "identified": {k: v.to_dict() for k, v in combo_est.items()}}
        case_warnings.append(f"exact degeneracy with c00 free: {text} leaves "
                             f"{'/'.join(quantities)} unchanged; only {', '.join(combos)} are "
                             "identified (measure the cluster number to fix c00)")
    for v in v_drop:
        if null is not None and abs(v @ null) > 0.5:
            continue
        case_warnings.append("the data do not determine the combination "
                             f"{_direction_text(free, v)}")
    for i in range(n_free):
        for j in range(i + 1, n_free):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > 0.95:
                combo = _combination_text(cov[np.ix_([i, j], [i, j])], free[i], free[j])
                case_warnings.append(f"{free[i]} and {free[j]} are strongly correlated "
                                     f"(r = {corr[i, j]:+.3f}): the data fix mainly {combo}")
    for j, name in enumerate(free):
        if math.isfinite(se_log[j]) and se_log[j] > 0.5:
            case_warnings.append(f"{name} is poorly determined (relative standard error "
                                 f"{100 * se_log[j]:.0f}%)")
        if x[j] <= lo[j] + 1e-6 or x[j] >= hi[j] - 1e-6:
            side = "lower" if x[j] <= lo[j] + 1e-6 else "upper"
            case_warnings.append(f"{name} = {values[name]:.3g} is at its {side} bound: the "
                                 "data only bound it")
    if held:
        case_warnings.append(f"{held} point(s) past the solver's stop at theta = {stopped_at:.4g} "
                             "are predicted as the last computed value")
    if not best.success:
        case_warnings.append(f"least squares did not converge: {best.message}")

    fit = CaseFit(nu=nu, lam=lam, method=method, params=params,
                  fixed={k: (float(v) if k != "daughters" else v) for k, v in fixed.items()},
                  not_identifiable=absent, criteria=crit, correlation=corr,
                  z=z_fit, residuals=_split(series, r), degeneracy=deg_out, warnings=case_warnings,
                  success=bool(best.success), message=str(best.message), nfev=obj.nfev,
                  starts=len(starts), held=held, c00_input=c00, solver_options=options)
    fit.tail = tail_comparison(series, fit)
    return fit


def _channel_sd(series: MeasuredSeries, r: np.ndarray, k: int) -> np.ndarray:
    """Residual standard deviation of each quantity, sharing the k parameters among them."""
    m = len(series.t)
    q_n = len(series.channels)
    out = []
    for i, c in enumerate(series.channels):
        ri = r[i * m:(i + 1) * m]
        dof = max(m - c.n_censored - k / q_n, 1.0)
        out.append(max(math.sqrt(float(ri @ ri) / dof), 1e-15))
    return np.array(out)


def _split(series: MeasuredSeries, r: np.ndarray) -> dict[str, np.ndarray]:
    m = len(series.t)
    return {c.quantity: r[i * m:(i + 1) * m] for i, c in enumerate(series.channels)}


# --- tail slopes vs Table 1 ----------------------------------------------------------------
#: Table 1's names of the fitted quantities.
TABLE1_NAME = {"S": "C1", "intensity": "C1", "scale": "Cavg_norm", "clusters": "C0"}


def tail_window(t: np.ndarray) -> tuple[float, float] | None:
    """The last decade of positive times, or the last half of them if they span less."""
    tpos = np.unique(t[t > 0])
    if tpos.size < 3:
        return None
    hi = float(tpos[-1])
    lo = hi / 10.0
    if np.count_nonzero(tpos >= lo) < 4:
        lo = float(tpos[tpos.size // 2])
    return lo, hi


def _measure(t, z, lo, hi):
    try:
        return (metrics.local_slope(t, z, lo, hi), metrics.exponential_rate(t, z, lo, hi))
    except ParameterError:
        return None, None


def tail_comparison(series: MeasuredSeries, fit: CaseFit | None = None) -> list[dict]:
    r"""Tail slopes of the data (and of the fit) against Table 1's law of the case.

    On the tail window (:func:`tail_window`) of each quantity: the log-log slope
    :math:`d\ln z/d\ln t` and the exponential rate :math:`-d\ln z/dt` of the resolved data
    (:func:`granmix.metrics.local_slope`, :func:`granmix.metrics.exponential_rate`), the same
    of the fitted model, and Table 1's law for the case with the fitted parameters (an
    exponential rate in θ converted to 1/t by τ; for a limit, the mean of the last three
    resolved values as ``data_last``).
    """
    window = tail_window(series.t)
    out = []
    for ch in series.channels:
        entry = {"quantity": ch.quantity, "window": list(window) if window else None}
        if window is not None:
            keep = ~ch.censored
            entry["data_power"], entry["data_rate"] = _measure(series.t[keep], ch.z[keep],
                                                               *window)
            if fit is not None:
                entry["model_power"], entry["model_rate"] = _measure(series.t, fit.z[ch.quantity],
                                                                     *window)
        if fit is not None and is_integer_case(fit.nu, fit.lam):
            law = metrics.table1(fit.nu, fit.lam, fit.model())[TABLE1_NAME[ch.quantity]]
            entry["table1"] = {"kind": law.kind, "value": law.value, "text": law.text}
            if law.kind == "exp_rate":
                entry["table1"]["rate_per_time"] = law.value / fit.values["tau"]
            if law.kind == "limit" and window is not None:
                lo, hi = window
                keep = ~ch.censored & (series.t >= lo) & (series.t <= hi)
                entry["data_last"] = (float(np.mean(ch.z[keep][-3:])) if np.any(keep)
                                      else None)
        out.append(entry)
    return out


# --- the exponential baseline ----------------------------------------------------------------
@dataclass
class BaselineFit:
    r"""The practitioners' exponential mixing curve :math:`M(t) = 1 - (1 - M_0)e^{-kt}`.

    Fitted per quantity as :math:`z = z_0 e^{-kt}` in the same log space and with the same
    censoring as the model: for S, :math:`z = 1 - M`, :math:`z_0 = 1 - M_0`.
    """

    params: dict[str, Estimate]
    criteria: Criteria
    z: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    #: (ln z0, k) of each quantity.
    coefficients: dict[str, tuple[float, float]] = field(default_factory=dict)

    formula = "M(t) = 1 - (1 - M0) exp(-k t); z = z0 exp(-k t) for scale and clusters"

    def predict_at(self, t) -> dict[str, np.ndarray]:
        """z = z0 e^{-kt} of each quantity at times ``t``."""
        t = np.asarray(t, dtype=float)
        return {q: np.exp(lz0 - k * t) for q, (lz0, k) in self.coefficients.items()}


def _baseline_names(q: str) -> tuple[str, str]:
    if q in ("S", "intensity"):
        return "M0", "k"
    return f"{q}0", f"k_{q}"


def fit_baseline(series: MeasuredSeries) -> BaselineFit:
    """Fit :class:`BaselineFit` (two parameters per quantity) by least squares."""
    t = series.t
    m = t.size
    q_n = len(series.channels)

    def z_of(x):
        return {c.quantity: np.exp(x[2 * i] - x[2 * i + 1] * t)
                for i, c in enumerate(series.channels)}

    def fun(x):
        return series.residuals(z_of(x))

    def jac(x):
        J = np.zeros((m * q_n, 2 * q_n))
        for i, c in enumerate(series.channels):
            lz = x[2 * i] - x[2 * i + 1] * t
            active = ~c.censored | (lz > c.log_z)
            rows = slice(i * m, (i + 1) * m)
            J[rows, 2 * i] = active / c.log_sigma
            J[rows, 2 * i + 1] = -t * active / c.log_sigma
        return J

    x0 = []
    for c in series.channels:
        keep = ~c.censored
        if np.count_nonzero(keep) >= 2 and np.ptp(t[keep]) > 0:
            slope, icpt = np.polyfit(t[keep], c.log_z[keep], 1, w=1 / c.log_sigma[keep])
        else:
            slope, icpt = 0.0, float(np.mean(c.log_z))
        x0 += [icpt, -slope]
    n = series.n_points
    if n <= 2 * q_n:
        raise ParameterError(f"{series.source}: {n} data points but {2 * q_n} baseline "
                             "parameters; need more points than parameters")
    res = least_squares(fun, np.array(x0), jac=jac, method="lm" if n > 2 * q_n else "trf",
                        xtol=1e-14, ftol=1e-14, gtol=1e-14)
    x = res.x
    r = fun(x)
    rss = float(r @ r)
    J = jac(x)
    n_resolved = n - series.n_censored
    # the quantities' parameters are separate: each has its own noise level
    s_q = np.ones(q_n) if series.has_sigma else _channel_sd(series, r, 2 * q_n)
    cov = np.linalg.pinv(J.T @ J) * np.repeat(s_q ** 2, 2)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    params = {}
    for i, c in enumerate(series.channels):
        n0, nk = _baseline_names(c.quantity)
        z0 = math.exp(x[2 * i])
        if c.quantity in ("S", "intensity"):
            params[n0] = Estimate(1.0 - z0, z0 * se[2 * i])
        else:
            params[n0] = Estimate(z0, z0 * se[2 * i])
        params[nk] = Estimate(float(x[2 * i + 1]), float(se[2 * i + 1]))
    rss_q = [float(r[i * m:(i + 1) * m] @ r[i * m:(i + 1) * m]) for i in range(q_n)]
    crit = information_criteria(rss_q, [m] * q_n, 2 * q_n, series.has_sigma)
    if n_resolved > 2 * q_n:
        crit.residual_sd = math.sqrt(rss / (n_resolved - 2 * q_n))
    crit.residual_sd_by_quantity = dict(zip(series.quantities, (float(v) for v in s_q),
                                            strict=True))
    coefficients = {c.quantity: (float(x[2 * i]), float(x[2 * i + 1]))
                    for i, c in enumerate(series.channels)}
    return BaselineFit(params=params, criteria=crit, z=z_of(x), residuals=_split(series, r),
                       coefficients=coefficients)
