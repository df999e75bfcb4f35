r"""Two conditions compared: ``granmix compare --group NAME FILES... --group NAME FILES...``.

Each group (one condition, one or more replicate runs) is fitted on its own: jointly when
it has several series (:mod:`granmix.fit.replicates`), as one series otherwise. The rate law
of the test is the candidate with the lowest QAIC summed over the groups.

The default candidates, in two stages
-------------------------------------
A discrete candidate costs about as much as all four moment cases together (its solver
and its multistart), so by default (series of ``granmix particles``, no ``cases``) compare
first fits the moment model's four integer cases (Table 1) to each group, then the
discrete model only at the (ν, λ) of the moment case of lowest summed QAIC, each series
warm-started from its own moment fit of that (ν, λ) (:func:`_add_case`); all are ranked
together. Where the two models differ at all, they differ at the same (ν, λ) first, and
the rate law the test uses is the best of these five. The other discrete cases are not
fitted, and the notes say so: ``cases`` fits exactly the candidates given.

Same rates? The kinetic covariance's test first
-----------------------------------------------
Where every series carries sigma columns, the lump size is known and the onsets are fixed,
``p_same`` is the test of :mod:`granmix.fit.kinetic_test`: generalised least squares in the
covariance that the kmc model of the finite batch gives a run of the lump (plus the sigma
columns' noise), three nested fits (shared rates, each group's, each series'), the
replicates' scatter as a check of that covariance; and the same with τ alone free to
differ, for "same tau alone?" (``test.kinetic``). The tests below stay beside it:
``test.p_replicates`` is the replicate test's p-value. Its size and power are in that
module's docstring; where it is not run the JSON's ``test.kinetic.why`` says why.

Same rates? A likelihood-ratio test
-----------------------------------
Under H0 the two groups share τ, α and β_eff (every series keeps its own onset and lump):
one joint fit of all series. Under H1 each group has its own: the groups' fits. With σ
given, :math:`\Delta\chi^2 = \chi^2_{H0} - \chi^2_{H1}` is :math:`\chi^2_d` distributed
(d: the shared rate parameters) when the model describes the data within their noise.
Where it does not, or the residuals are correlated, the likelihood is a quasi-likelihood:
:math:`\Delta\chi^2/s^2` is referred to :math:`\chi^2_d`, with the covariance scale of H1,
:math:`s^2 = \max(1, \chi^2_{H1}/\mathrm{dof})(1+\rho)/(1-\rho)`
(:func:`granmix.fit.uncertainty.inflation`), the same correction the standard errors carry.
Where σ comes from the scatter between replicates (below), it is itself an estimate, on
few degrees of freedom ν (at each time, :math:`\sum (K_j-1)` over the pooling window:
26 for three replicates and ±6 times), and the statistic is then referred to the F
distribution, :math:`F = \Delta\chi^2/(d\,s^2) \sim F_{d,\nu}` (:func:`sigma_dof`: the
smallest ν of a quantity whose σ the replicates set). Over 200 same-parameter trials
with AR(1) point noise (``tests/test_compare.py``, the fifth round's size check, the
scale's run-to-run scatter stood in for by 20 times its column) the F form accepted 193
at the 5 % level
(96.5 %), and :math:`\Delta\chi^2/(d s^2)` follows :math:`F_{3,26}` (Kolmogorov-Smirnov
p = 0.99); referred to :math:`\chi^2_d` the same trials gave 186 (93.0 %; KS p = 0.58):
somewhat liberal, though not significantly (binomial P = 0.13 against 95 %).
Without σ, the F test :math:`F = (\Delta\mathrm{RSS}/d)/(\mathrm{RSS}_{H1}/\mathrm{dof})`.

Replicates as the unit. Those tests count every point as evidence. A finite batch is not
a curve plus point noise: one run of a 400-tracer lump breaks, erodes and re-attaches at
its own moments, and its deviation from the ensemble mean persists over the whole series
(:mod:`granmix.fit.kinetic`), as if each run had rates of its own. Then two groups differ
by more than the points' noise allows even at the same rates: with the kinetic scatter of
one kmc run of 400 tracers per replicate (``tests/test_compare.py``), the F form above
accepted same-parameter groups in only 109 of 200 trials (54.5 %). So where the groups have
replicates, the difference between the groups is measured against the differences between
the replicates of one group, as in a one-way analysis of variance with the run as the
unit: :math:`\Delta\chi^2_w = \sum_g [\chi^2(\text{group } g\text{ joint}) - \sum_{k
\in g} \chi^2(\text{series } k \text{ alone})]` on :math:`\nu_w = \sum_g d_g(n_g - 1)`
degrees of freedom (d_g rate parameters, n_g series), and

.. math::

    F = \frac{\Delta\chi^2/d}{\Delta\chi^2_w/\nu_w} \sim F_{d,\nu_w}.

With independent Gaussian point noise both Δχ² are χ² variables times the same scale,
which cancels (whatever σ, ρ or s² are); run-to-run differences in the rates inflate both
alike. ``p_same`` is this test's p-value where ν_w > 0 (the points' test is kept as
``p_points`` in the JSON), else the points' test's.

The directions of the scatter (sphericity). F(d, ν_w) holds when the run-to-run scatter
weighs the d rate directions alike. It does not: to first order every Δχ² is a sum over
the d directions of :math:`\lambda_j` times a χ² term (1 degree of freedom per direction
in Δχ², n_g − 1 per group in Δχ²_w), with the same weights λ_j in both, the variances of
the replicates' deviations along the directions in the χ² metric. One 400-tracer run's
kinetic deviation lies mostly along one direction (the Gram matrix below has eigenvalues
such as 146, 12, 6 and 2), and then F behaves like F(1, ν_w/d): F(3, 12)'s 95 % point is
exceeded in 13 % of trials (the linear model, ``tests/test_compare.py``). This is the
sphericity problem of repeated-measures analysis of variance, and its standard answer is
Box's (1954) approximation as Greenhouse and Geisser (1959) estimate it: refer F to
:math:`F(\varepsilon d, \varepsilon\nu_w)`, with
:math:`\varepsilon = (\sum\lambda_j)^2/(d\sum\lambda_j^2)` in [1/d, 1]. ε is estimated
from the replicates' own deviations (:func:`sphericity`): each series' weighted residuals
under its group's joint fit minus those under its own fit, :math:`v_k \approx J\delta_k`
(:func:`deviations`), whose Gram matrix :math:`G_{kl} = v_k\cdot v_l` has the nonzero
eigenvalues of :math:`\sum_k J\delta_k\delta_k^T J^T`, so that
:math:`\hat\varepsilon = (\mathrm{tr}\,G)^2/(d\,\mathrm{tr}\,G^2)`. In the linear Gaussian
model this gives sizes of 4.7-5.3 % where the nominal F gives 10-13 %; where the scatter is
spherical it is conservative (1.8 % at 3 + 3 runs), as the Greenhouse-Geisser estimate is
known to be. The JSON's ``test`` holds ``epsilon``, ``within_eigenvalues`` and the
uncorrected ``p_nominal``.

One σ for both groups. The second cause of a liberal test was the noise itself: where σ
comes from each group's own replicates, at each time, a group whose runs happen to agree
gets a small σ, and in its own units its curve then lies far from the other group's while
its within-group Δχ²_w stays as large as ever (it measures its scatter in units of that
same scatter). With σ from the sigma columns (fixed) the same trials accepted 59 of the
first 60. So the test's metric must not adapt to either group's runs: σ is the replicates'
scatter pooled over every time and both groups, one value per quantity (at least each
point's sigma column; :func:`_noise_from_replicates`), the pooled variance of a one-way
analysis of variance. Of the metrics tried on the size trials (3 + 3 runs, below): each
group's own σ(t) accepted 171 of 200 (85.5 %, ε-corrected), one σ(t) pooled over the
groups at each time 122 of 133 (91.7 %; power 0.44 at a τ ratio of 1.3), one σ per
quantity the numbers below.

Size and power (``tests/test_compare.py``, slow): two groups of 3 replicates of case 0:0
(τ 0.005 s, α 10, β_eff 0.05, S and scale at 60 times over 4 s), each the moment curve plus
one kmc run's deviation from the mean of 400 runs of a 400-tracer lump plus the drum's
AR(1) noise: p ≥ 0.05 in 188 of 200 same-parameter trials (94 %, binomial P = 0.30
against 95 %; without the ε correction 179, P = 0.001), and in 95 of 100 with 5 + 5
replicates. Power at a τ ratio of 1.3: 31 of 100 trials with 3 + 3, 45 of 100 with 5 + 5.
The bound: an oracle that
knows α, β_eff and each replicate's covariance (kinetic, from 2000 kmc runs, plus the AR(1)
noise) estimates ln τ by generalised least squares with a standard error of 0.121 per
replicate on S and scale (0.171 on S alone); its z-test of 3 + 3 replicates has power 0.77
(1539/2000 simulated trials) at a ratio of 1.3, and 0.93 with 5 + 5. So 80 % at 3 + 3 is out
of reach of any test in this design; compare reaches 31 of 40 with 8 + 8. At case 0:1
(the example drum's point, ``tests/test_compare.py::D01``) the size was 186 of 200 and
the power 13 of 100, though the oracle would reach 0.85: α is barely identified there, and
the test spends degrees of freedom on it. The τ ratio's own t test (``p_equal`` of
:func:`replicate_ratio`, printed as "same tau alone?") found 49 of 100 there, at a size of
10 in 200.

Fitted onsets: ε at its lower bound. With each series' onset fitted (the default for
``granmix particles`` series) the estimated ε̂ falls short: the same trials accepted only
176 of 200 (88 %, binomial P = 7e-5). Two reasons were found. Each series' own onset
column is projected out of its deviation :math:`v_k`, and the onsets differ, so the
:math:`v_k` no longer lie in one d-dimensional space: the Gram matrix has five or six
nonzero eigenvalues instead of at most d, and ε̂ (median 0.70 against 0.52 with the
onsets fixed) counts directions that are not rate directions (keeping only its d largest
eigenvalues gave the same 176). And the fits with onsets stop in local minima: the fitted
onsets gather at the sampling times (multiples of 0.0678 s) and at the bound 0, where χ²
as a function of an onset has a kink (the curve starts there), and in 24 of the 200
trials the shared-rates fit had a lower χ² than the groups' own fits (by 23 in one), which
cannot both be optima, so the linear theory behind ε does not hold. So with fitted onsets
the test takes the conservative Greenhouse-Geisser lower bound :math:`\varepsilon = 1/d`,
F referred to :math:`F(1, \nu_w/d)`, which holds whatever the directions' weights: it
accepted 192 of 200 same-rate trials (96 %, binomial P = 0.79), and its power at a τ ratio
of 1.3 (3 + 3) is 14 of 50 trials (28 %; 21 with ε̂, at its liberal size). ε̂ is kept
in the JSON as ``epsilon_estimate``.

The noise: the scatter between replicates
-----------------------------------------
The ``sigma_*`` columns of ``granmix particles`` measure one configuration's sampling
noise; a replicate run (another packing, another lump) scatters more, the scale of
segregation most (the example drums' replicates scatter 18-22 times their σ_scale, which is
about 4e-4 at 400 tracers): weighted by the columns, any difference between two groups'
runs looks like a difference of rates. So where every group has two or more series
(``noise="replicates"``, the default), each group's series are first aligned on its
first series by :func:`superposition_shifts` (skipped when the onset is not fitted): the
shift that best superposes the isotonic curves, which under shared rates is the difference
of the fitted onsets, found without a rate law and without a first fit. At each time of
its first series the sample variance over the replicates, :math:`s_t^2` on
:math:`K_t - 1` degrees of freedom, is summed: σ of a quantity is
:math:`\sqrt{\sum (K_t-1)s_t^2 / \sum (K_t-1)}` over every time of both groups ("one σ for
both groups" above), and every point's σ is the larger of it and its sigma column. Each
group's own scatter, pooled over a moving window of :math:`\pm h` times
(:func:`replicate_sigma`, h = :data:`WINDOW_FRACTION` of the times, at least
:data:`MIN_HALF_WINDOW`), is reported beside the columns'. The groups are fitted with that
σ: the test, the ratios and the groups' fits all use it, the same under both hypotheses.
``noise="columns"`` keeps the columns. The report says which.

Ratios and mixing times
-----------------------
The ratios τ, α, β_eff of the first group over the second have 95 % intervals
:math:`\exp(\ln r \pm 1.96\sqrt{se_1^2 + se_2^2})` from the groups' independent fits
(standard errors of ln p) where a group has one series. With replicates in both, the run is
the unit (:func:`replicate_ratio`): :math:`\exp(\ln r \pm t_{0.975,\nu}\, s\sqrt{1/n_1 +
1/n_2})`, :math:`s^2` the scatter of the single fits' ln values about their group's joint
value on :math:`\nu = \sum (n_g - 1)`. On the 200 size trials (3 + 3) the standard errors'
interval covered the true ratio 1 of τ in 198 of 199 trials, of α in only 121 of 134 and of
β_eff in 115 of 134 where both groups identify them (binomial P = 0.017 and 4e-5 against
95 %); the replicates' covered 197/199, 133/134 and 131/134, at ln-widths for α and β_eff
of about 18 instead of 2.8 (three runs barely identify them). The model-free mixing
times :math:`t_{50}` and :math:`t_{90}`, where S first reaches 0.5 and 0.9, are read
from the isotonic
(non-decreasing) regression of all the group's measured S on t, interpolated linearly. With
one series their 95 % intervals are the 2.5 and 97.5 percentiles over bootstrap resamples of
its points (:data:`N_BOOTSTRAP`, seeded). That bootstrap leaves out how much one run's
kinetics scatter: on the size trials it covered the true t50 in 148 of 200 groups (74 %)
and t90 in 124 of 196 (63 %). So with replicates the run is the unit again
(:func:`replicate_interval`): :math:`t\,\exp(\pm t_{0.975,n-1}\,s/\sqrt{n})`, s the sd of
the logs of the n series' own crossing times, which covered t50 in 196 of 200 (98 %) and
t90 in 174 of 187 (93 %; binomial P = 0.15 against 95 %); their difference takes Welch's
t (:func:`difference_interval`), which covered 0 in 98 of 100 and 83 of 87 trials. A time
that S does not reach is ``null``, and an interval is open where a series does not reach
the level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ..errors import ParameterError
from . import uncertainty as unc
from .data import with_sigma

#: Bootstrap resamples of the mixing times.
N_BOOTSTRAP = 400
#: The model-free mixing times: the level of S each marks.
MIXING_LEVELS = {"t50": 0.5, "t90": 0.9}
#: The rate parameters compared.
RATE_PARAMETERS = ("tau", "alpha", "beta_eff")
#: Where compare's σ comes from: the scatter between replicates (at least the sigma
#: columns), or the sigma columns alone (module docstring).
NOISE_SOURCES = ("replicates", "columns")
#: The power of p_same at a tau ratio of 1.3 (3 + 3 simulated 400-tracer runs, 0:0) with
#: each series' onset fitted, where ε is its lower bound 1/d (module docstring).
POWER_ONSETS_FITTED = "28 %"
#: The power of the kinetic covariance's p_same at a tau ratio of 1.3 (3 + 3 simulated
#: 400-tracer runs, cases 0:0 and 0:1, the drum's measurement noise and a tenth of it;
#: tenth round, module docstring of granmix.fit.kinetic_test).
KINETIC_POWER = "44-64 %"
#: Why the kinetic covariance's test is not run where each series' onset is fitted.
KINETIC_ONSETS_FITTED = (
    "needs fixed onsets (--onset, e.g. 0): with each series' onset fitted an onset fitted "
    "late reads as a large difference (README, granmix.fit.kinetic_test)")
#: Half-width of the window over which the replicates' variance is pooled, as a fraction
#: of the number of times (at least :data:`MIN_HALF_WINDOW` times each side).
WINDOW_FRACTION = 0.1
MIN_HALF_WINDOW = 5


def _window_sum(v: np.ndarray, h: int) -> np.ndarray:
    """Sum of v over the window i-h..i+h at each i (clipped at the ends)."""
    c = np.concatenate([[0.0], np.cumsum(v)])
    i = np.arange(v.size)
    return c[np.minimum(i + h + 1, v.size)] - c[np.maximum(i - h, 0)]


def _rms(v) -> float | None:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else None


def replicate_sigma(series_list, onsets=None) -> tuple[list, dict]:
    """σ of every point from the scatter between the replicates ``series_list``, at least
    the sigma columns (module docstring).

    ``onsets``: each series' fitted onset, in the order of ``series_list`` (the shifts that
    align the series; None: no shift). Returns, per series, ``{quantity: σ}`` (None
    for a quantity the replicates cannot estimate: no shared times), and per quantity the
    summary ``{replicate_sd, sigma_columns_rms, ratio, sigma_used_rms,
    from_replicates, half_window, points, dof}`` (sd and σ as root-mean-squares over the
    points; ``from_replicates``: the fraction of points whose σ is the replicates';
    ``dof``: the median over the points of the pooled variance's degrees of freedom,
    :math:`\\sum (K_j - 1)` over the window).
    """
    from .replicates import _nearest

    onsets = [0.0] * len(series_list) if onsets is None else [float(v) for v in onsets]
    if len(onsets) != len(series_list):
        raise ParameterError(f"give one onset per series: {len(onsets)} for "
                             f"{len(series_list)} series")
    shift = [v - onsets[0] for v in onsets]
    t_ref = series_list[0].t
    h = max(MIN_HALF_WINDOW, round(WINDOW_FRACTION * t_ref.size))
    sigmas: list[dict] = [{} for _ in series_list]
    summary = {}
    for i, q in enumerate(series_list[0].quantities):
        y = np.full((len(series_list), t_ref.size), np.nan)
        for k, s in enumerate(series_list):
            j, inside = _nearest(s.t - shift[k], t_ref)
            y[k, inside] = s.channels[i].measured[j[inside]]
        ok = np.isfinite(y)
        k_t = ok.sum(axis=0)
        mean = np.where(ok, y, 0.0).sum(axis=0) / np.maximum(k_t, 1)
        ss = np.where(ok, (y - mean) ** 2, 0.0).sum(axis=0)
        df = np.maximum(k_t - 1, 0).astype(float)
        num, den = _window_sum(ss, h), _window_sum(df, h)
        have = den > 0
        if not np.any(have):
            summary[q] = {"replicate_sd": None, "note": "the replicates share no times"}
            for d in sigmas:
                d[q] = None
            continue
        idx = np.arange(t_ref.size)
        var = np.interp(idx, idx[have], num[have] / den[have])
        sd_ref = np.sqrt(var)
        used_all, col_all, rep_all = [], [], []
        for k, s in enumerate(series_list):
            rep = np.interp(s.t - shift[k], t_ref, sd_ref)
            col = s.channels[i].sigma
            used = rep if col is None else np.maximum(rep, col)
            sigmas[k][q] = used
            used_all.append(used)
            rep_all.append(rep)
            col_all.append(col if col is not None else np.full_like(rep, np.nan))
        rep_c, col_c = np.concatenate(rep_all), np.concatenate(col_all)
        rep_rms, col_rms = _rms(rep_c), _rms(col_c)
        summary[q] = {
            "replicate_sd": rep_rms, "sigma_columns_rms": col_rms,
            "ratio": rep_rms / col_rms if col_rms else None,
            "sigma_used_rms": _rms(np.concatenate(used_all)),
            "from_replicates": float(np.mean(~(rep_c <= col_c))),
            "half_window": int(h), "points": int(np.count_nonzero(df)),
            "dof": float(np.median(den[have])), "sum_squares": float(ss.sum()),
            "dof_all": float(df.sum())}
    return sigmas, summary


def _decreasing_curve(series):
    """The isotonic (non-increasing) regression of the first quantity's fitted variable z
    (1 − S for S, the scale itself) on t, as a function of t (flat beyond the ends)."""
    from scipy.optimize import isotonic_regression

    order = np.argsort(series.t, kind="stable")
    t = series.t[order]
    z = isotonic_regression(series.channels[0].z[order], increasing=False).x
    return t, z


def superposition_shifts(series_list) -> list[float]:
    """How much later each replicate runs than the first: the shift δ_k that best superposes
    its curve on the first's, ``min_δ mean_t (z_k(t + δ) − z_1(t))²`` over the first
    series' times (z: each series' isotonic curve of its first quantity, points where both
    are measured), on a grid of a quarter sampling interval over ±half the time span.

    Under shared rates the fitted onsets differ by just these shifts (the same curve,
    delayed), so the replicates are aligned without a rate law and without a first fit.
    The first series' shift is 0.
    """
    t_ref, z_ref = _decreasing_curve(series_list[0])
    dt = float(np.median(np.diff(t_ref))) if t_ref.size > 1 else 0.0
    span = float(t_ref[-1] - t_ref[0])
    if dt <= 0 or span <= 0:
        return [0.0] * len(series_list)
    grid = np.arange(-0.5 * span, 0.5 * span + 0.125 * dt, 0.25 * dt)
    out = [0.0]
    for s in series_list[1:]:
        tk, zk = _decreasing_curve(s)
        cost = np.full(grid.size, np.inf)
        for i, d in enumerate(grid):
            inside = (t_ref + d >= tk[0]) & (t_ref + d <= tk[-1])
            if 2 * np.count_nonzero(inside) >= t_ref.size:  # at least half the times
                r = np.interp(t_ref[inside] + d, tk, zk) - z_ref[inside]
                cost[i] = float(np.mean(r * r))
        out.append(float(grid[np.argmin(cost)]) if np.isfinite(cost).any() else 0.0)
    return out


def crossing_time(t: np.ndarray, S: np.ndarray, level: float) -> float | None:
    """Where the isotonic regression of S on t first reaches ``level`` (linear between the
    fitted points), or None."""
    from scipy.optimize import isotonic_regression

    order = np.argsort(t, kind="stable")
    t, S = t[order], S[order]
    fitted = isotonic_regression(S).x
    above = np.nonzero(fitted >= level)[0]
    if above.size == 0:
        return None
    j = int(above[0])
    if j == 0 or fitted[j] == fitted[j - 1]:
        return float(t[j])
    w = (level - fitted[j - 1]) / (fitted[j] - fitted[j - 1])
    return float(t[j - 1] + w * (t[j] - t[j - 1]))


def mixing_times(series_list, *, n_boot: int = N_BOOTSTRAP, seed: int = 0
                 ) -> tuple[dict, dict]:
    """t50 and t90 of one group, ``{name: {value, ci95, ...}}``, and the bootstrap draws of
    each (NaN where a resample does not reach the level), see the module docstring: with
    two or more series the interval takes the replicates as the unit
    (:func:`replicate_interval`), with one it is the bootstrap of its points."""
    ch = [next((c for c in s.channels if c.quantity in ("S", "intensity")), None)
          for s in series_list]
    if any(c is None for c in ch):
        return ({name: {"value": None, "ci95": [None, None],
                        "note": "S (or the intensity) not measured"} for name in MIXING_LEVELS},
                {})
    t = [s.t for s in series_list]
    S = [1.0 - c.z for c in ch]  # S from z = 1 - S (the intensity's z is 1 - S too)
    rng = np.random.default_rng(seed)
    draws = [[rng.integers(0, ti.size, ti.size) for ti in t] for _ in range(n_boot)]
    out, boots = {}, {}
    for name, level in MIXING_LEVELS.items():
        value = crossing_time(np.concatenate(t), np.concatenate(S), level)
        b = []
        for idx in draws:
            v = crossing_time(np.concatenate([ti[i] for ti, i in zip(t, idx, strict=True)]),
                              np.concatenate([si[i] for si, i in zip(S, idx, strict=True)]),
                              level)
            b.append(math.nan if v is None else v)
        boots[name] = np.array(b)
        reached = boots[name][np.isfinite(boots[name])]
        if value is None or reached.size < 0.95 * n_boot:
            ci = [None, None]
        else:
            ci = [float(np.percentile(reached, 2.5)), float(np.percentile(reached, 97.5))]
        out[name] = {"value": value, "ci95": ci, "bootstrap": int(n_boot),
                     "interval": "bootstrap of the points"}
        if len(series_list) > 1:
            each = [crossing_time(ti, si, level) for ti, si in zip(t, S, strict=True)]
            out[name].update(replicate_interval(value, each))
    return out, boots


def replicate_interval(value, each) -> dict:
    r"""The 95 % interval of a group's mixing time ``value`` with the replicates as the
    unit, on the log scale (a time is positive): :math:`value\,\exp(\pm t_{0.975, n-1}\,
    s/\sqrt{n})`, s the sd of the logs of the n series' own times ``each`` (module
    docstring); open where a series does not reach the level."""
    n = len(each)
    out = {"value": value, "interval": f"replicates: t on {n - 1} df",
           "per_series": list(each)}
    if value is None or any(v is None or v <= 0 for v in each):
        return dict(out, ci95=[None, None])
    se = float(np.std(np.log(each), ddof=1)) / math.sqrt(n)
    f = math.exp(float(stats.t.ppf(0.975, n - 1)) * se)
    return dict(out, ci95=[value / f, value * f], se=value * se, df=n - 1)


def _spread(m: dict, boot):
    """(se, df) of a group's mixing time: the replicates' (df n − 1) or, for one series,
    the sd of its bootstrap (df inf); None where its interval is open."""
    if None in m["ci95"]:
        return None
    if "se" in m:
        return m["se"], m["df"]
    if boot is None:
        return None
    return float(np.nanstd(boot, ddof=1)), math.inf


def difference_interval(ma: dict, mb: dict, boot_a, boot_b) -> list:
    """The 95 % interval of t(first) − t(second): the percentiles of the bootstraps'
    differences where neither group has replicates, else Welch's t on the groups' standard
    errors (a group of one series: its bootstrap's sd on infinite df); open where either
    group's interval is."""
    if "per_series" not in ma and "per_series" not in mb:
        if None in ma["ci95"] + mb["ci95"]:
            return [None, None]
        dd = boot_a - boot_b
        dd = dd[np.isfinite(dd)]
        return [float(np.percentile(dd, 2.5)), float(np.percentile(dd, 97.5))]
    sa, sb = _spread(ma, boot_a), _spread(mb, boot_b)
    if sa is None or sb is None:
        return [None, None]
    va, vb = sa[0] ** 2, sb[0] ** 2
    df = (va + vb) ** 2 / (va * va / sa[1] + vb * vb / sb[1]) if va + vb > 0 else 1.0
    half = float(stats.t.ppf(0.975, df)) * math.sqrt(va + vb)
    d = ma["value"] - mb["value"]
    return [d - half, d + half]


def _ratio(e1, e2, singles=None) -> dict:
    """The ratio of a rate parameter, first group over second, with its 95 % interval: from
    the replicates' scatter where both groups have two or more (:func:`replicate_ratio`;
    ``singles``: per group, the single fits' values of the parameter), else from the
    groups' standard errors; none where a group does not identify it."""
    if e1 is None or e2 is None:
        return {"value": None, "ci95": [None, None], "note": "not fitted in both groups"}
    value = e1.value / e2.value
    s1, s2 = e1.stderr / e1.value, e2.stderr / e2.value
    if not (e1.identified and e2.identified and math.isfinite(s1) and math.isfinite(s2)):
        return {"value": value, "ci95": [None, None],
                "note": "not identified in both groups"}
    if singles is not None and min(len(v) for v in singles) >= 2:
        return replicate_ratio(e1.value, e2.value, singles)
    se = math.sqrt(s1 * s1 + s2 * s2)
    ci = unc.wald_interval(math.log(value), se, False, 0.0)
    return {"value": value, "ci95": ci, "interval": "standard errors of the groups' fits"}


def replicate_ratio(v1: float, v2: float, singles) -> dict:
    r"""The ratio v1/v2 of two groups' joint-fit values with its 95 % interval from the
    replicates as the unit: :math:`\exp(\ln r \pm t_{0.975,\nu}\, s
    \sqrt{1/n_1 + 1/n_2})`, :math:`s^2` the scatter of the single fits' ln values about
    their group's joint-fit value, on :math:`\nu = \sum_g (n_g - 1)` degrees of freedom
    (module docstring); ``p_equal`` is the two-sided t test of ln r = 0, the interval's own
    test of "the same value"."""
    centre = [math.log(v1), math.log(v2)]
    ss = sum(float(np.sum((np.log(np.asarray(v, dtype=float)) - c) ** 2))
             for v, c in zip(singles, centre, strict=True))
    nu = sum(len(v) - 1 for v in singles)
    se = math.sqrt(ss / nu * sum(1.0 / len(v) for v in singles))
    half = float(stats.t.ppf(0.975, nu)) * se
    ln_r = centre[0] - centre[1]
    p_equal = float(2.0 * stats.t.sf(abs(ln_r) / se, nu)) if se > 0 else None
    return {"value": v1 / v2, "ci95": [math.exp(ln_r - half), math.exp(ln_r + half)],
            "interval": f"replicates: t on {nu} df", "se_log": se, "df": nu,
            "p_equal": p_equal}


def sigma_dof(noise: dict) -> float | None:
    """The degrees of freedom of the estimated σ: the smallest ``dof`` of a quantity whose
    σ the replicates set at most points (:func:`replicate_sigma`), in any group; None
    where the columns set σ (it is then taken as known)."""
    if noise.get("source") != "replicates":
        return None
    dofs = [n["dof"] for qs in noise["groups"].values() for n in qs.values()
            if n.get("replicate_sd") is not None and n["from_replicates"] > 0.5]
    return min(dofs) if dofs else None


def within_groups(h1_fits, singles) -> tuple[float, int]:
    """Δχ² between each group's joint fit and its replicates' single fits, summed over the
    groups, and its degrees of freedom Σ_g d (n_g − 1): how far the replicates of one
    condition differ in their rates (module docstring, "replicates as the unit")."""
    delta, dof = 0.0, 0
    for joint, ind in zip(h1_fits, singles, strict=True):
        if len(ind) < 2:
            continue
        d = len([n for n in joint.params if n in RATE_PARAMETERS])
        delta += max(joint.gof["chi2"] - sum(f.gof["chi2"] for f in ind), 0.0)
        dof += d * (len(ind) - 1)
    return delta, dof


def deviations(h1_fits, singles, series) -> list[tuple[np.ndarray, dict]] | None:
    """Each replicate's weighted residuals under its group's joint fit minus those under
    its own fit, ``(t, {quantity: v})`` per series of the groups with replicates: the
    change of its fitted curve when the group's rates are imposed, whose squared norm is
    its share of the within-group Δχ² (exactly so for a model linear in its parameters);
    None where the fits' residuals are not one per point of each series."""
    out = []
    for joint, ind, members in zip(h1_fits, singles, series, strict=True):
        if len(ind) < 2:
            continue
        start = np.cumsum([0] + [s.t.size for s in members])
        for k, (f, s) in enumerate(zip(ind, members, strict=True)):
            v = {}
            for q, r in f.residuals.items():
                rj = joint.residuals.get(q)
                if rj is None or rj.size != start[-1] or r.size != s.t.size:
                    return None  # not one residual per point and series: no estimate
                v[q] = rj[start[k]:start[k + 1]] - r
            out.append((s.t, v))
    return out


def _inner(a, b) -> float:
    """Σ over quantities and a's times within b's time range of a(t) b(t), b interpolated."""
    (ta, va), (tb, vb) = a, b
    inside = (ta >= tb.min()) & (ta <= tb.max())
    return float(sum(np.dot(va[q][inside], np.interp(ta[inside], tb, vb[q])) for q in va
                     if q in vb))


def sphericity(vectors, d: int) -> tuple[float, np.ndarray]:
    r"""The Greenhouse-Geisser :math:`\hat\varepsilon` of the within-group deviations
    ``vectors`` (:func:`deviations`) over ``d`` rate directions, and the eigenvalues of their
    Gram matrix G (module docstring, "the directions of the scatter"):
    :math:`\hat\varepsilon = (\mathrm{tr}\,G)^2 / (d\,\mathrm{tr}\,G^2)`, clipped to
    [1/d, 1]. The inner product of two series on different times is the mean of each read
    at the other's times (interpolated, within the other's range)."""
    n = len(vectors)
    G = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            G[i, j] = G[j, i] = (_inner(vectors[i], vectors[j]) if i == j else
                                 0.5 * (_inner(vectors[i], vectors[j])
                                        + _inner(vectors[j], vectors[i])))
    lam = np.clip(np.linalg.eigvalsh(G)[::-1], 0.0, None)
    tr2 = float(np.sum(lam * lam))
    if d <= 0 or tr2 <= 0:
        return 1.0, lam
    eps = float(np.sum(lam)) ** 2 / (d * tr2)
    return min(max(eps, 1.0 / d), 1.0), lam


def same_rates_test(h0, h1_fits, has_sigma: bool, nu: float | None = None,
                    singles=None, series=None, onsets_fitted: bool = False) -> dict:
    """The likelihood-ratio (quasi-likelihood) test of H0: the same rates (module doc);
    ``nu``: the degrees of freedom of an estimated σ (:func:`sigma_dof`), for the F form;
    ``singles``: each group's single-series fits of the case, for the test with the
    replicates as the unit (used where the groups have replicates); ``series``: each
    group's series, for that test's sphericity correction (None: F on the nominal df);
    ``onsets_fitted``: each series' onset is fitted, and ε is then the Greenhouse-Geisser
    lower bound 1/d (module docstring, "fitted onsets"), its estimate kept as
    ``epsilon_estimate``."""
    chi2_1 = sum(f.gof["chi2"] for f in h1_fits)
    dof_1 = sum(f.gof["dof"] for f in h1_fits)
    k1 = sum(len([n for n in f.params if n in RATE_PARAMETERS]) for f in h1_fits)
    d = k1 - len([n for n in h0.params if n in RATE_PARAMETERS])
    chi2_0 = h0.gof["chi2"]
    delta = max(chi2_0 - chi2_1, 0.0)
    n_all = sum(f.criteria.n_points for f in h1_fits)
    rho = sum(f.gof["lag1"] * f.criteria.n_points for f in h1_fits) / n_all
    out = {"chi2_same": chi2_0, "chi2_separate": chi2_1, "delta_chi2": delta, "df": d,
           "dof_separate": dof_1}
    if d <= 0:
        return dict(out, p_same=None, test="none: no shared rate parameter")
    w, dof_w = within_groups(h1_fits, singles) if singles is not None else (0.0, 0)
    if dof_w > 0 and w > 0:
        F = (delta / d) / (w / dof_w)
        vectors = None if series is None else deviations(h1_fits, singles, series)
        eps, lam = (1.0, None) if vectors is None else sphericity(vectors, d)
        out["epsilon_estimate"] = eps
        kind = f"sphericity epsilon {eps:.3g}"
        if onsets_fitted and d > 1:
            eps, kind = 1.0 / d, f"the onsets fitted: epsilon at its lower bound 1/{d}"
        elif d == 1:
            kind = "one rate parameter: no sphericity correction"
        df1, df2 = eps * d, eps * dof_w
        out.update(p_same=float(stats.f.sf(F, df1, df2)), F=F, delta_chi2_within=w,
                   df_within=dof_w, epsilon=eps, p_nominal=float(stats.f.sf(F, d, dof_w)),
                   test=f"replicates as the unit: F = (delta chi2/{d})/(within-group delta "
                        f"chi2/{dof_w}) on ({df1:.3g}, {df2:.3g}) df, {kind}")
        if lam is not None:
            out["within_eigenvalues"] = [float(v) for v in lam]
        out["p_points"] = _points_test(delta, d, chi2_1, dof_1, rho, has_sigma, nu)["p_same"]
        return out
    return dict(out, **_points_test(delta, d, chi2_1, dof_1, rho, has_sigma, nu))


def _points_test(delta, d, chi2_1, dof_1, rho, has_sigma, nu) -> dict:
    """Δχ² referred to the points' noise: the F form with an estimated σ, the
    quasi-likelihood χ² with σ given, the F test without σ (module docstring)."""
    out: dict = {}
    if has_sigma and nu is not None:
        s2 = unc.inflation({"chi2_dof": chi2_1 / dof_1, "lag1": rho})
        F = delta / (d * s2)
        out.update(p_same=float(stats.f.sf(F, d, nu)), scale=s2, F=F, sigma_dof=nu,
                   test=f"likelihood ratio, F form: delta chi2/(df s2) on ({d}, {nu:.3g}) df, "
                        "the second the replicate sigma's")
    elif has_sigma:
        s2 = unc.inflation({"chi2_dof": chi2_1 / dof_1, "lag1": rho})
        out.update(p_same=float(stats.chi2.sf(delta / s2, d)), scale=s2,
                   test="likelihood ratio, chi2 scaled by the covariance scale s2")
    else:
        F = (delta / d) / (chi2_1 / dof_1)
        out.update(p_same=float(stats.f.sf(F, d, dof_1)), F=F, test="F test (no sigma)")
    return out


@dataclass
class CompareReport:
    """Both groups' fits, the joint fit under H0, the test, ratios and mixing times."""

    names: list
    groups: dict
    case: str
    joint: object
    test: dict
    ratios: dict
    mixing: dict
    boots: dict = field(default_factory=dict, repr=False)
    notes: list = field(default_factory=list)
    user_warnings: list = field(default_factory=list)
    #: Where the σ came from (``source``: "replicates" or "columns") and, for replicates,
    #: each group's :func:`replicate_sigma` summary.
    noise: dict = field(default_factory=dict)

    @property
    def p_same(self):
        return self.test.get("p_same")

    @property
    def p_same_text(self) -> str:
        """``p_same = 0.42``, ``p_same < 1e-6`` or ``p_same = n/a``."""
        p = self.p_same
        if p is None:
            return "p_same = n/a"
        return "p_same < 1e-6" if p < 1e-6 else f"p_same = {p:.3g}"

    def group_fit(self, name):
        """The fit of the compared case in group ``name``."""
        return next(c for c in self.groups[name].cases if c.label == self.case)

    def to_dict(self) -> dict:
        a, b = self.names
        return {
            "groups_order": self.names, "case": self.case,
            "p_same": self.p_same, "test": self.test, "noise": self.noise,
            "ratios": self.ratios, "ratio_of": f"{a} / {b}",
            "mixing_times": {name: {g: self.mixing[g][name] for g in self.names}
                             for name in MIXING_LEVELS},
            "mixing_time_differences": self.differences(),
            "joint": {"params": {k: v.to_dict() for k, v in self.joint.params.items()},
                      "chi2": self.joint.gof["chi2"], "dof": self.joint.gof["dof"]},
            "groups": {g: self.groups[g].to_dict() for g in self.names},
            "notes": self.notes, "warnings": self.user_warnings,
        }

    def differences(self) -> dict:
        """t(first) − t(second) for t50 and t90, with the interval of
        :func:`difference_interval`."""
        a, b = self.names
        out = {}
        for name in MIXING_LEVELS:
            ma, mb = self.mixing[a][name], self.mixing[b][name]
            if ma["value"] is None or mb["value"] is None:
                out[name] = {"value": None, "ci95": [None, None]}
                continue
            ci = difference_interval(ma, mb, self.boots[a].get(name), self.boots[b].get(name))
            out[name] = {"value": ma["value"] - mb["value"], "ci95": ci}
        return out

    def to_text(self) -> str:
        a, b = self.names
        lines = [f"granmix compare: {a} ({len(self.groups[a].members or [0])} series) vs "
                 f"{b} ({len(self.groups[b].members or [0])} series); case {self.case}"]
        lines += _test_lines(self.test, self.p_same_text, self.ratios.get("tau", {}))
        if self.noise:
            lines.append(_noise_text(self.noise))
        lines.append("")
        head = ["quantity", a, b, f"{a} / {b} [95 %]"]
        rows = []
        for name in RATE_PARAMETERS:
            ea = self.group_fit(a).params.get(name)
            eb = self.group_fit(b).params.get(name)
            r = self.ratios[name]
            rows.append([name, _est(ea), _est(eb), _ratio_text(r)])
        diffs = self.differences()
        for name in MIXING_LEVELS:
            ma, mb = self.mixing[a][name], self.mixing[b][name]
            d = diffs[name]
            rows.append([f"{name} (model-free)", _mt(ma), _mt(mb),
                         "difference " + ("n/a" if d["value"] is None else
                                          f"{d['value']:.4g} [{_end(d['ci95'][0])}, "
                                          f"{_end(d['ci95'][1])}]")])
        widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(head))]
        lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)))
        lines.append("  ".join("-" * w for w in widths))
        lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip()
                  for r in rows]
        lines.append("")
        for g in self.names:
            lines.append(f"{g}: verdict: {self.groups[g].verdict}")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines) + "\n"


def _p_text(p) -> str:
    return "n/a" if p is None else ("< 1e-6" if p < 1e-6 else f"= {p:.3g}")


def _scale_text(rates: dict) -> str:
    """How the kinetic test's T is referred: to F with the replicates' scatter, or χ²."""
    if rates.get("c_hat") is None:
        return f"referred to {rates['reference']}: no replicates to check the covariance"
    return (f"the replicates scatter {rates['c_hat']:.3g} times the model's variance on "
            f"{rates['df_within']} df: referred to {rates['reference']}")


def _scatter_point_lines(point: dict | None) -> list[str]:
    """The kinetic test's line on a direction the mean curves leave free
    (:func:`granmix.fit.kinetic_test.scatter_point`), if it searched one."""
    if not point:
        return []
    names = [n for n, w in point["direction"].items() if abs(w) > 0.1]
    moved = ", ".join(f"{n} {point['from'][n]:.3g} -> {point['to'][n]:.3g}" for n in names)
    what = (f"{names[0]} (its fit moves it freely)" if len(names) == 1 else
            f"{' and '.join(names)} together (their fit moves them freely)")
    return [f"  the curves do not fix {what}; the covariance is taken where the kmc scatter "
            f"fits the replicates' best along that line: {moved}"]


def _test_lines(test: dict, p_same_text: str, tau: dict) -> list[str]:
    """The table's lines on the tests: same rates, and same τ alone."""
    kin = test.get("kinetic") or {}
    rates, tau_k = kin.get("rates") or {}, kin.get("tau") or {}
    if kin.get("p_kinetic") is not None:
        out = [f"same rates? {p_same_text} (the finite batch's kinetic covariance, "
               f"{kin['runs']} kmc runs per series: T = {rates['T']:.4g} on {rates['df']} df, "
               + _scale_text(rates) + ")",
               *([f"  it leaves out {kin['left_out']} of {kin['left_out'] + kin['points']} "
                  f"points: those where fewer than {100 * kin['min_alive']:.0f} % of the kmc runs "
                  "still hold a cluster (a scale with no kinetic variance to weigh it)"]
                 if kin.get("left_out") else []),
               *_scatter_point_lines(kin.get("scatter_point")),
               f"  with the replicates as the unit instead: p "
               f"{_p_text(test.get('p_replicates'))} ("
               + str(test.get("test_replicates", "")).removeprefix("replicates as the unit: ")
               + ")"]
    else:
        out = [f"same rates? {p_same_text} ({test.get('test', '')}; delta chi2 = "
               f"{test['delta_chi2']:.4g} on {test['df']} df)"]
        if kin.get("why"):
            out.append(f"  the kinetic covariance's test was not run: it {kin['why']}")
    parts = []
    if tau_k is rates and kin.get("p_tau") is not None:
        parts.append("the test above (tau is the only rate parameter fitted)")
    elif kin.get("p_tau") is not None:
        parts.append(f"p {_p_text(kin['p_tau'])} (kinetic covariance, alpha and beta_eff "
                     f"shared: T = {tau_k['T']:.4g} on 1 df, referred to {tau_k['reference']} "
                     "with every rate's scatter)")
    if tau.get("p_equal") is not None:
        parts.append(f"the tau ratio's t test on {tau['df']} df, replicates as the unit: "
                     f"p {_p_text(tau['p_equal'])}")
    if parts:
        out.append("same tau alone? " + "; ".join(parts))
    if kin.get("detectable_tau_ratio"):
        d = kin["detectable_tau_ratio"]
        out.append(f"  a tau ratio of {d['ratio']:.3g} (or 1/{d['ratio']:.3g}) would be found "
                   f"by that test in {100 * d['power']:.0f} % of such experiments at the "
                   f"{100 * d['level']:.0f} % level (its standard error here; smaller ratios could "
                   "be missed)")
    return out


def _end(v) -> str:
    return "open" if v is None else f"{v:.4g}"


def _est(e) -> str:
    if e is None:
        return "not fitted"
    return f"{e.value:.4g} [{_end(e.ci95[0])}, {_end(e.ci95[1])}]"


def _ratio_text(r) -> str:
    if r["value"] is None:
        return "n/a"
    return f"{r['value']:.4g} [{_end(r['ci95'][0])}, {_end(r['ci95'][1])}]"


def _mt(m) -> str:
    if m["value"] is None:
        return "not reached"
    return f"{m['value']:.4g} [{_end(m['ci95'][0])}, {_end(m['ci95'][1])}]"


def _fit_group(series_list, cases, **kw):
    from . import fit
    from .replicates import ReplicateReport, fit_replicates

    if len(series_list) > 1:  # the single fits' intervals are not used: Wald ones
        return fit_replicates(series_list, cases, single_profiles=False, **kw)
    r = fit(series_list[0], cases, **kw)
    return ReplicateReport(series=r.series, cases=r.cases, baselines=r.baselines,
                           notes=r.notes, failed=r.failed, members=list(series_list),
                           individual={c.label: [c] for c in r.cases})


def columns_noise(groups: dict, noise: str) -> dict | None:
    """The noise record when compare keeps the sigma columns (``noise="columns"``, or a
    group with one series), with why; None when the replicates give the noise."""
    if noise not in NOISE_SOURCES:
        raise ParameterError(f"noise must be one of {', '.join(NOISE_SOURCES)}, got {noise!r}")
    if noise == "columns":
        return {"source": "columns", "why": "asked for"}
    if min(len(m) for m in groups.values()) < 2:
        return {"source": "columns", "why": "a group has one series: no scatter between "
                                            "replicates"}
    return None


def _fitted_onset(groups: dict, onset) -> bool:
    """Whether the onsets are fitted (``onset`` as given to :func:`compare`)."""
    from . import default_onset, parse_onset

    first = next(iter(groups.values()))[0]
    return (default_onset(first) if onset is None else parse_onset(onset)) == "fit"


def _noise_from_replicates(groups: dict, align: bool) -> tuple[dict, dict, dict]:
    """Each group's series with σ from the scatter between the replicates (each group's
    aligned by :func:`superposition_shifts` if ``align``), pooled over every time and both
    groups into one σ per quantity (at least each point's sigma column; module docstring,
    "one σ for both groups"), each group's own summary (:func:`replicate_sigma`, with the
    pooled σ as ``sigma_pooled``), and each group's shifts (``{series name: shift}``,
    empty without aligning)."""
    from .replicates import series_names

    summary, shifts = {}, {}
    for g, members in groups.items():
        d = superposition_shifts(members) if align else None
        summary[g] = replicate_sigma(members, d)[1]
        shifts[g] = {} if d is None else dict(zip(series_names(members), d, strict=True))
    pooled = {}
    for q in next(iter(groups.values()))[0].quantities:
        ss = sum(summary[g][q].get("sum_squares", 0.0) for g in groups)
        df = sum(summary[g][q].get("dof_all", 0.0) for g in groups)
        pooled[q] = math.sqrt(ss / df) if df > 0 else None
        for g in groups:
            summary[g][q]["sigma_pooled"] = pooled[q]
    out = {}
    for g, members in groups.items():
        out[g] = []
        for s in members:
            sig = {}
            for c in s.channels:
                v = pooled[c.quantity]
                sig[c.quantity] = None if v is None else (
                    np.full(s.t.size, v) if c.sigma is None else np.maximum(c.sigma, v))
            out[g].append(with_sigma(s, sig, "the scatter between replicates, pooled over "
                                     "the times and both groups (at least the sigma columns)"))
        for q in pooled:
            used = np.concatenate([next(c.sigma for c in s.channels if c.quantity == q)
                                   for s in out[g]]) if pooled[q] is not None else None
            if used is not None:
                summary[g][q]["sigma_used_rms"] = _rms(used)
                cols = [next(c.sigma for c in s.channels if c.quantity == q) for s in members]
                if all(col is not None for col in cols):
                    summary[g][q]["from_replicates"] = float(np.mean(
                        pooled[q] > np.concatenate(cols)))
    return out, summary, shifts


def _noise_text(noise: dict) -> str:
    if noise["source"] == "columns":
        return f"noise: the sigma columns ({noise['why']})"
    parts, pooled = [], {}
    for g, qs in noise["groups"].items():
        for q, n in qs.items():
            if n.get("sigma_pooled") is not None:
                pooled[q] = n["sigma_pooled"]
            if n.get("replicate_sd") is None:
                parts.append(f"{g} {q}: columns ({n.get('note', '')})")
                continue
            cols = ("" if n["sigma_columns_rms"] is None else
                    f", columns {n['sigma_columns_rms']:.3g}")
            parts.append(f"{g} {q} {n['replicate_sd']:.3g}{cols}")
    return ("noise: sigma = max(scatter between the replicates pooled over both groups, "
            "sigma columns); pooled sd " + ", ".join(f"{q} {v:.3g}" for q, v in pooled.items())
            + "; each group's rms sd " + "; ".join(parts))


def compare(groups: dict, cases=None, *, c00: float | None = None,
            lump_size: float | None = None, onset=None, rtol: float = 1e-9,
            n_boot: int = N_BOOTSTRAP, seed: int = 0, noise: str = "replicates",
            progress: bool | None = None) -> CompareReport:
    """Compare two groups of replicate series (module docstring).

    Parameters
    ----------
    groups : dict
        ``{name: [MeasuredSeries, ...]}``, exactly two groups, in order (ratios are the
        first over the second).
    cases, c00, lump_size, onset, rtol, progress
        As for :func:`granmix.fit.fit`.
    n_boot, seed : int
        Bootstrap resamples of the mixing times, and their seed.
    noise : {"replicates", "columns"}
        σ of the fits and the test: from the scatter between each group's replicates (at
        least the sigma columns; the columns where a group has one series), or the sigma
        columns alone.
    """
    from .discrete_case import parse_candidates

    names = list(groups)
    if len(names) != 2:
        raise ParameterError(f"compare takes exactly two groups, got {len(names)}")
    for g, members in groups.items():
        if not members:
            raise ParameterError(f"group {g!r} has no series")
    specs = None if cases is None else parse_candidates(cases)
    kw = {"c00": c00, "lump_size": lump_size, "onset": onset, "rtol": rtol,
          "progress": progress}
    noise_info = columns_noise(groups, noise)
    measured = groups  # the series as read: their sigma columns are the measurement's noise
    if noise_info is None:
        groups, summary, shifts = _noise_from_replicates(groups, _fitted_onset(groups, onset))
        noise_info = {"source": "replicates", "groups": summary,
                      "half_window_fraction": WINDOW_FRACTION, "shifts": shifts}
    say = _stage_printer(progress)
    staged = specs is None and any(sp.model == "discrete" for sp in
                                   _default_specs(groups))
    first = [sp for sp in _default_specs(groups) if sp.model == "moments"] if staged else specs
    fits = {}
    for g in names:
        say(f"granmix compare: fitting group {g} ({len(groups[g])} series)")
        fits[g] = _fit_group(groups[g], first, **kw)
    notes = []
    if staged:
        twin = _discrete_twin(fits)
        if twin is not None:
            for g in names:
                say(f"granmix compare: group {g}: the discrete case {twin.label}")
                fits[g] = _add_case(fits[g], twin, **kw)
            notes.append(_staged_note(twin))
    report = _test_groups(groups, fits, kw, n_boot=n_boot, seed=seed,
                          nu=sigma_dof(noise_info), say=say, measured=measured)
    report.noise = noise_info
    report.notes = notes + report.notes
    return report


def _default_specs(groups: dict) -> list:
    from . import default_candidates

    return default_candidates(next(iter(groups.values()))[0])


def _stage_printer(progress: bool | None):
    """A function that prints one progress line on stderr (``progress`` None: only when
    stderr is a terminal, as the fits' progress bars)."""
    import sys

    show = sys.stderr.isatty() if progress is None else bool(progress)
    return (lambda text: print(text, file=sys.stderr, flush=True)) if show else (
        lambda text: None)


def _total_aic(fits: dict, label: str) -> float:
    """A case's QAIC summed over the groups (inf where a group lacks it): each group's
    ranking criterion (:mod:`granmix.fit.report`; AIC where its ĉ is 1)."""
    total = 0.0
    for report in fits.values():
        c = next((c for c in report.cases if c.label == label), None)
        if c is None:
            return math.inf
        total += report.qaic(c)
    return total


def _discrete_twin(fits: dict):
    """The discrete case at the (ν, λ) of the moment case of lowest QAIC summed over the
    groups (None where no moment case was fitted in both)."""
    from .discrete_case import CandidateSpec

    labels = {c.label: c for c in next(iter(fits.values())).cases}
    best = min(labels, key=lambda label: _total_aic(fits, label), default=None)
    if best is None or not math.isfinite(_total_aic(fits, best)):
        return None
    return CandidateSpec("discrete", labels[best].nu, labels[best].lam)


def _staged_note(twin) -> str:
    return (f"candidates: the moment model's four integer cases, then the discrete model "
            f"at the (nu, lam) of the best of them, {twin.label}; the other discrete cases "
            "were not fitted (each costs about as much as all four moment cases): give "
            "--cases to fit every candidate you want ranked")


def _add_case(report, spec, *, c00, lump_size, onset, rtol, progress):
    """``report`` (a group's fit) with the candidate ``spec`` fitted too: each series warm
    started from its own fit of the moment case of the same (ν, λ), then the series
    jointly; ranked again with the others."""
    from . import default_onset, parse_onset
    from .core import CaseFitError
    from .discrete_case import fit_spec, lump_particles
    from .replicates import ReplicateReport, fit_joint, series_lumps

    members = report.members
    lumps, c00s = series_lumps(members, c00, lump_size)
    on = default_onset(members[0]) if onset is None else parse_onset(onset)
    moment = f"{spec.nu:g}:{spec.lam:g}"
    warm = [{(spec.nu, spec.lam): f} for f in report.individual.get(moment, [])]
    warm += [{} for _ in range(len(members) - len(warm))]
    try:
        # with replicates the single fits only start the joint fit: their intervals are
        # not read, so they are left unchecked (as fit_replicates leaves the moment ones)
        ind = [fit_spec(s, spec, warm[k], c00=c00s[k], lump_size=lumps[k], fit_c00=False,
                        onset=on, rtol=rtol, intervals=len(members) == 1)
               for k, s in enumerate(members)]
        case = ind[0] if len(members) == 1 else fit_joint(
            members, spec, ind, c00s=c00s, lumps=[lump_particles(n) for n in lumps],
            onset=on, rtol=rtol)
    except CaseFitError as exc:
        failed = report.failed + [{"nu": spec.nu, "lam": spec.lam, "message": str(exc),
                                   "model": spec.model}]
        cases, individual = report.cases, report.individual
    else:
        failed, cases = report.failed, report.cases + [case]
        individual = dict(report.individual, **{spec.label: ind})
    out = ReplicateReport(series=report.series, cases=cases, baselines=report.baselines,
                          notes=list(report.notes), failed=failed, members=members,
                          individual=individual, noise=report.noise,
                          user_warnings=list(report.user_warnings))
    out.notes = list(dict.fromkeys(out.notes))  # ranking again adds its notes again
    return out


def _test_groups(groups, fits, kw, *, n_boot, seed, nu=None,
                 say=lambda text: None, measured=None) -> CompareReport:
    """The shared-rates fit, the test, ratios and mixing times of fitted groups (``say``:
    a progress line per stage)."""
    from . import default_onset, parse_onset
    from .discrete_case import lump_particles
    from .replicates import fit_joint, series_lumps

    names = list(groups)
    common = [c.label for c in fits[names[0]].cases
              if any(d.label == c.label for d in fits[names[1]].cases)]
    if not common:
        raise ParameterError("no rate law could be fitted in both groups")

    case = min(common, key=lambda label: _total_aic(fits, label))
    spec = case_spec(fits[names[0]], case)
    everyone = [s for g in names for s in groups[g]]
    individual = [f for g in names for f in fits[g].individual[case]]
    lumps, c00s = series_lumps(everyone, kw["c00"], kw["lump_size"])
    onset = kw["onset"]
    on = default_onset(everyone[0]) if onset is None else parse_onset(onset)
    n0s = [lump_particles(n) if spec.model == "discrete" else None for n in lumps]
    say(f"granmix compare: the shared-rates fit of {case} ({len(everyone)} series)")
    joint = fit_joint(everyone, spec, individual, c00s=c00s, lumps=n0s, onset=on,
                      rtol=kw["rtol"])
    h1 = [next(c for c in fits[g].cases if c.label == case) for g in names]
    test = same_rates_test(joint, h1, everyone[0].has_sigma, nu,
                           singles=[fits[g].individual[case] for g in names],
                           series=[groups[g] for g in names], onsets_fitted=on == "fit")
    test["onsets_fitted"] = on == "fit"
    test["kinetic"] = kin = _kinetic(everyone, measured or groups, fits, case, spec, joint,
                                     lumps, c00s, on, kw["rtol"], say)
    if kin.get("p_kinetic") is not None:  # the kinetic covariance's test is p_same
        test.update(p_replicates=test.get("p_same"), test_replicates=test.get("test"),
                    p_same=kin["p_kinetic"], test="kinetic covariance")
    ratios = {p: _ratio(h1[0].params.get(p), h1[1].params.get(p),
                        [[f.params[p].value for f in fits[g].individual[case] if p in f.params]
                         for g in names]) for p in RATE_PARAMETERS}
    mixing, boots = {}, {}
    say(f"granmix compare: mixing times t50, t90 ({n_boot} bootstrap resamples per group)")
    for k, g in enumerate(names):
        mixing[g], boots[g] = mixing_times(groups[g], n_boot=n_boot, seed=seed + k)
    report = CompareReport(names=names, groups=fits, case=case, joint=joint, test=test,
                           ratios=ratios, mixing=mixing, boots=boots)
    report.user_warnings = compare_warnings(report, groups)
    report.notes.append(f"the test uses {case}, the rate law of lowest QAIC summed over the "
                        "groups; " + ("each series keeps its own onset under both hypotheses"
                                      if on == "fit" else
                                      f"every series' onset is held at {on:g} (--onset)"))
    if not all(f.gof.get("within_noise") for f in h1):
        report.notes.append("the case does not describe every group within its noise: the "
                            "test is a quasi-likelihood test, its chi2 scaled by s2")
    return report


def kinetic_runs() -> int:
    """kmc runs per series of the kinetic covariance's test (read when it runs)."""
    from . import kinetic_test

    return kinetic_test.RUNS


def _kinetic(everyone, measured, fits, case, spec, joint, lumps, c00s, on, rtol,
             say) -> dict:
    """The same-rates test with the finite batch's kinetic covariance
    (:mod:`granmix.fit.kinetic_test`), or why it cannot run."""
    from .discrete_case import lump_particles
    from .kinetic_test import kinetic_test, measurement_lag1
    from .replicates import joint_bounds, joint_objective

    raw = [s for g in measured for s in measured[g]]
    if spec.model not in ("moments", "discrete"):
        return {"p_kinetic": None, "why": f"has no kmc simulation of a {spec.model} candidate"}
    if not all(s.has_sigma for s in raw):
        return {"p_kinetic": None, "why": "needs the sigma columns (the measurement's noise)"}
    if any(s.objective != "linear" for s in everyone):
        return {"p_kinetic": None, "why": "needs the linear objective"}
    if on == "fit":
        return {"p_kinetic": None, "why": KINETIC_ONSETS_FITTED}
    try:
        n0s = [lump_particles(n) for n in lumps]
    except ParameterError as exc:
        return {"p_kinetic": None, "why": f"needs the lump size ({exc})"}
    say(f"granmix compare: the kinetic covariance of {case} ({kinetic_runs()} kmc runs of "
        f"{n0s[0]} tracers per series)")
    obj, _, _ = joint_objective(everyone, spec, c00s=c00s,
                                lumps=n0s if spec.model == "discrete" else [None] * len(n0s),
                                onset=on, rtol=rtol)
    names = list(measured)
    groups_of = [k for k, g in enumerate(names) for _ in measured[g]]
    columns = [{c.quantity: c.sigma for c in s.channels} for s in raw]
    rho = measurement_lag1([r for g in names for f in fits[g].individual[case]
                            for r in f.residuals.values()])
    # each group's own fit of the case: its rates (ln) start H1
    own = [next(c for c in fits[g].cases if c.label == case).params for g in names]
    group_x = [np.log([p[n].value for n in obj.shared]) for p in own] if all(
        n in p for p in own for n in obj.shared) else None
    return kinetic_test(obj, joint.x, everyone, columns, groups_of, spec, n0s, rho=rho,
                        bounds=joint_bounds(obj, everyone), group_x=group_x)


def compare_warnings(report: CompareReport, groups: dict) -> list[str]:
    """What may make a number of ``report`` wrong, one line each, for stderr and the JSON:
    each group's own warnings, a fit verdict that is not "within its noise", the compared
    case's rate parameters that a group does not identify, a fit that did not converge,
    and mixing times that the data do not reach or whose interval is open."""
    out = []
    for g in report.names:
        fits = report.groups[g]
        out += [f"{g}: {w}" for w in fits.user_warnings]
        if not fits.within_noise:
            out.append(f"{g}: verdict: {fits.verdict}")
        c = report.group_fit(g)
        if c.gof.get("within_noise") is False and c is not fits.best:
            out.append(f"{g}: the compared case {c.label} does not describe the data within "
                       f"its noise (chi2/dof = {c.gof['chi2_dof']:.3g}): p_same is the "
                       "quasi-likelihood test")
        for name in RATE_PARAMETERS:
            e = c.params.get(name)
            if e is not None and not e.identified:
                out.append(f"{g}: {name} of {c.label} is not identified by the data: its 95 % "
                           f"interval is [{_end(e.ci95[0])}, {_end(e.ci95[1])}], so the "
                           f"ratio of {name} has no interval")
        if not c.success:
            out.append(f"{g}: the fit of {c.label} did not converge: {c.message}")
        out += [f"{g}: {w}" for w in _mixing_warnings(report.mixing[g], report.boots.get(g, {}),
                                                       groups[g])]
    if not report.joint.success:
        out.append(f"the shared-rates fit of {report.case} did not converge: "
                   f"{report.joint.message}")
    note = _p_same_warning(report.test)
    return out + ([note] if note else [])


def _p_same_warning(test: dict) -> str | None:
    """What the size and power study found for the test behind ``p_same`` (module
    docstring, and ``tests/test_compare.py``: groups of 3 + 3 and 5 + 5 simulated 400-tracer
    runs, each with one kmc run's kinetic deviation), where it applies: for the test with
    the replicates as the unit, its power where it does not reject (with fitted onsets, the
    power of its conservative ε = 1/d); it is sized right where it rejects."""
    p = test.get("p_same")
    if p is None:
        return None
    if test.get("test") == "kinetic covariance":
        return _kinetic_warning(test)
    if str(test.get("test", "")).startswith("replicates as the unit"):
        if p < 0.05:
            return None
        found = (f"{POWER_ONSETS_FITTED} of trials with each series' onset fitted, where the "
                 "test takes the conservative epsilon = 1/d (31 % with the onsets fixed)"
                 if test.get("onsets_fitted") else
                 "31 % of trials (45 % with 5 + 5; same-rate groups in 6 %)")
        return ("p_same has little power with few replicates: groups whose tau differ by "
                f"30 %, 3 + 3 simulated runs of 400 tracers, gave p < 0.05 in only {found}, "
                "so a p_same above 0.05 does not show that the rates are the same: read the "
                "ratios' intervals (the tau ratio's own t test has more power where alpha and "
                "beta_eff are poorly identified), and add replicates")
    return ("p_same counts every point as independent evidence and leaves out how much one "
            "run's own kinetics scatter: groups with the same rates, 3 + 3 simulated runs of "
            "400 tracers, gave p < 0.05 in 45 % of 200 trials with this test; give each "
            "group two or more replicate series")


def _kinetic_warning(test: dict) -> str | None:
    """Where the kinetic covariance's p_same may mislead: the replicates scatter more than
    the kmc model says, or it does not reject (its power in the size and power study)."""
    rates = test["kinetic"]["rates"]
    if rates.get("p_scatter") is not None and rates["p_scatter"] < 0.01:
        return (f"the replicates scatter {rates['c_hat']:.3g} times as much as the kmc model "
                f"of the finite batch says (P = {rates['p_scatter']:.2g} on "
                f"{rates['df_within']} df): p_same's F reference allows for a scale, but the "
                "model's kinetic covariance may not describe these runs; with the "
                f"replicates as the unit p {_p_text(test.get('p_replicates'))}")
    if test["p_same"] < 0.05:
        return None
    d = test["kinetic"].get("detectable_tau_ratio")
    here = (f"with these series' noise the test of tau alone finds a tau ratio of "
            f"{d['ratio']:.3g} in {100 * d['power']:.0f} % of experiments, and smaller ones "
            "less often; "
            if d else "")
    return ("p_same has limited power with few replicates: " + here + "groups whose tau "
            f"differ by 30 %, 3 + 3 simulated runs of 400 tracers, gave p_same < 0.05 in "
            f"{KINETIC_POWER} of trials, so a p_same above 0.05 does not show that the rates "
            "are the same: read the ratios' intervals and the line 'same tau alone?', and add "
            "replicates")


def _mixing_warnings(mixing: dict, boots: dict, series_list) -> list[str]:
    """A mixing time outside the measured times, or one whose interval is open."""
    out = []
    t_last = max(float(s.t.max()) for s in series_list)
    for name, level in MIXING_LEVELS.items():
        m = mixing[name]
        if m.get("note"):
            continue
        if m["value"] is None:
            out.append(f"S does not reach {level:g} within the data (last time {t_last:.4g}): "
                       f"{name} is outside the data, not reached")
            continue
        b = boots.get(name)
        missed = 0 if b is None else int(np.count_nonzero(~np.isfinite(b)))
        if None in m["ci95"] and "per_series" in m:
            late = sum(v is None for v in m["per_series"])
            out.append(f"{name} = {m['value']:.4g} has an open interval: S does not reach "
                       f"{level:g} within the data in {late} of its {len(m['per_series'])} "
                       "series")
        elif None in m["ci95"]:
            out.append(f"{name} = {m['value']:.4g} has an open interval: S does not reach "
                       f"{level:g} within the data in {missed} of {m['bootstrap']} bootstrap "
                       "resamples")
    return out


def case_spec(report, label: str):
    """The :class:`~.discrete_case.CandidateSpec` of the case ``label`` in ``report``."""
    from .discrete_case import CandidateSpec

    c = next(c for c in report.cases if c.label == label)
    return CandidateSpec(c.model_kind, c.nu, c.lam)


def run(groups: list, *, quantity="S", time_column: str = "t", sigma_columns=None,
        cases=None, c00=None, lump_size=None, onset=None, objective: str = "linear",
        rtol: float = 1e-9, n_boot: int = N_BOOTSTRAP, seed: int = 0,
        noise: str = "replicates", json_path=None, plot_path=None,
        progress: bool | None = None) -> CompareReport:
    """``granmix compare``: ``groups`` is [(name, [path, ...]), ...], exactly two."""
    from .. import io
    from .data import read_series

    if len(groups) != 2:
        raise ParameterError(f"give exactly two --group NAME FILE... options, got "
                             f"{len(groups)}")
    names = [g for g, _ in groups]
    if names[0] == names[1]:
        raise ParameterError(f"the two groups have the same name {names[0]!r}")
    for g, paths in groups:
        if not paths:
            raise ParameterError(f"--group {g}: give the group's series after its name")
        if g.lower().endswith((".csv", ".txt")):
            raise ParameterError(f"--group {g}: the first word of --group is the group's "
                                 "name, then its files")
    if plot_path is not None:
        from ..plotting.fit import check_plot_path

        check_plot_path(plot_path)
    data = {g: [read_series(p, quantity, time_column=time_column,
                            sigma_columns=sigma_columns, objective=objective) for p in paths]
            for g, paths in groups}
    if cases is not None:
        from .discrete_case import parse_candidates

        cases = parse_candidates(cases)
    report = compare(data, cases, c00=c00, lump_size=lump_size, onset=onset, rtol=rtol,
                     n_boot=n_boot, seed=seed, noise=noise, progress=progress)
    if json_path is not None:
        io.atomic_write_text(json_path, io.to_json(report.to_dict()))
    if plot_path is not None:
        from ..plotting.compare import plot_compare

        plot_compare(report, plot_path)
    return report
