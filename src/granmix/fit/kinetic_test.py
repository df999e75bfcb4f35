r"""The same-rates test with the finite batch's own kinetic covariance.

Why another test
----------------
Compare's test with the replicates as the unit (:mod:`granmix.fit.compare`) measures the
difference between the groups against the differences between the replicates of each
group. With three replicates a group has two degrees of freedom for that, so the test
knows the noise poorly: at a τ ratio of 1.3 (3 + 3 simulated runs of a 400-tracer lump,
case 0:0) it told the groups apart in 31 % of trials, where a test that knew the noise
would reach 77 %.

The model knows the noise. A run of a lump of :math:`n_0` tracers is one realisation of the
finite batch (Eqs. 3-4 and 9 of McCoy & Madras 2005 in whole particles,
:mod:`granmix.solvers.kmc`), so the covariance over time of its kinetic deviation from the
mean follows from the rates (:func:`granmix.fit.kinetic.kinetic_deviations`; a plug-in, or
parametric-bootstrap, estimate at the shared-rates fit). With each series' measurement
noise (its sigma columns) series k has the covariance

.. math::

    V_k = \frac{1}{R-1}\sum_{r=1}^{R} d_{kr} d_{kr}^T + M_k,

:math:`d_{kr}` the deviation of kmc run r from the runs' mean at the series' times (R =
:data:`RUNS` runs at the shared-rates fit's τ, α, β_eff and the series' onset, common
random numbers; each entry over the runs that have both values, since a run has no scale
after its last cluster dissolved: :func:`pairwise_covariance`), :math:`M_k` the sigma
columns' noise, correlated in time as AR(1) with the
lag-1 correlation :math:`\hat\rho` of the residuals' first differences
(:func:`measurement_lag1`: the kinetic part is smooth and the measurement's is not; for
AR(1) noise the first differences have lag-1 correlation :math:`-(1-\rho)/2`).

The first covariance is taken at the shared-rates fit by weighted least squares (the sigma
columns' weights). The rates shared by every series are then fitted again by generalised
least squares in it, and the covariance is computed once more at that solution
(:data:`COVARIANCE_STEPS`), from which the nested fits start. The weighted fit can lie
far from the generalised one, and a covariance at rates that make the runs scatter less
than the data's own is too small. At case 0:1, on 100 same-rate trials with a tenth of the
drum's measurement noise, this second step brought ĉ's median from 1.48 to 1.19. It also
brought the test of τ alone from 88 to 95 acceptances, at a power of 0.83 (BENCHMARKS.md,
ninth round).

The tests
---------
Generalised least squares in the metric :math:`V_k^{-1}` (:class:`WhitenedFit`: the
residuals :math:`L_k^{-1} r_k`, :math:`V_k = L_k L_k^T`, :math:`V_k` held fixed) gives three
nested fits: the rates shared by every series (H0), one set per group (H1), one set per
series; every series keeps its own onset in all three. Their differences

.. math::

    T = Q_{H0} - Q_{H1} \sim \chi^2_d, \qquad T_w = Q_{H1} - Q_\mathrm{series} \sim
    \chi^2_{\nu_w},\quad \nu_w = d\sum_g (n_g - 1),

hold when the covariance is right (d: the rate parameters; :func:`nested_test`).
:math:`\hat c = T_w/\nu_w` measures the replicates' scatter against the model's: the kmc
model of the batch may be right up to a scale (real runs may scatter more; and the
plug-in covariance at fitted α and β_eff that the data barely identify tends to be too
small, :math:`\hat c` of 1.2-1.5 on simulated same-rate groups). So ``p_kinetic`` refers
:math:`(T/d)/\hat c` to :math:`F(d, \nu_w)`, exact in the linear Gaussian model whatever
that scale, where :math:`\chi^2_d` would trust it; :math:`P(\chi^2_{\nu_w} > T_w)` is
``p_scatter``. The same three fits with only τ free to differ (α and β_eff shared by every
series) test τ alone: ``p_tau``, :math:`T_\tau/\hat c` on :math:`F(1, \nu_w)`, with the
:math:`\hat c` of every rate (τ's own within-group scatter would miss an excess along α
and β_eff, which τ then absorbs: scaled by its own, the test rejected 7 of 37 same-rate
trials at case 0:1). Without replicates (ν_w = 0) the model's covariance is taken as it
is, on :math:`\chi^2`.

A direction the curves leave free
---------------------------------
At case 0:0, α and β_eff scaled together barely move the moment and discrete curves, the
more so the larger they are (the smallest eigenvalue of the weighted fit's JᵀJ, along
that line, is 20-32 per ln unit squared near the true α = 10, 1.2 at α = 41 and 3e-5 at
α = 7000), so the fit stops where its optimiser tires. The finite batch scatters very
differently along the line: at α = 7000 a run's S hardly varies and its clusters
dissolve early. A covariance taken there is far from the data's: it gave ĉ of 160-2500
on 9 of 82 power trials and 5 of 92 same-rates trials with a tenth of the drum's noise,
and those trials could not reject. So the covariance's point along the least-determined
direction is checked against the replicates' scatter (:func:`scatter_point`, an
independence deviance of mean and kmc variance together, over a grid along the whole
line). Where another point of the line fits them better, the covariance is taken at the
best, and the generalised least-squares step then keeps that coordinate. On a power trial
the point went from α 7048, β_eff 31.4 to 11.0 and 0.049 (truth 10 and 0.05), and ĉ from
677 to 1.5; over the 30 trials of 400 that began beyond α 800, it put α at 5-38 (median
17). The scatter knows what the mean does not.

Points left out
---------------
A scale point enters only where at least :data:`MIN_ALIVE` of the R runs still hold a
cluster. Later the few runs left set its variance (none left: only the sigma column's),
while a measured run that still has clusters there deviates by far more; with the drum's
measurement noise cut tenfold a single such point gave a trial's Q of 1e9. The count left
out is reported (``left_out``, of ``points`` kept).

What the test could have missed
-------------------------------
``detectable_tau_ratio``: the τ ratio that the test of τ alone would find in
:data:`POWER` of such experiments at :data:`LEVEL`, from its standard error of the ln τ
ratio (scaled by ĉ) and its F(1, ν_w), i.e. the two-sided t test on ν_w degrees of freedom
(:func:`detectable_ratio`). A p above 0.05 says the data did not show a difference; this
says how large a difference they could have shown.

Size and power
--------------
On the trials of ``tests/test_compare.py`` (two groups of 3 replicates, each the moment
curve plus one kmc run's deviation from the mean of 400 runs of a 400-tracer lump plus
AR(1) measurement noise, S and scale at 60 times, onsets fixed), case 0:0 (τ 0.005 s,
α 10, β_eff 0.05, 4 s) and case 0:1 at the example drum's point (τ 1.76 s, α 32.6,
β_eff 2.17, 8 s); tenth round, BENCHMARKS.md, with the covariance's point searched along
the least-determined line. With a tenth of the drum's measurement noise (a run's own
kinetic scatter), same rates, p ≥ 0.05: ``p_tau`` 199/200 (0:0) and 91/100 (0:1),
``p_kinetic`` 191/200 and 94/100; τ 30 % apart, p < 0.05: ``p_tau`` 0.845 (0.79-0.89) and
0.84 (0.75-0.91), ``p_kinetic`` 0.62 and 0.64 (an oracle that knows α, β_eff and the
covariance: 0.94 and 0.98). With the drum's measurement noise (σ_S 0.063), over 25
trials each: same rates ``p_tau`` 24/25 and 25/25, ``p_kinetic`` 24/25 and 25/25; power
``p_tau`` 0.68 and 0.68, ``p_kinetic`` 0.44 and 0.52 (the oracle 0.77 and 0.85). About
10-14 s of CPU per compare of 6 series.

Where it is not run (no sigma columns, no lump size, the log objective, a candidate the kmc
solver does not simulate, or each series' onset fitted), compare says why.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize, stats

#: kmc runs of the lump behind each series' kinetic covariance (the inverse of a sample
#: covariance of R runs over p points is biased by about (R - 1)/(R - p - 2): 1.07 for 120
#: points, where 400 runs gave 1.44).
RUNS = 2000
#: Their seed (common random numbers: the same fit gives the same test).
SEED = 31_400
#: Largest lag-1 correlation of the measurement noise taken (its estimate is clipped).
MAX_LAG1 = 0.9
#: Times the covariance is computed again at the shared-rates generalised least-squares
#: solution, after the first at the weighted least-squares fit (module docstring).
COVARIANCE_STEPS = 1
#: Least share of the kmc runs that must still have a value (a scale: a cluster left) at a
#: point for it to enter the test. Where most runs have dissolved the few left set a
#: variance near 0 (none left: only the sigma column's), while the measured run that still
#: has clusters there deviates by far more: one such point gave a trial's Q of 1e9.
MIN_ALIVE = 0.9
#: kmc runs per point of that search (it needs each point's variance only, not the
#: covariance's inverse), and the step of its grid (ln units along the direction; with
#: half a step either way of the fit's point).
SEARCH_RUNS, SEARCH_STEP = 200, 3.0
#: The least fall of that search's deviance, from the fit's point, for the point to move
#: (2: a composite likelihood ratio of e); along a plateau where a rate does nothing (α
#: near 0 at case 0:1) the deviance differs only by rounding.
DEVIANCE_GAIN = 2.0


@dataclass(frozen=True)
class Factor:
    """One series' whitening: the lower Cholesky factor ``L`` of V_k over the points
    ``keep`` (a boolean mask over its weighted residuals; None: all of them)."""

    L: np.ndarray
    keep: np.ndarray | None = None

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """L^-1 r over the kept points (r: residuals, or a Jacobian's rows)."""
        return linalg.solve_triangular(self.L, r if self.keep is None else r[self.keep],
                                       lower=True)

    @property
    def n(self) -> int:
        return self.L.shape[0]

    @property
    def left_out(self) -> int:
        return 0 if self.keep is None else int(self.keep.size - self.keep.sum())


def measurement_lag1(residuals: list[np.ndarray]) -> float:
    r"""The lag-1 correlation ρ of AR(1) measurement noise from residual blocks (one per
    series and quantity): the pooled lag-1 correlation c of their first differences is
    :math:`-(1-\rho)/2`, so :math:`\rho = 1 + 2c`, clipped to [0, :data:`MAX_LAG1`] (a
    smooth kinetic deviation adds little to the differences)."""
    num = den = 0.0
    for r in residuals:
        d = np.diff(np.asarray(r, dtype=float))
        if d.size < 3:
            continue
        d = d - d.mean()
        num += float(d[1:] @ d[:-1])
        den += float(d @ d)
    if den <= 0.0:
        return 0.0
    return float(min(max(1.0 + 2.0 * num / den, 0.0), MAX_LAG1))


def ar1_covariance(sd: np.ndarray, rho: float) -> np.ndarray:
    """The covariance of AR(1) noise of standard deviations ``sd`` and lag-1 correlation
    ``rho`` at consecutive points."""
    i = np.arange(sd.size)
    return np.outer(sd, sd) * rho ** np.abs(i[:, None] - i[None, :])


class WhitenedFit:
    """Generalised least squares of every series: residuals :math:`L_k^{-1} r_k` stacked,
    ``L_k`` each series' Cholesky factor of V_k (:func:`whitening`). The rate parameters
    listed in ``varying`` (indices into the shared rates) take one value per unit, series k
    having unit ``unit_of[k]``; the others one value for all; each series has its own
    onset. p = [rates shared by all, then each unit's varying rates, then the onsets]."""

    def __init__(self, joint, factors, unit_of, varying=None):
        self.joint, self.factors, self.unit_of = joint, factors, list(unit_of)
        self.d = joint.n_shared
        self.varying = list(range(self.d)) if varying is None else list(varying)
        self.fixed = [j for j in range(self.d) if j not in self.varying]
        self.units = max(self.unit_of) + 1
        self.n_rates = len(self.fixed) + self.units * len(self.varying)
        self.n_on = len(self.unit_of) if joint.onset else 0

    def _index(self, k) -> np.ndarray:
        """Where each of series k's parameters (rates, then its onset) sits in p."""
        v, u = len(self.varying), self.unit_of[k]
        idx = np.empty(self.d + (1 if self.joint.onset else 0), dtype=int)
        for i, j in enumerate(self.fixed):
            idx[j] = i
        for i, j in enumerate(self.varying):
            idx[j] = len(self.fixed) + u * v + i
        if self.joint.onset:
            idx[self.d] = self.n_rates + k
        return idx

    def part(self, p, k) -> np.ndarray:
        return np.asarray(p, dtype=float)[self._index(k)]

    def expand(self, x_joint, rates=None) -> np.ndarray:
        """p from the joint objective's x (shared rates, then onsets), unit u's rates from
        ``rates[u]`` (a full rate vector) where given."""
        x = np.asarray(x_joint, dtype=float)
        p = np.empty(self.n_rates + self.n_on)
        for k in range(len(self.unit_of)):
            r = (rates or {}).get(self.unit_of[k], x[:self.d])
            p[self._index(k)] = np.concatenate([r, x[self.d + k:self.d + k + 1]
                                                if self.joint.onset else []])
        return p

    def bounds(self, lo, hi):
        """(lo, hi) of p from those of the joint objective's x."""
        return tuple(self.expand(b, {u: np.asarray(b)[:self.d] for u in range(self.units)})
                     for b in (lo, hi))

    def onsets(self, p) -> np.ndarray:
        """The onset part of p as the joint objective orders it (empty without onsets)."""
        if not self.joint.onset:
            return np.zeros(0)
        return np.asarray(p)[self.n_rates:]

    def __call__(self, p) -> np.ndarray:
        return np.concatenate([f(o(self.part(p, k)))
                               for k, (o, f) in enumerate(zip(self.joint.objectives,
                                                              self.factors, strict=True))])

    def jacobian(self, p) -> np.ndarray:
        rows = sum(f.n for f in self.factors)
        J = np.zeros((rows, self.n_rates + self.n_on))
        row = 0
        for k, (o, f) in enumerate(zip(self.joint.objectives, self.factors, strict=True)):
            J[row:row + f.n, self._index(k)] += f(o.jacobian(self.part(p, k)))
            row += f.n
        return J

    def rates(self, p, unit) -> np.ndarray:
        """The full rate vector of ``unit``."""
        k = self.unit_of.index(unit)
        return self.part(p, k)[:self.d]

    def fit(self, starts, lo, hi) -> tuple[float, np.ndarray]:
        """The lowest Q = |whitened residuals|^2 from ``starts``: (Q, p)."""
        from scipy.optimize import least_squares

        best = None
        for p0 in starts:
            res = least_squares(self, np.clip(p0, lo + 1e-9, hi - 1e-9), jac=self.jacobian,
                                bounds=(lo, hi), method="trf", x_scale="jac", ftol=1e-8,
                                xtol=1e-10, gtol=1e-12, max_nfev=60)
            q = 2.0 * float(res.cost)
            if best is None or q < best[0]:
                best = (q, res.x)
        return best


def pairwise_covariance(D: np.ndarray) -> np.ndarray:
    """The covariance over runs (rows) of deviations D from their mean, each entry over the
    runs that have both values (a run has no scale after its last cluster dissolved: NaN),
    so that the runs still holding clusters set the scale's late variance."""
    ok = np.isfinite(D)
    X = np.where(ok, D, 0.0)
    n = ok.T.astype(float) @ ok.astype(float)
    return (X.T @ X) / np.maximum(n - 1.0, 1.0)


def _deviations(obj, x_k, series, columns, spec, n0, *, runs, seed):
    """The kmc runs' deviations D (runs x points, NaN where a run has no value) from their
    mean at series parameters ``x_k``, and the sigma columns' sd, both in the series'
    weighted residuals' units (the channels stacked as its residuals are)."""
    from .kinetic import kinetic_deviations

    dev = kinetic_deviations(series, spec.nu, spec.lam, obj.values(x_k), n0, runs=runs,
                             seed=seed)
    w = obj.row_weights
    D = np.hstack([dev[c.quantity] / c.lin_sigma for c in series.channels]) * w
    sd = np.concatenate([columns[c.quantity] / c.lin_sigma for c in series.channels]) * w
    return D, sd


def whitening(obj, x_k, series, columns, spec, n0, *, rho, runs, seed=SEED) -> Factor:
    """The :class:`Factor` of one series' covariance V_k in its weighted residuals' units
    (module docstring), the kinetic part from ``runs`` kmc runs at the series' parameters
    ``x_k``, over the points where at least :data:`MIN_ALIVE` of the runs have a value."""
    D, sd = _deviations(obj, x_k, series, columns, spec, n0, runs=runs, seed=seed)
    V = pairwise_covariance(D)
    m = series.t.size
    for i in range(len(series.channels)):
        sl = slice(i * m, (i + 1) * m)
        V[sl, sl] += ar1_covariance(sd[sl], rho)
    keep = np.isfinite(D).sum(axis=0) >= MIN_ALIVE * D.shape[0]
    V = V[np.ix_(keep, keep)]
    V[np.diag_indices_from(V)] += 1e-12 * max(float(np.max(np.diag(V))), 1e-300)
    keep = None if keep.all() else keep
    try:
        return Factor(linalg.cholesky(V, lower=True), keep)
    except linalg.LinAlgError:  # a pairwise covariance need not be positive definite
        lam, U = np.linalg.eigh(V)
        floor = 1e-12 * max(float(lam.max()), 1e-300)
        return Factor(linalg.cholesky((U * np.maximum(lam, floor)) @ U.T, lower=True), keep)


def least_determined(joint, x) -> tuple[float, np.ndarray]:
    """The shared rates' direction that the mean curves determine least at the weighted
    fit ``x``: (λ, v), the smallest eigenvalue of JᵀJ over the rate columns (χ² per ln unit
    squared along v) and its unit eigenvector (ln τ, ln α, ...; the sign fixed so that its
    largest entry is positive)."""
    J = joint.jacobian(x)[:, :joint.n_shared]
    lam, U = np.linalg.eigh(J.T @ J)
    v = U[:, 0]
    return float(max(lam[0], 0.0)), v * np.sign(v[np.argmax(np.abs(v))])


def scatter_point(joint, x, series, columns, spec, n0s, lo, hi, *, seed=SEED) -> tuple:
    r"""Where the replicates' scatter puts the shared rates along the direction the mean
    curves determine least (:func:`least_determined`, v): (x, None) unless a point of the
    line fits the scatter better than the fit's point ``x`` (lowers the deviance below by
    more than :data:`DEVIANCE_GAIN`), else (the best point, a record of the search).

    The criterion is the independence (composite) deviance

    .. math::

        \sum_{k,i} r_{ki}(x_s)^2 / v_{ki}(x_s) + \ln v_{ki}(x_s), \qquad x_s = x + s\,v,

    :math:`r_{ki}` series k's weighted residual at point i and :math:`v_{ki}` its variance
    there (the diagonal of :func:`pairwise_covariance` over :data:`SEARCH_RUNS` kmc runs,
    common random numbers, plus the sigma column's), over the points that keep
    :data:`MIN_ALIVE` of the runs at every s evaluated. Its mean term keeps s near 0 where
    the curves do fix the direction. The search: a grid of :data:`SEARCH_STEP` over the
    segment within the bounds (the whole line: a plateau far from the truth, where the
    runs' scatter no longer changes, looks flat near x), with half a step either way of
    x; then a bounded scalar minimisation within a step of the best grid point. Module
    docstring: why (case 0:0, α and β_eff scaled together)."""
    lam, v = least_determined(joint, x)
    d = joint.n_shared
    with np.errstate(divide="ignore", invalid="ignore"):
        ends = np.stack([(lo[:d] - x[:d]) / v, (hi[:d] - x[:d]) / v])
    ends = np.where(np.isfinite(ends), ends, np.nan)
    s_lo = float(np.nanmax(np.min(ends, axis=0))) + 1e-6
    s_hi = float(np.nanmin(np.max(ends, axis=0))) - 1e-6
    grid = np.unique(np.concatenate([np.arange(0.0, s_lo, -SEARCH_STEP),
                                     np.arange(0.0, s_hi, SEARCH_STEP), [s_lo, s_hi],
                                     np.clip([-SEARCH_STEP / 2, SEARCH_STEP / 2], s_lo,
                                             s_hi)]))

    def at(s):
        xs = np.array(x, dtype=float)
        xs[:d] = x[:d] + s * v
        out = []
        for k, (o, ser) in enumerate(zip(joint.objectives, series, strict=True)):
            D, sd = _deviations(o, joint.part(xs, k), ser, columns[k], spec, n0s[k],
                                runs=SEARCH_RUNS, seed=seed)
            ok = np.isfinite(D)
            # the diagonal of pairwise_covariance, plus the sigma column's variance
            var = (np.where(ok, D, 0.0) ** 2).sum(axis=0) / np.maximum(
                ok.sum(axis=0) - 1.0, 1.0) + sd ** 2
            out.append((o(joint.part(xs, k)), var, ok.mean(axis=0) >= MIN_ALIVE))
        return out

    def deviances(evaluated):
        """Each evaluated point's deviance over the points every one of them keeps."""
        common = [np.logical_and.reduce([e[k][2] for e in evaluated.values()])
                  for k in range(len(series))]

        def deviance(parts):
            return float(sum(np.sum((r ** 2 / var + np.log(var))[c])
                             for (r, var, _), c in zip(parts, common, strict=True)))

        return {s: deviance(e) for s, e in evaluated.items()}, deviance, common

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a point no run still reaches
        evaluated = {float(s): at(s) for s in grid}
        dev, deviance, common = deviances(evaluated)
        best = min(dev, key=dev.get)
        if dev[best] > dev[0.0] - DEVIANCE_GAIN:  # the scatter agrees with the fit's point
            return x, None
        a, b = max(best - SEARCH_STEP, s_lo), min(best + SEARCH_STEP, s_hi)
        res = optimize.minimize_scalar(lambda s: deviance(at(s)), bounds=(a, b),
                                       method="bounded", options={"xatol": 0.05})
        if res.fun < dev[best]:
            best, dev[best] = float(res.x), float(res.fun)
        gain = dev[0.0] - dev[best]
    xs = np.array(x, dtype=float)
    xs[:d] = x[:d] + best * v
    names = list(joint.shared)
    return xs, {"direction": dict(zip(names, v.tolist(), strict=True)),
                "eigenvalue": lam, "moved": best, "deviance_gain": gain,
                "from": dict(zip(names, np.exp(x[:d]).tolist(), strict=True)),
                "to": dict(zip(names, np.exp(xs[:d]).tolist(), strict=True)),
                "points": int(sum(c.sum() for c in common)), "runs": SEARCH_RUNS}


def nested_test(joint, factors, groups_of, x, lo, hi, varying=None, group_x=None,
                h0_fit=None, within=None) -> dict:
    """Three nested generalised least-squares fits (module docstring): the rates in
    ``varying`` (None: all) shared by every series (H0), one value per group (H1), one per
    series; every other rate shared by all, every series' onset its own. T = Q_H0 - Q_H1
    on df, T_w = Q_H1 - Q_series on df_w (the varying rates' count times the groups less
    one, and times the series less the groups), ĉ = T_w/df_w, and p = P(F(df, df_w) >
    (T/df)/ĉ) (P(χ²_df > T) where df_w = 0); ``within``: (T_w, df_w) to use instead (those
    of every rate, for the test of τ alone); and the H1 fit's ln τ ratio (p_0 - p_1)."""
    n = len(groups_of)
    h0, h1, each = (WhitenedFit(joint, factors, u, varying)
                    for u in ([0] * n, groups_of, range(n)))
    q0, p0 = h0_fit if h0_fit is not None else h0.fit([h0.expand(x)], *h0.bounds(lo, hi))
    x0 = np.concatenate([h0.rates(p0, 0), h0.onsets(p0)])
    starts = [h1.expand(x0)]
    if group_x is not None:
        starts.append(h1.expand(x0, dict(enumerate(group_x))))
    q1, p1 = h1.fit(starts, *h1.bounds(lo, hi))
    rates1 = {k: h1.rates(p1, g) for k, g in enumerate(groups_of)}
    qs, _ = each.fit([each.expand(np.concatenate([x0[:joint.n_shared], h1.onsets(p1)]),
                                  rates1)], *each.bounds(lo, hi))
    J1 = h1.jacobian(p1)
    # nominal degrees of freedom: the varying rates once more per group, and per series
    df, df_w = len(h1.varying) * (h1.units - 1), len(h1.varying) * (n - h1.units)
    T, T_w = max(q0 - q1, 0.0), max(q1 - min(qs, q1), 0.0)
    out = {"T": T, "df": df, "T_within": T_w, "df_within": df_w, "h0_fit": (q0, p0)}
    if df <= 0:
        return dict(out, p=None, why="no rate parameter to compare")
    out["p_scatter"] = float(stats.chi2.sf(T_w, df_w)) if df_w > 0 else None
    out["c_hat"] = T_w / df_w if df_w > 0 else None
    if within is not None:
        T_w, df_w = within
    if df_w > 0 and T_w > 0:
        scale = T_w / df_w
        out.update(scale=scale, reference=f"F({df}, {df_w})", df_reference=df_w,
                   p=float(stats.f.sf(T / df / scale, df, df_w)))
    else:  # no replicates: the model's covariance taken as it is
        scale = 1.0
        out.update(scale=scale, reference=f"chi2({df})", df_reference=0,
                   p=float(stats.chi2.sf(T, df)))
    if "tau" in joint.shared:
        j = joint.shared.index("tau")
        ia, ib = (h1._index(groups_of.index(g))[j] for g in (0, 1))
        cov = np.linalg.pinv(J1.T @ J1)
        var = cov[ia, ia] + cov[ib, ib] - 2.0 * cov[ia, ib]
        if var > 0:
            out.update(ln_tau_ratio=float(p1[ia] - p1[ib]),
                       se_ln_tau_ratio=math.sqrt(var * scale))
    return out


#: Power and level of the detectable τ ratio compare reports (:func:`detectable_ratio`).
POWER, LEVEL = 0.8, 0.05


def detectable_ratio(se: float, df: int, power: float = POWER, level: float = LEVEL) -> float:
    r"""The τ ratio r (> 1; 1/r alike) that the test of τ alone finds with probability
    ``power`` at ``level``, for a standard error ``se`` of :math:`\ln \hat r`: the test is
    the two-sided t test on ``df`` degrees of freedom (:math:`T_\tau/\hat c` on F(1, df) is
    its square), so :math:`\ln r = \delta\,` se with δ the noncentrality at which the
    noncentral t exceeds the critical value with that probability; df = 0 (the model's
    covariance taken as it is): the normal, :math:`\delta = z_{1-\alpha/2} + z_{power}`."""
    if df <= 0:
        return math.exp(se * (stats.norm.isf(level / 2) + stats.norm.ppf(power)))
    crit = stats.t.isf(level / 2, df)

    def short(ncp):
        # the far tail: below 1e-5 once ncp > 3, and NaN in scipy's nct at a large ncp
        far = float(np.nan_to_num(stats.nct.cdf(-crit, df, ncp)))
        return float(stats.nct.sf(crit, df, ncp)) + far - power

    return math.exp(se * optimize.brentq(short, 0.0, 25.0, xtol=1e-10))


def kinetic_test(joint, x, series, columns, groups_of, spec, n0s, *, rho, bounds,
                 group_x=None, runs=None, seed=SEED) -> dict:
    """The tests of the module docstring: of all rates (``p_kinetic``) and of τ alone, α
    and β_eff shared (``p_tau``). ``joint``: the shared-rates fit's
    :class:`~granmix.fit.replicates.JointObjective` and ``x`` its solution; ``series``:
    every series of both groups (σ as fitted), ``columns`` their sigma columns (per series,
    ``{quantity: σ}``), ``groups_of`` each series' group (0 or 1), ``n0s`` their lumps in
    particles; ``rho``: the measurement noise's lag-1 correlation; ``bounds``: (lo, hi) of
    the joint objective's x; ``group_x``: each group's own fit's rates (ln), as starts;
    ``runs``: kmc runs per series (None: :data:`RUNS`)."""
    runs = RUNS if runs is None else runs
    groups_of = list(groups_of)

    def covariance_at(x):
        return [whitening(o, joint.part(x, k), s, columns[k], spec, n0s[k], rho=rho,
                          runs=runs, seed=seed)
                for k, (o, s) in enumerate(zip(joint.objectives, series, strict=True))]

    # at the shared-rates fit (under H0 the plug-in; at each group's own fit the all-rates
    # test was worse calibrated: its scale ĉ had a median of 2.8, against 1.7)
    lo, hi = (np.asarray(b, dtype=float) for b in bounds)
    # along a direction the mean curves leave free, the replicates' scatter sets the point
    x, along = scatter_point(joint, np.asarray(x, dtype=float), series, columns, spec, n0s,
                             lo, hi, seed=seed)
    factors = covariance_at(x)
    for _ in range(COVARIANCE_STEPS):  # the covariance again, at the shared GLS solution
        h0 = WhitenedFit(joint, factors, [0] * len(groups_of))
        _, p0 = h0.fit([h0.expand(x)], *h0.bounds(lo, hi))
        x_gls = np.concatenate([h0.rates(p0, 0), h0.onsets(p0)])
        if along is not None:  # the mean does not move the point along the free direction
            v = np.array([along["direction"][n] for n in joint.shared])
            x_gls[:v.size] -= ((x_gls[:v.size] - x[:v.size]) @ v) * v
        x = x_gls
        factors = covariance_at(x)
    rates = nested_test(joint, factors, groups_of, x, lo, hi, group_x=group_x)
    out = {"rho": rho, "runs": runs, "p_kinetic": rates.pop("p"), "rates": rates,
           "points": sum(f.n for f in factors),
           "left_out": sum(f.left_out for f in factors), "min_alive": MIN_ALIVE,
           "scatter_point": along}
    h0_fit = rates.pop("h0_fit")
    if joint.shared == ["tau"]:  # τ is the only rate: its test is the rates' test
        out.update(p_tau=out["p_kinetic"], tau=rates)
    elif "tau" in joint.shared:
        # H0 is the same fit (every rate shared); the scale is every rate's within-group
        # scatter (its T_w on d (n - 2) df): τ alone would miss an excess along α, β_eff
        tau = nested_test(joint, factors, groups_of, x, lo, hi,
                          varying=[joint.shared.index("tau")], group_x=group_x,
                          h0_fit=h0_fit, within=(rates["T_within"], rates["df_within"]))
        tau.pop("h0_fit")
        out["p_tau"] = tau.pop("p")
        out["tau"] = tau
    tau = out.get("tau") or {}
    if tau.get("se_ln_tau_ratio") is not None:
        out["detectable_tau_ratio"] = {
            "ratio": detectable_ratio(tau["se_ln_tau_ratio"], tau["df_reference"]),
            "power": POWER, "level": LEVEL}
    return out
