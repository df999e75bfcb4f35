r"""Fits of one candidate: the public types and the orchestrator :func:`fit_case`.

The pieces: :mod:`~granmix.fit.objective` (the residuals as a function of the parameters,
with the onset), :mod:`~granmix.fit.starts` (data-driven starting points),
:mod:`~granmix.fit.uncertainty` (goodness of fit, standard errors, profile intervals),
:mod:`~granmix.fit.baseline` (the exponential mixing curves) and :mod:`~granmix.fit.tail`
(Table 1's tail laws). :func:`fit_candidate` runs the least-squares fit of any
:class:`~granmix.fit.objective.Candidate`: probe fits from the starting points, the best one
polished by :func:`scipy.optimize.least_squares` (trust-region reflective, bounds in x),
then, where the noise levels are estimated and several quantities are measured, reweighting
by each quantity's noise level until the weights settle (feasible weighted least squares).

Information criteria, with :math:`n_q` residuals per quantity (n in all) and k effective
parameters (the fitted ones minus exact invariances): without σ,
:math:`\mathrm{AIC} = \sum_q n_q\ln(\mathrm{RSS}_q/n_q) + 2(k+Q)` and
:math:`\mathrm{BIC} = \sum_q n_q\ln(\mathrm{RSS}_q/n_q) + (k+Q)\ln n` (the Q noise
variances count as parameters); with σ, :math:`\chi^2 + 2k` and :math:`\chi^2 + k\ln n`.
Each :math:`\mathrm{RSS}_q` is floored at :math:`n_q\,(10^{-15})^2` so that noise-free data
give finite values.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..model import MixingModel
from . import uncertainty as unc
from .cases import (
    case_label,
    exact_degeneracy,
    method_for,
    predict,
    predict_batch,
    solver_options,
    structural_parameters,
)
from .data import MeasuredSeries
from .objective import LINEAR, Candidate, Objective
from .starts import SCAN_GRIDS, bounds, scan_starts
from .tail import tail_comparison

_RSS_FLOOR = 1e-30
#: Residual evaluations of each probe fit before the best probe is polished.
PROBE_NFEV = 4
#: Rounds of reweighting by each quantity's noise level (several quantities, no sigma).
REWEIGHT_ROUNDS = 3
#: Relative change of the weights below which the reweighting stops.
REWEIGHT_TOL = 0.05
#: Parameters whose 95 % interval comes from the profile likelihood.
PROFILED = ("tau", "t0")


class CaseFitError(ParameterError):
    """One candidate case cannot be fitted (its solver fails), though the data are valid."""


@dataclass
class Estimate:
    """A fitted value, its standard error (``inf`` when the data do not determine it), its
    95 % interval (``None`` for an open end) and whether the data identify it."""

    value: float
    stderr: float
    ci95: list = field(default_factory=lambda: [None, None])
    identified: bool = True

    def to_dict(self) -> dict:
        return {"value": self.value, "stderr": self.stderr, "ci95": list(self.ci95),
                "identified": self.identified}


@dataclass
class Criteria:
    """Goodness of fit: RSS (χ² with sigma), AIC, BIC, n points, k effective parameters and
    the residual standard deviation."""

    rss: float
    aic: float
    bic: float
    n_points: int
    k: int
    #: sqrt(RSS/(n_resolved - k)): the noise level (no sigma) or sqrt(χ²/dof) (sigma).
    residual_sd: float = math.nan
    #: The same per measured quantity (its share k/Q of the parameters).
    residual_sd_by_quantity: dict = field(default_factory=dict)
    #: Parameters AIC counts: k with sigma, k plus one noise variance per quantity without.
    k_penalty: int = -1

    def __post_init__(self):
        if self.k_penalty < 0:
            self.k_penalty = self.k

    def qaic(self, c_hat: float) -> float:
        """QAIC = −2 ln L / ĉ + 2K (Burnham & Anderson 2002, §2.5): AIC with the data's
        information shared out by the variance inflation ĉ; equal to AIC at ĉ = 1."""
        return (self.aic - 2 * self.k_penalty) / c_hat + 2 * self.k_penalty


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
    return Criteria(rss, ll + 2 * k_all, ll + k_all * math.log(n), n, k, k_penalty=k_all)


@dataclass
class CaseFit:
    """The fit of one candidate: a rate law (ν, λ) or an exponential baseline.

    Attributes
    ----------
    nu, lam : float or None
        Mass exponents of breakage and of attachment/detachment (None for a baseline).
    method : str
        Solver used for the predictions (``"exponential"`` for a baseline).
    params : dict of Estimate
        The fitted parameters (tau, alpha, beta_eff, c00 when fitted, t0 with an onset).
    fixed : dict
        Inputs held fixed (c00 unless fitted, c10 = 1, daughters N = 2, a given onset).
    not_identifiable : list of str
        Parameters that do not enter the measured quantities at all (not fitted).
    criteria : Criteria
    correlation : ndarray
        Correlation matrix of the fitted parameters (NaN where undetermined).
    z : dict of ndarray
        Fitted model values of each quantity's z at the data times.
    residuals : dict of ndarray
        Weighted residuals per quantity (in the fitted space).
    gof : dict
        chi2, dof, chi2_dof, p_value, lag1, runs_z, within_noise
        (:func:`granmix.fit.uncertainty.goodness`), and the covariance scale ``s2``.
    degeneracy : dict or None
        The exact invariance that applies, with the identified combinations.
    tail : list of dict
        Tail slopes of data and model against Table 1.
    warnings : list of str
        What the data cannot identify, parameters at bounds, held points.
    model_kind : str
        ``"moments"`` or ``"exponential"`` (the JSON's ``model``).
    """

    nu: float | None
    lam: float | None
    method: str
    params: dict[str, Estimate]
    fixed: dict[str, float]
    not_identifiable: list[str]
    criteria: Criteria
    correlation: np.ndarray
    z: dict[str, np.ndarray]
    residuals: dict[str, np.ndarray]
    gof: dict = field(default_factory=dict)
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
    model_kind: str = "moments"
    name: str | None = None
    aic_weight: float = math.nan
    predictor: Callable | None = field(default=None, repr=False)

    @property
    def label(self) -> str:
        return self.name if self.name is not None else case_label(self.nu, self.lam)

    @property
    def is_baseline(self) -> bool:
        return self.model_kind == "exponential"

    def predict_at(self, t, quantities=None) -> dict[str, np.ndarray]:
        """The fitted candidate's z of each quantity at times ``t`` (sorted)."""
        from .objective import effective_time

        t = np.asarray(t, dtype=float)
        te = effective_time(t, self.values)
        if self.predictor is not None:
            return self.predictor(self.values, te).z
        v = {"alpha": 1.0, "beta_eff": 1.0, "c00": self.c00_input, **self.values}
        return predict(self.nu, self.lam, v, te, list(quantities or self.z), self.method,
                       self.solver_options).z

    @property
    def values(self) -> dict[str, float]:
        """All model inputs: fitted values and fixed ones."""
        out = {k: v for k, v in self.fixed.items()}
        out.update({k: e.value for k, e in self.params.items()})
        return out

    @property
    def onset(self) -> Estimate | None:
        return self.params.get("t0")

    def model(self) -> MixingModel:
        """The fitted :class:`~granmix.model.MixingModel` (N = 2, beta = beta_eff)."""
        v = self.values
        return MixingModel(alpha=v.get("alpha", 0.0), beta=v.get("beta_eff", 0.0), daughters=2,
                           nu=self.nu, lam=self.lam, c00=v.get("c00", self.c00_input), c10=1.0)


# --- the least-squares engine, for any candidate ----------------------------------------------
@dataclass
class Fitted:
    """The raw outcome of :func:`fit_candidate`."""

    obj: Objective
    x: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    result: object
    z: dict
    r: np.ndarray
    solver_warnings: list
    starts: int
    held: int = 0
    stopped_at: float | None = None


def _channel_sd(series: MeasuredSeries, r: np.ndarray, k: float) -> np.ndarray:
    """Residual standard deviation of each quantity, sharing the k parameters among them."""
    m = len(series.t)
    q_n = len(series.channels)
    out = []
    for i, c in enumerate(series.channels):
        ri = r[i * m:(i + 1) * m]
        n_cens = int(np.count_nonzero(series.censored_mask(c)))
        dof = max(m - n_cens - k / q_n, 1.0)
        out.append(max(math.sqrt(float(ri @ ri) / dof), 1e-15))
    return np.array(out)


def split(series: MeasuredSeries, r: np.ndarray) -> dict[str, np.ndarray]:
    m = len(series.t)
    return {c.quantity: r[i * m:(i + 1) * m] for i, c in enumerate(series.channels)}


def fit_candidate(series: MeasuredSeries, cand: Candidate, starts, *, h: float, k_eff: int,
                  max_nfev: int = 60, obj: Objective | None = None) -> Fitted:
    """Least squares from ``starts`` (probe fits, the best polished), with reweighting."""
    obj = obj or Objective(series, cand, h)
    lo, hi = bounds(cand.free, float(series.t.max()))

    def local_fit(x0, budget):
        from scipy.optimize import least_squares

        return least_squares(obj, np.clip(x0, lo + 1e-9, hi - 1e-9), jac=obj.jacobian,
                             bounds=(lo, hi), method="trf", x_scale="jac", ftol=1e-6,
                             xtol=1e-10, gtol=1e-13, max_nfev=budget)

    probes = [local_fit(x0, PROBE_NFEV) for x0 in starts] if len(starts) > 1 else []
    x_best = min(probes, key=lambda r: r.cost).x if probes else starts[0]
    reweight = not series.has_sigma and len(series.channels) > 1

    def update_weights(x_now) -> float:
        z_now = obj.predict(x_now, series.t)
        if z_now is None:
            return 0.0
        w_new = 1.0 / _channel_sd(series, series.residuals(z_now), k_eff)
        change = float(np.max(np.abs(w_new / obj.weights - 1.0)))
        obj.set_weights(w_new)
        return change

    if reweight:
        update_weights(x_best)
    best = local_fit(x_best, max_nfev)
    for _ in range(REWEIGHT_ROUNDS if reweight else 0):
        if update_weights(best.x) < REWEIGHT_TOL:
            break
        best = local_fit(best.x, max_nfev)
    solver_warnings: list[str] = []
    z_fit = obj.predict(best.x, series.t, record=solver_warnings)
    if z_fit is None:
        raise CaseFitError(f"case {cand.label}: the solver fails at the best fit")
    return Fitted(obj=obj, x=best.x, lo=lo, hi=hi, result=best, z=z_fit,
                  r=series.residuals(z_fit), solver_warnings=solver_warnings,
                  starts=len(starts), held=obj.held, stopped_at=obj.stopped_at)


@dataclass
class Assessment:
    """Uncertainties and goodness of fit of a :class:`Fitted` (see :mod:`.uncertainty`)."""

    params: dict
    cov: np.ndarray
    corr: np.ndarray
    se_x: np.ndarray
    undetermined: np.ndarray
    v_drop: np.ndarray
    gof: dict
    criteria: Criteria
    s2: float
    notes: list
    #: A point of lower χ² that a profile found (the optimum was local), or None.
    better_x: np.ndarray | None = None
    #: The 95 % quantile of the intervals (:func:`~granmix.fit.uncertainty.quantile95`).
    z95: float = 1.96


def assess(series: MeasuredSeries, fitted: Fitted, k_eff: int, null=None, *,
           central: bool = False, profiled=PROFILED) -> Assessment:
    """Criteria, goodness of fit, covariance (scaled by s²) and 95 % intervals."""
    obj, x, r = fitted.obj, fitted.x, fitted.r
    free = obj.free
    m, q_n = len(series.t), len(series.channels)
    rss_q = [float(v @ v) for v in split(series, r).values()]
    crit = information_criteria(rss_q, [m] * q_n, k_eff, series.has_sigma)
    n_resolved = series.n_points - series.n_censored
    dof = n_resolved - k_eff
    crit.residual_sd = math.sqrt(sum(rss_q) / dof)
    crit.residual_sd_by_quantity = dict(zip(series.quantities, (
        float(v) for v in _channel_sd(series, r, k_eff)), strict=True))
    rw = r * obj.row_weights
    J = obj.jacobian(x, central=central)
    r_q = list(split(series, rw).values())
    rho = unc.noise_lag1(unc.lag1(r_q), J, m)
    gof = unc.goodness(r_q, dof - (0 if series.has_sigma else q_n), series.has_sigma, rho)
    s2 = unc.inflation(gof, None if series.has_sigma else float(rw @ rw) / dof)
    gof["s2"] = s2
    z95 = unc.quantile95(gof, n_resolved, not series.has_sigma)
    cov, undetermined, v_drop = unc.covariance(J, null)
    se_x = np.where(undetermined, np.inf, np.sqrt(np.maximum(np.diag(cov) * s2, 0.0)))
    values = obj.values(x)
    params, notes = {}, []
    chi2_min = float(rw @ rw)
    better: list = []
    for j, name in enumerate(free):
        linear = name in LINEAR
        stderr = float(se_x[j] if linear else values[name] * se_x[j])
        if name in profiled:
            ci = _profile_ci(obj, fitted, j, chi2_min, s2 * z95 ** 2, se_x[j], linear,
                             notes, better, cov)
        else:
            ci = unc.wald_interval(float(x[j]), float(se_x[j]), linear, float(fitted.lo[j]),
                                   z95)
        params[name] = Estimate(values[name], stderr, ci, unc.identified(ci, linear))
    return Assessment(params=params, cov=cov, corr=unc.correlation(cov, undetermined),
                      se_x=se_x, undetermined=undetermined, v_drop=v_drop, gof=gof,
                      criteria=crit, s2=s2, notes=notes,
                      better_x=min(better, key=lambda b: b[0])[1] if better else None,
                      z95=z95)


def _profile_ci(obj, fitted, j, chi2_min, delta, se, linear, notes, better, cov) -> list:
    """The profile interval of parameter j: where χ² has risen by ``delta``."""
    t_max = float(obj.series.t.max())
    if linear:
        step0 = 1.96 * se if math.isfinite(se) and se > 0 else 0.05 * t_max
        step0 = min(max(step0, 1e-4 * t_max), 0.2 * t_max)
    else:
        step0 = min(max(1.96 * se if math.isfinite(se) else 0.5, 0.01), 2.0)
    prof = unc.Profile(obj, fitted.x, j, fitted.lo, fitted.hi, cov)
    ci = unc.profile_interval(prof, float(fitted.x[j]), chi2_min, delta, step0, linear)
    if prof.best_found[0] < chi2_min - 1e-6 * max(1.0, chi2_min):
        notes.append(f"the profile of {obj.free[j]} found a better fit (chi2 "
                     f"{prof.best_found[0]:.6g} < {chi2_min:.6g}): the optimum may be local")
        better.append(prof.best_found)
    return ci


# --- one rate law -------------------------------------------------------------------------------
def model_candidate(series: MeasuredSeries, nu: float, lam: float, *, c00: float,
                    fit_c00: bool, onset, rtol: float,
                    given: dict | None = None) -> tuple[Candidate, list]:
    """The :class:`Candidate` of case (ν, λ) and the parameters that do not enter."""
    method = method_for(nu, lam)
    options = solver_options(method, rtol, given)
    quantities = series.quantities
    free, absent = structural_parameters(nu, lam, quantities, fit_c00)
    fixed = {"c10": 1.0, "daughters": 2, "alpha": 1.0, "beta_eff": 1.0}
    if not fit_c00:
        fixed["c00"] = c00
    if onset == "fit":
        free = free + ["t0"]
    elif onset:
        fixed["t0"] = float(onset)

    def predict_case(values, t_eff):
        return predict(nu, lam, values, t_eff, quantities, method, options)

    def predict_many(values_list, t_eff_list):
        return predict_batch(nu, lam, values_list, t_eff_list, quantities, method, options)

    cand = Candidate(label=case_label(nu, lam), free=free, fixed=fixed, predict=predict_case,
                     time_scale="tau",
                     predict_many=predict_many if method == "moments" else None,
                     extra={"nu": nu, "lam": lam, "method": method, "options": options})
    return cand, absent


def _check_counts(series, n_free, label):
    n = series.n_points
    if n <= n_free:
        raise ParameterError(f"{series.source}: {n} data points but {n_free} parameters to fit "
                             f"for case {label}; need more points than parameters")
    n_resolved = n - series.n_censored
    if n_resolved <= n_free:
        raise ParameterError(f"{series.source}: only {n_resolved} resolved (uncensored) points "
                             f"for {n_free} parameters in case {label}; need "
                             "more points than parameters")


def fit_case(series: MeasuredSeries, nu: float, lam: float, *, c00: float,
             fit_c00: bool = False, onset: float | str | None = 0.0, rtol: float = 1e-9,
             n_starts: int | None = None, max_nfev: int = 60,
             options: dict | None = None, profiled=PROFILED) -> CaseFit:
    r"""Fit one candidate (ν, λ) to a measured series.

    Parameters
    ----------
    series : MeasuredSeries
        The data (its ``objective`` says in which space).
    nu, lam : float
        The candidate's mass exponents (Eq. 8).
    c00 : float
        :math:`C^{(0)}_0`: the fixed value, or the starting value when ``fit_c00``.
    fit_c00 : bool
        Fit :math:`C^{(0)}_0` too.
    onset : "fit", float or None
        The time :math:`t_0` before the model starts (:math:`t = t_0 + \tau\theta`):
        ``"fit"`` fits it, a number fixes it, 0 or None means none.
    rtol : float
        Relative (and absolute) tolerance of the moment ODEs or QMOM during the fit.
    n_starts : int, optional
        Probe fits started from the best points of the scan (default 3 for the closed
        forms, 2 where each solve integrates ODEs).
    max_nfev : int
        Residual evaluations per local fit.
    options : dict, optional
        Solver options (validated by :func:`~granmix.solvers.validate_options`); each case
        uses those its method declares, over the fit's own.
    profiled : sequence of str
        Parameters whose 95 % interval is the profile likelihood's (default
        :data:`PROFILED`); the others get Wald intervals, reported open where they do not
        identify their parameter (:func:`~granmix.fit.uncertainty.open_unidentified`, the
        discrete candidates' rule). ``()``: Wald intervals only, for a fit whose intervals
        are not used (the replicates' single fits in compare).

    Returns
    -------
    CaseFit
    """
    cand, absent = model_candidate(series, nu, lam, c00=c00, fit_c00=fit_c00, onset=onset,
                                   rtol=rtol, given=options)
    method = cand.extra["method"]
    free = cand.free
    degeneracy = exact_degeneracy(nu, lam, series.quantities, free)
    k_eff = len(free) - (1 if degeneracy else 0)
    _check_counts(series, len(free), cand.label)
    h = 1e-7 if method == "analytic" else max(3.0 * math.sqrt(rtol), 1e-6)
    obj = Objective(series, cand, h)
    start_values = {"alpha": 1.0, "beta_eff": 1e-2, "c00": c00, "tau": 1.0,
                    "t0": cand.fixed.get("t0", 0.0)}
    starts = scan_starts(obj, start_values, n_starts or (3 if method == "analytic" else 2),
                         solver_options(method, max(rtol, 1e-6), options),
                         SCAN_GRIDS.get(method, SCAN_GRIDS["qmom"]))
    fitted = fit_candidate(series, cand, starts, h=h, k_eff=k_eff, max_nfev=max_nfev, obj=obj)
    null = None
    if degeneracy:
        e = np.array([degeneracy[0].get(name, 0.0) for name in free], dtype=float)
        null = e / np.linalg.norm(e)
    a = assess(series, fitted, k_eff, null, central=method == "analytic", profiled=profiled)
    if a.better_x is not None:  # a profile found a lower minimum: polish from it, once
        fitted = fit_candidate(series, cand, [a.better_x], h=h, k_eff=k_eff,
                               max_nfev=max_nfev, obj=obj)
        a = assess(series, fitted, k_eff, null, central=method == "analytic",
                   profiled=profiled)
    unc.open_unidentified(a.params, [n for n in free if n not in profiled], LINEAR)
    fixed = {k: v for k, v in cand.fixed.items() if k not in ("alpha", "beta_eff")}
    fixed = {k: (float(v) if k != "daughters" else v) for k, v in fixed.items()}
    fit = CaseFit(nu=nu, lam=lam, method=method, params=a.params, fixed=fixed,
                  not_identifiable=absent, criteria=a.criteria, correlation=a.corr,
                  z=fitted.z, residuals=split(series, fitted.r), gof=a.gof,
                  degeneracy=_degeneracy_out(degeneracy, free, fitted.x, a),
                  warnings=case_warnings(fitted, a, absent, degeneracy, series.quantities,
                                         null),
                  success=bool(fitted.result.success), message=str(fitted.result.message),
                  nfev=obj.nfev, starts=fitted.starts, held=fitted.held, c00_input=c00,
                  solver_options=cand.extra["options"])
    fit.tail = tail_comparison(series, fit, noise_sd(series, fit))
    return fit


def noise_sd(series: MeasuredSeries, fit: CaseFit) -> dict | None:
    """The estimated noise level of each quantity (no σ given), for the tail check."""
    if series.has_sigma:
        return None
    return dict(fit.criteria.residual_sd_by_quantity)


def _degeneracy_out(degeneracy, free, x, a: Assessment):
    if not degeneracy:
        return None
    exps, text, combos = degeneracy
    combo_est = {}
    for cname, cexp in combos.items():
        w = np.array([cexp.get(name, 0.0) for name in free])
        val = float(math.exp(w @ x))
        sw = float(math.sqrt(max(w @ a.cov @ w, 0.0) * a.s2))
        combo_est[cname] = Estimate(val, val * sw, unc.wald_interval(float(w @ x), sw, False,
                                                                      0.0, a.z95))
    return {"transform": text, "exponents": exps, "exact": True,
            "identified": {k: v.to_dict() for k, v in combo_est.items()}}


def case_warnings(fitted: Fitted, a: Assessment, absent, degeneracy, quantities,
                  null) -> list[str]:
    """What the user must know about one fit: identifiability, bounds, held points."""
    obj, x = fitted.obj, fitted.x
    free = obj.free
    out = [f"solver warning at the best fit: {w}" for w in dict.fromkeys(fitted.solver_warnings)]
    if absent:
        out.append(f"{', '.join(absent)} do not enter {'/'.join(quantities)} for lam = 1 "
                   "(C1 = 1/(1 + theta) whatever nu, alpha, beta and N, Eq. 28): not "
                   "identifiable, not fitted; measure the scale of segregation or the "
                   "cluster number")
    if degeneracy:
        out.append(f"exact degeneracy with c00 free: {degeneracy[1]} leaves "
                   f"{'/'.join(quantities)} unchanged; only {', '.join(degeneracy[2])} are "
                   "identified (measure the cluster number to fix c00)")
    for v in a.v_drop:
        if null is not None and abs(v @ null) > 0.5:
            continue
        out.append(f"the data do not determine the combination {_direction_text(free, v)}")
    out += _correlation_warnings(free, a)
    out += _parameter_warnings(free, x, fitted, a)
    out += a.notes
    if fitted.held:
        out.append(f"{fitted.held} point(s) past the solver's stop at theta = "
                   f"{fitted.stopped_at:.4g} are predicted as the last computed value")
    if not fitted.result.success:
        out.append(f"least squares did not converge: {fitted.result.message}")
    return out


def _correlation_warnings(free, a: Assessment) -> list[str]:
    out = []
    corr = a.corr
    for i in range(len(free)):
        for j in range(i + 1, len(free)):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > 0.95:
                combo = _combination_text(a.cov[np.ix_([i, j], [i, j])], free[i], free[j])
                out.append(f"{free[i]} and {free[j]} are strongly correlated "
                           f"(r = {corr[i, j]:+.3f}): the data fix mainly {combo}")
    return out


def _parameter_warnings(free, x, fitted: Fitted, a: Assessment) -> list[str]:
    out = []
    lo, hi = fitted.lo, fitted.hi
    for j, name in enumerate(free):
        est = a.params[name]
        if not est.identified:
            out.append(f"{name} is not identified by the data: its 95 % interval is "
                       f"{_ci_text(est.ci95)}")
        elif name not in LINEAR and math.isfinite(a.se_x[j]) and a.se_x[j] > 0.5:
            out.append(f"{name} is poorly determined (relative standard error "
                       f"{100 * a.se_x[j]:.0f}%)")
        if name == "t0" and x[j] <= lo[j] + 1e-9 * max(1.0, hi[j]):
            continue  # no delay is a fit, not a bound problem
        if x[j] <= lo[j] + 1e-6 or x[j] >= hi[j] - 1e-6:
            side = "lower" if x[j] <= lo[j] + 1e-6 else "upper"
            out.append(f"{name} = {est.value:.3g} is at its {side} bound: the data only "
                       "bound it")
    return out


def _ci_text(ci) -> str:
    lo = "open" if ci[0] is None else f"{ci[0]:.3g}"
    hi = "open" if ci[1] is None else f"{ci[1]:.3g}"
    return f"[{lo}, {hi}]"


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


