r"""Goodness of fit, standard errors and 95 % intervals of a fitted candidate.

Goodness of fit (:func:`goodness`)
----------------------------------
With σ given, :math:`\chi^2 = \sum r_i^2` of the weighted residuals on
:math:`\mathrm{dof} = n - k` degrees of freedom (k effective parameters; where the noise
levels are estimated, one more per quantity). The residuals are ordered in time within each
quantity; :math:`\rho` is their pooled lag-1 autocorrelation
:math:`\sum r_i r_{i+1}/\sum r_i^2`, and the Wald–Wolfowitz runs test counts the sign runs
(z < 0: fewer runs than chance, a systematic misfit). Noise that is itself correlated in
time (consecutive DEM snapshots) makes :math:`\chi^2` more variable without changing its
mean: for AR(1) noise of lag-1 correlation ρ its variance is
:math:`2\,\mathrm{dof}\,c` with :math:`c = (1+\rho^2)/(1-\rho^2)`, so the p-value is that of
:math:`\chi^2/c` on :math:`\mathrm{dof}/c` degrees of freedom (Satterthwaite). The case
describes the data within its noise when p ≥ :data:`P_WITHIN_NOISE`. Without σ the noise
is estimated from the same residuals, :math:`\chi^2/\mathrm{dof} = 1` by construction, and
no test is possible (``within_noise`` is null).

Standard errors (:func:`covariance`)
------------------------------------
:math:`\mathrm{Cov}(x) = s^2 (J^TJ)^+` with :math:`s^2 = \max(1, \chi^2/\mathrm{dof})`
(with σ; the estimated residual variance without) times the variance inflation of AR(1)
residuals, :math:`(1+\rho)/(1-\rho)` for ρ > 0 (the effective sample size
:math:`n(1-\rho)/(1+\rho)`). Directions that the data do not determine (singular values
below :data:`RANK_TOL` of the largest, and the exact invariances of
:data:`~granmix.fit.cases.DEGENERACIES`) get an infinite standard error.

95 % intervals (:func:`profile_interval`)
------------------------------------------
For τ and the onset: the profile likelihood,
:math:`\{\tau: \min_{\text{others}} \chi^2(\tau) \le \chi^2_\mathrm{min} + 3.84\,s^2\}`,
found from a first refit at the Jacobian's 1.96 standard errors (where the profile has
risen there by between half and twice the threshold it is locally quadratic, and the end is
interpolated), else by stepping out and bisecting; an end that the profile does not reach
before the parameter's bound is open (``null``). It stays right where the parameters are
nearly degenerate, where the Jacobian's standard error does not. Other parameters:
:math:`\exp(\ln p \pm 1.96\,\mathrm{se}(\ln p))`. A parameter is ``identified: false`` when
its interval has an open end or spans more than a factor :data:`IDENTIFIED_SPAN`.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

#: Relative singular value below which a direction counts as undetermined.
RANK_TOL = 1e-6
#: p-value at or above which a fit describes the data within its noise.
P_WITHIN_NOISE = 0.01
#: Largest lag-1 correlation used in the corrections (beyond it the data hold ~1 point).
RHO_MAX = 0.9
#: Quantile of χ²_1 for a 95 % interval.
CHI2_95 = NormalDist().inv_cdf(0.975) ** 2  # χ²_1 is z²: no scipy.stats at import
#: An interval spanning more than this factor does not identify the parameter.
IDENTIFIED_SPAN = 1e4
#: Steps out and bisections of the profile search, per side.
PROFILE_STEPS, PROFILE_BISECT = 7, 4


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


def goodness(r_by_channel, dof: int, has_sigma: bool) -> dict:
    """χ², dof, χ²/dof, p-value, lag-1 autocorrelation, runs z and ``within_noise``."""
    chi2 = float(sum(float(r @ r) for r in r_by_channel))
    rho = lag1(r_by_channel)
    out = {"chi2": chi2, "dof": int(dof), "chi2_dof": chi2 / dof if dof > 0 else math.nan,
           "lag1": rho, "runs_z": runs_z(r_by_channel), "p_value": None,
           "within_noise": None}
    if has_sigma and dof > 0:
        rc = min(max(rho, 0.0), RHO_MAX)
        c = (1 + rc * rc) / (1 - rc * rc)
        from scipy import stats

        out["p_value"] = float(stats.chi2.sf(chi2 / c, dof / c))
        out["within_noise"] = bool(out["p_value"] >= P_WITHIN_NOISE)
    return out


def inflation(gof: dict, s2_noise: float | None = None) -> float:
    """s²: max(1, χ²/dof) (or the estimated noise variance) times (1+ρ)/(1−ρ) for ρ > 0."""
    base = max(1.0, gof["chi2_dof"]) if s2_noise is None else s2_noise
    rho = min(max(gof["lag1"], 0.0), RHO_MAX)
    return float(base * (1 + rho) / (1 - rho))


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


def wald_interval(x: float, se: float, linear: bool, lo_bound: float) -> list:
    """x ± 1.96 se, back-transformed (exp for log parameters); None for an open end."""
    if not math.isfinite(se):
        return [None, None]
    lo, hi = x - 1.96 * se, x + 1.96 * se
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
        if not self.others:
            x = self.full(xj, self.y)
            r = self.obj(x)
            chi2 = float(r @ r)
        else:
            from scipy.optimize import least_squares

            lo, hi = self.lo[self.others], self.hi[self.others]
            res = least_squares(lambda y: self.obj(self.full(xj, y)), self._start(xj),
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
    target = chi2_min + delta
    inside, step, outside = x_hat, step0, None
    for k in range(PROFILE_STEPS):
        trial = x_hat + sign * step
        if (trial - bound) * sign >= 0:
            trial = bound
        rise = profile(trial) - chi2_min
        if k == 0 and trial != bound and 0.5 * delta <= rise <= 2.0 * delta:
            return x_hat + sign * step * math.sqrt(delta / rise)
        if rise + chi2_min >= target:
            outside = trial
            break
        inside = trial
        if trial == bound:
            break
        step *= 2.0
    if outside is None:
        return None
    for _ in range(PROFILE_BISECT):
        mid = 0.5 * (inside + outside)
        if profile(mid) >= target:
            outside = mid
        else:
            inside = mid
    return 0.5 * (inside + outside)


def profile_interval(profile: Profile, x_hat: float, chi2_min: float, delta: float,
                     step0: float, linear: bool) -> list:
    """The 95 % profile-likelihood interval of one parameter (``None`` for an open end)."""
    ends = []
    for sign, bound in ((-1, profile.lo[profile.j]), (1, profile.hi[profile.j])):
        profile.y = profile.best_found[1][profile.others].copy()
        ends.append(_profile_end(profile, x_hat, chi2_min, delta, step0, sign, bound))
    lo, hi = ends
    if linear:  # the onset's lower bound 0 is physical: reaching it is an answer, not open
        return [lo if lo is not None else float(profile.lo[profile.j]), hi]
    return [None if lo is None else math.exp(lo), None if hi is None else math.exp(hi)]
