r"""Goodness of fit, standard errors and 95 % intervals of a fitted candidate.

Goodness of fit (:func:`goodness`)
----------------------------------
With σ given, :math:`\chi^2 = \sum r_i^2` of the weighted residuals on
:math:`\mathrm{dof} = n - k` degrees of freedom (k effective parameters; where the noise
levels are estimated, one more per quantity). The residuals are ordered in time within each
quantity; their pooled lag-1 autocorrelation is :math:`\sum r_i r_{i+1}/\sum r_i^2`
(``lag1``), and the Wald–Wolfowitz runs test counts the sign runs (z < 0: fewer runs than
chance, a systematic misfit). Noise that is itself correlated in time (consecutive DEM
snapshots) makes :math:`\chi^2` more variable without changing its mean: for AR(1) noise
of lag-1 correlation ρ (``rho_noise``: the residuals' lag-1 corrected for what the fit
removes, :func:`noise_lag1`) its variance is
:math:`2\,\mathrm{dof}\,c` with :math:`c = (1+\rho^2)/(1-\rho^2)`, so the p-value is that of
:math:`\chi^2/c` on :math:`\mathrm{dof}/c` degrees of freedom (Satterthwaite). The case
describes the data within its noise when p ≥ :data:`P_WITHIN_NOISE`. The lower tail,
``p_value_low`` :math:`= P(\chi^2 \le \chi^2_\mathrm{obs})`, below the same level says
that the residuals are smaller than σ allows: the σ given overstate the noise (the
verdict says so). Without σ the noise
is estimated from the same residuals, :math:`\chi^2/\mathrm{dof} = 1` by construction, and
no test is possible (``within_noise`` is null).

Standard errors (:func:`covariance`)
------------------------------------
:math:`\mathrm{Cov}(x) = s^2 (J^TJ)^+` with :math:`s^2 = \max(1, \chi^2/\mathrm{dof})`
(with σ; the estimated residual variance without) times the variance inflation of AR(1)
noise, :math:`(1+\rho)/(1-\rho)` for ρ > 0 (the effective sample size
:math:`n(1-\rho)/(1+\rho)`; it bounds the variance of a least-squares estimate under
AR(1) noise, the noise's spectral density at zero frequency). ρ is ``rho_noise``, not the
residuals' own lag-1: a fit of k parameters to n points takes out part of the slow noise,
and the residuals' lag-1 is biased low (0.386 for noise of 0.42 on the drum-like design of
the tests), which understated s² by 8 % and made the intervals under-cover. Directions
that the data do not determine (singular values below :data:`RANK_TOL` of the largest, and
the exact invariances of
:data:`~granmix.fit.cases.DEGENERACIES`) get an infinite standard error.

95 % intervals (:func:`profile_interval`)
------------------------------------------
For τ and the onset: the profile likelihood,
:math:`\{\tau: \min_{\text{others}} \chi^2(\tau) \le \chi^2_\mathrm{min} + q^2 s^2\}`
with q the 95 % quantile of :func:`quantile95` (a t quantile, since s² is estimated;
1.96-2.0 for a drum-like series),
found from a first refit at the Jacobian's 1.96 standard errors (where the profile has
risen there by between half and twice the threshold it is locally quadratic, and the end is
found by secant steps on the square root of the rise, each checked by a refit, to
:data:`PROFILE_RTOL` of the threshold: along a curved valley the profile is skewed, and a
one-step interpolation put ends too close), else by stepping out, bisecting and
interpolating the crossing; an end that the profile does not reach
before the parameter's bound, or for τ within a factor :data:`IDENTIFIED_SPAN` of its
estimate, is open (``null``): a closed end farther out would not make the parameter
identified, and the search would spend its refits in corners of the parameter space where
the moment ODEs are stiff. It stays right where the parameters are
nearly degenerate, where the Jacobian's standard error does not. Other parameters:
:math:`\exp(\ln p \pm q\,\mathrm{se}(\ln p))`. A parameter is ``identified: false`` when
its interval has an open end or spans more than a factor :data:`IDENTIFIED_SPAN`; such a
Wald interval is reported open (:func:`open_unidentified`), its finite ends lying along a
direction the data do not fix.
"""

from __future__ import annotations

import math

import numpy as np

#: Relative singular value below which a direction counts as undetermined.
RANK_TOL = 1e-6
#: p-value at or above which a fit describes the data within its noise.
P_WITHIN_NOISE = 0.01
#: Largest lag-1 correlation used in the corrections (beyond it the data hold ~1 point).
RHO_MAX = 0.9
#: Fewest degrees of freedom of the t quantile of the intervals (:func:`quantile95`).
NU_MIN = 4.0
#: An interval spanning more than this factor does not identify the parameter.
IDENTIFIED_SPAN = 1e4
#: Steps out and bisections of the profile search, per side.
PROFILE_STEPS, PROFILE_BISECT = 7, 4
#: Secant refits of an interpolated end, and the relative error of the rise accepted.
PROFILE_SECANT, PROFILE_RTOL = 3, 0.02


def lag1(r_by_channel) -> float:
    """Pooled lag-1 autocorrelation of the residuals, each quantity in time order."""
    num = sum(float(r[:-1] @ r[1:]) for r in r_by_channel if r.size > 1)
    den = sum(float(r @ r) for r in r_by_channel)
    return num / den if den > 0 else 0.0


def runs_z(r_by_channel) -> float:
    """Wald–Wolfowitz runs test on the residual signs, summed over quantities (z score)."""
    runs = expect = var = 0.0
    for r in r_by_channel:
        s = np.sign(r[r != 0])
        n_pos, n_neg = int(np.sum(s > 0)), int(np.sum(s < 0))
        n = n_pos + n_neg
        if n_pos == 0 or n_neg == 0:
            continue
        runs += 1 + int(np.count_nonzero(s[1:] != s[:-1]))
        expect += 1 + 2 * n_pos * n_neg / n
        var += 2 * n_pos * n_neg * (2 * n_pos * n_neg - n) / (n * n * (n - 1))
    return (runs - expect) / math.sqrt(var) if var > 0 else 0.0


def goodness(r_by_channel, dof: int, has_sigma: bool,
             rho_noise: float | None = None) -> dict:
    """χ², dof, χ²/dof, p-value, lag-1 autocorrelation, runs z and ``within_noise``.

    ``rho_noise`` (:func:`noise_lag1`), where given, is the noise's lag-1 correlation used
    in the p-value and the standard errors (``rho_noise`` in the output); ``lag1`` is the
    residuals' own.
    """
    chi2 = float(sum(float(r @ r) for r in r_by_channel))
    rho = lag1(r_by_channel)
    out = {"chi2": chi2, "dof": int(dof), "chi2_dof": chi2 / dof if dof > 0 else math.nan,
           "lag1": rho, "runs_z": runs_z(r_by_channel), "p_value": None,
           "within_noise": None}
    if rho_noise is not None:
        out["rho_noise"] = rho = float(rho_noise)
    if has_sigma and dof > 0:
        rc = min(max(rho, 0.0), RHO_MAX)
        c = (1 + rc * rc) / (1 - rc * rc)
        from scipy import stats

        out["p_value"] = float(stats.chi2.sf(chi2 / c, dof / c))
        out["p_value_low"] = float(stats.chi2.cdf(chi2 / c, dof / c))
        out["within_noise"] = bool(out["p_value"] >= P_WITHIN_NOISE)
    return out


def inflation(gof: dict, s2_noise: float | None = None) -> float:
    """s²: max(1, χ²/dof) (or the estimated noise variance) times (1+ρ)/(1−ρ) for ρ > 0,
    with ρ the noise's lag-1 correlation ``rho_noise`` where known (:func:`noise_lag1`),
    else the residuals' ``lag1``."""
    base = max(1.0, gof["chi2_dof"]) if s2_noise is None else s2_noise
    rho = min(max(gof.get("rho_noise", gof["lag1"]), 0.0), RHO_MAX)
    return float(base * (1 + rho) / (1 - rho))


def _ar1_times(x: np.ndarray, rho: float, m: int) -> np.ndarray:
    """Σ_ρ x for the AR(1) correlation matrix ρ^|i−j| of each block of m rows (one per
    quantity), by a forward and a backward recursion (no m × m matrix)."""
    blocks = x.reshape(-1, m, x.shape[1])
    fwd, bwd = blocks.copy(), blocks.copy()
    for i in range(1, m):
        fwd[:, i] += rho * fwd[:, i - 1]
        bwd[:, m - 1 - i] += rho * bwd[:, m - i]
    return (fwd + bwd - blocks).reshape(x.shape)


def _lag_times(x: np.ndarray, m: int) -> np.ndarray:
    """A x for the symmetric lag-1 matrix A (½ beside the diagonal, within each block)."""
    blocks = x.reshape(-1, m, x.shape[1])
    out = np.zeros_like(blocks)
    out[:, 1:] += 0.5 * blocks[:, :-1]
    out[:, :-1] += 0.5 * blocks[:, 1:]
    return out.reshape(x.shape)


def expected_lag1(rho: float, basis: np.ndarray, m: int) -> float:
    r"""The expected lag-1 autocorrelation of least-squares residuals of AR(1) noise.

    The residuals are :math:`r = Me` with :math:`M = I - QQ^T` (Q an orthonormal basis of
    the Jacobian's columns, ``basis``) and e of correlation :math:`\Sigma_\rho` within each
    quantity's m points. :math:`E[r^TAr]/E[r^Tr] = \mathrm{tr}(MAM\Sigma)/\mathrm{tr}(M\Sigma)`
    with :math:`\mathrm{tr}(A\Sigma) = (n - n/m)\rho`, less :math:`2\rho/n`, the
    second-order term of a ratio's mean (its covariance and variance terms, for m much
    longer than the correlation). The fit removes part of the slow noise, so the
    residuals' lag-1 correlation is lower than the noise's. Checked against the mean over
    simulated AR(1) noise (tests/test_fit_likelihood.py).
    """
    n = basis.shape[0]
    q_sig, q_lag = _ar1_times(basis, rho, m), _lag_times(basis, m)
    tr_a_sig = (n - n // m) * rho
    tr_m_sig = n - float(np.sum(basis * q_sig))
    tr_mam_sig = (tr_a_sig - 2.0 * float(np.sum(q_lag * q_sig))
                  + float(np.sum((basis.T @ q_lag) * (basis.T @ q_sig))))
    return tr_mam_sig / tr_m_sig - 2.0 * rho / n if tr_m_sig > 0 else rho


def noise_lag1(observed: float, J: np.ndarray, m: int) -> float:
    """The noise's lag-1 correlation ρ whose residuals would show the ``observed`` one.

    Residuals of a fit are less correlated than the noise (:func:`expected_lag1`), and by
    more the fewer points per parameter; using their lag-1 as the noise's understates the
    effective-sample-size correction (and the intervals under-cover). ρ solves
    ``expected_lag1(ρ) = observed`` by bisection in [−RHO_MAX, RHO_MAX], given the
    weighted Jacobian J (rows: m points of each quantity in turn).
    """
    if J.size == 0 or J.shape[0] % m or m < 3:
        return observed
    u, s, _ = np.linalg.svd(J, full_matrices=False)
    basis = u[:, s > RANK_TOL * (s[0] if s.size and s[0] > 0 else 1.0)]
    if expected_lag1(RHO_MAX, basis, m) <= observed:
        return RHO_MAX
    if expected_lag1(-RHO_MAX, basis, m) >= observed:
        return -RHO_MAX
    lo, hi = -RHO_MAX, RHO_MAX
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if expected_lag1(mid, basis, m) < observed:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def quantile95(gof: dict, n: int, noise_estimated: bool) -> float:
    r"""The two-sided 95 % quantile that the intervals use in place of 1.96.

    The covariance scale s² is estimated, through the noise's lag-1 correlation ρ (and,
    without σ, the noise level), so the intervals are those of a t distribution
    (profile: :math:`F_{1,\nu}`): :math:`\mathrm{Var}(\hat\rho) \approx (1-\rho^2)/n` and
    :math:`\mathrm{Var}(\ln s^2) \approx 4/(n(1-\rho^2))` give :math:`\nu_\rho = n(1-\rho^2)/2`;
    a noise level estimated from dof residuals adds :math:`\nu_s = \mathrm{dof}(1-\rho)/(1+\rho)`
    (its effective sample size), :math:`1/\nu = 1/\nu_\rho + 1/\nu_s`, and ν is at least
    :data:`NU_MIN` (the approximation does not hold for a handful of points).
    """
    rho = min(max(gof.get("rho_noise", gof["lag1"]), 0.0), RHO_MAX)
    inv_nu = 2.0 / (max(n, 2) * (1.0 - rho * rho))
    if noise_estimated:
        inv_nu += (1.0 + rho) / (max(gof["dof"], 1) * (1.0 - rho))
    from scipy import stats

    return float(stats.t.ppf(0.975, max(1.0 / inv_nu, NU_MIN)))


def covariance(J: np.ndarray, null: np.ndarray | None):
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


def correlation(cov: np.ndarray, undetermined: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.sqrt(np.diag(cov))
        corr = cov / np.outer(d, d)
    corr[undetermined, :] = np.nan
    corr[:, undetermined] = np.nan
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    return corr


def wald_interval(x: float, se: float, linear: bool, lo_bound: float,
                  z95: float = 1.96) -> list:
    """x ± z95 se, back-transformed (exp for log parameters); None for an open end."""
    if not math.isfinite(se):
        return [None, None]
    lo, hi = x - z95 * se, x + z95 * se
    if linear:
        return [max(lo, lo_bound), hi]
    return [_exp_or_none(lo), _exp_or_none(hi)]


def _exp_or_none(v: float) -> float | None:
    """exp(v), or None (an open end) beyond the floating-point range."""
    return math.exp(v) if -700.0 < v < 700.0 else None


def identified(ci: list, linear: bool) -> bool:
    lo, hi = ci
    if lo is None or hi is None:
        return False
    if linear:
        return True
    return lo > 0 and hi / lo <= IDENTIFIED_SPAN


def open_unidentified(params: dict, names, linear=frozenset()) -> None:
    """Report each Wald interval of ``names`` that does not identify its parameter as open.

    In place: the :class:`~granmix.fit.core.Estimate` of each log parameter of ``names``
    (those not in ``linear``) whose interval has an open end or spans more than
    :data:`IDENTIFIED_SPAN` gets ci95 (None, None). Its finite ends were taken along a
    direction the data do not fix, and would say more than the data do (e.g.
    [4.47e-32, 3.14e+29]). ``names`` are the parameters whose interval is still the Wald
    one: a profile interval keeps the ends it found. One rule for the moment and the
    discrete candidates and the exponential baselines (:func:`~granmix.fit.core.fit_case`,
    :func:`~granmix.fit.discrete_case.checked_intervals`,
    :func:`~granmix.fit.baseline.fit_baseline`).
    """
    from dataclasses import replace

    for name in names:
        est = params[name]
        if name not in linear and not identified(est.ci95, False):
            params[name] = replace(est, ci95=[None, None], identified=False)


class Profile:
    r"""The profile χ² of one parameter: the other free ones refitted at each value.

    Each refit starts from the better of the previous refit's values and the conditional
    mean of the others given this parameter, :math:`\hat y + C_{yj}/C_{jj}\,(x_j - \hat x_j)`
    (``cov``): along a near-degenerate valley (α and β_eff scaling with τ) the others must
    move far, and the conditional mean follows the valley.
    """

    def __init__(self, obj, x_best, j, lo, hi, cov=None, max_nfev: int = 30):
        self.obj, self.j, self.lo, self.hi = obj, j, lo, hi
        self.others = [i for i in range(x_best.size) if i != j]
        self.x_best = x_best.copy()
        self.y = x_best[self.others].copy()
        self.slope = np.zeros(len(self.others))
        if cov is not None and cov[j, j] > 0 and np.all(np.isfinite(cov[self.others, j])):
            self.slope = cov[self.others, j] / cov[j, j]
        self.max_nfev = max_nfev
        self.best_found = (float(obj(x_best) @ obj(x_best)), x_best.copy())

    def _start(self, xj: float) -> np.ndarray:
        lo, hi = self.lo[self.others], self.hi[self.others]
        guess = np.clip(self.x_best[self.others] + self.slope * (xj - self.x_best[self.j]),
                        lo + 1e-9, hi - 1e-9)
        prev = np.clip(self.y, lo + 1e-9, hi - 1e-9)
        r_g, r_p = self.obj(self.full(xj, guess)), self.obj(self.full(xj, prev))
        return guess if r_g @ r_g < r_p @ r_p else prev

    def full(self, xj, y):
        x = np.empty(len(self.others) + 1)
        x[self.j] = xj
        x[self.others] = y
        return x

    def __call__(self, xj: float) -> float:
        return self.refit(xj, self._start(xj) if self.others else None)

    def refit(self, xj: float, y0) -> float:
        """χ² at ``xj`` with the other parameters refitted from ``y0`` (None: no others)."""
        if y0 is None:
            x = self.full(xj, self.y)
            r = self.obj(x)
            chi2 = float(r @ r)
        else:
            from scipy.optimize import least_squares

            lo, hi = self.lo[self.others], self.hi[self.others]
            res = least_squares(lambda y: self.obj(self.full(xj, y)), y0,
                                jac=lambda y: self.obj.jacobian(self.full(xj, y))[:, self.others],
                                bounds=(lo, hi), method="trf", x_scale="jac", ftol=1e-8,
                                xtol=1e-10, max_nfev=self.max_nfev)
            self.y = res.x
            x = self.full(xj, res.x)
            chi2 = 2.0 * float(res.cost)
        if chi2 < self.best_found[0]:
            self.best_found = (chi2, x.copy())
        return chi2


def _profile_end(profile, x_hat, chi2_min, delta, step0, sign, bound):
    """One end of the interval: where the profile rises by ``delta``, or None (open).

    The first trial is at the Jacobian's 1.96 se; where the profile has risen there by
    between half and twice ``delta`` it is locally quadratic and the end is interpolated
    (one refit). Otherwise it steps out, doubling, and bisects the crossing.
    """
    inside, step, outside = (x_hat, 0.0), step0, None
    for k in range(PROFILE_STEPS):
        trial = x_hat + sign * step
        if (trial - bound) * sign >= 0:
            trial = bound
        rise = profile(trial) - chi2_min
        if k == 0 and trial != bound and 0.5 * delta <= rise <= 2.0 * delta:
            d_max = abs(bound - x_hat)
            d = _secant_end(profile, x_hat, chi2_min, delta, sign, step, rise, d_max)
            if d is not None:
                # an end verified at the bound: the profile has not risen by delta within
                # it, so the end is open (as where stepping out reaches the bound)
                return None if not d < d_max else x_hat + sign * d
            # no secant step verified: step out and bisect from the first trial
        if rise >= delta:
            outside = (trial, rise)
            break
        inside = (trial, max(rise, 0.0))
        if trial == bound:
            break
        step *= 2.0
    if outside is None:
        return None
    for _ in range(PROFILE_BISECT):
        mid = 0.5 * (inside[0] + outside[0])
        rise = profile(mid) - chi2_min
        if rise >= delta:
            outside = (mid, rise)
        else:
            inside = (mid, max(rise, 0.0))
    return sqrt_crossing(inside, outside, delta)


def sqrt_crossing(inside, outside, delta: float) -> float:
    """Where the rise reaches ``delta`` in a bracket of (point, rise) pairs, ``inside``
    below it and ``outside`` above: interpolated in the square root of the rise, which is
    linear in the parameter where the profile is quadratic (points may be positions or
    distances from the estimate)."""
    (xa, ra), (xb, rb) = inside, outside
    w = (math.sqrt(delta) - math.sqrt(ra)) / (math.sqrt(rb) - math.sqrt(ra))
    return xa + w * (xb - xa)


def _secant_end(profile, x_hat, chi2_min, delta, sign, d1, rise1, d_max) -> float | None:
    """Distance from the estimate to where the profile rises by ``delta``, or None where
    no secant step is verified.

    Secant steps on the square root of the rise, which is linear in the distance where the
    profile is quadratic; each is checked with a refit and accepted within
    :data:`PROFILE_RTOL` of ``delta`` (a skewed profile, along a curved valley of the
    parameters, would otherwise put the end too close and the interval under-cover). Where
    none is accepted (the steps stall, or run out), None: the caller steps out and bisects
    instead of taking an end at which the profile may not have risen.
    """
    pts = [(0.0, 0.0), (d1, math.sqrt(rise1))]
    d = d1 * math.sqrt(delta / rise1)
    for _ in range(PROFILE_SECANT):
        d = min(d, d_max)
        rise = profile(x_hat + sign * d) - chi2_min
        if abs(rise - delta) <= PROFILE_RTOL * delta:
            return d
        pts.append((d, math.sqrt(max(rise, 0.0))))
        (da, ya), (db, yb) = pts[-2], pts[-1]
        if yb == ya:
            break
        d_new = da + (math.sqrt(delta) - ya) * (db - da) / (yb - ya)
        if not d_new > 0.0:
            break
        d = d_new
    return None


def profile_interval(profile: Profile, x_hat: float, chi2_min: float, delta: float,
                     step0: float, linear: bool, end=None) -> list:
    """The 95 % profile-likelihood interval of one parameter (``None`` for an open end).

    Each side is searched from the best point found so far, up to the parameter's bound
    and, for a log parameter, no farther than a factor :data:`IDENTIFIED_SPAN` from the
    estimate (an end beyond it leaves the parameter unidentified anyway). ``end(sign,
    bound)`` finds one side's end, the parameter's value where the profile has risen by
    ``delta`` (None: open); the default steps out from ``step0`` (:func:`_profile_end`),
    the discrete candidates pass their own search
    (:func:`~granmix.fit.discrete_case.profile_ends`). A log parameter's ends are
    back-transformed; the onset's lower bound 0 is physical: reaching it is an answer, not
    open.
    """
    if end is None:
        def end(sign, bound):
            return _profile_end(profile, x_hat, chi2_min, delta, step0, sign, bound)

    ends = []
    for sign, bound in ((-1, profile.lo[profile.j]), (1, profile.hi[profile.j])):
        if not linear:
            bound = sign * min(sign * bound, sign * x_hat + math.log(IDENTIFIED_SPAN))
        profile.y = profile.best_found[1][profile.others].copy()
        ends.append(end(sign, bound))
    lo, hi = ends
    if linear:
        return [lo if lo is not None else float(profile.lo[profile.j]), hi]
    return [None if lo is None else math.exp(lo), None if hi is None else math.exp(hi)]
