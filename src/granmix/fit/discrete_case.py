r"""Particle-resolved candidates: the discrete integer-size model fitted like a moment case.

A ``d``-prefixed case of ``--cases`` (``d0:1``, ``d0.5:0.667``) is the population balance
over whole cluster sizes of :mod:`granmix.solvers.discrete` (the integer form of Eqs. 3-4
and 9 of McCoy & Madras 2005), solved at the data's own initial lump of :math:`n_0` tracer
particles: :math:`C^{(1)}_0 = 1`, :math:`C^{(0)}_0 = 1/n_0`, so that
:math:`C^{(1)}_0/C^{(0)}_0 = n_0` particles. There is no continuous mass and no
:math:`C^{(0)}_0` to choose; ``--fit-c00`` does not apply. The fitted parameters are those of
the moment cases, τ (:math:`t = t_0 + \tau\theta`, Eq. 22), α, β_eff = (N−1)β with N = 2 and
the onset :math:`t_0`.

What the model predicts is what ``granmix particles`` measures
----------------------------------------------------------------
With :math:`C^{(1)}_0 = 1` the discrete model's free-particle variable S is the fraction of
tracers that are single, and :math:`C^{(1)}/C^{(0)}` (clusters of two or more only) the
mean size of the clusters of two or more, the very definitions of ``frac_single`` and
``mean_cluster_size`` in :mod:`granmix.particles.series`.

The measured series is normalised by a random mixture, the model has none. In a random
mixture tracers still touch by chance: a fraction :math:`f_r` (``frac_single_random``) of
them is single, and the chance clusters hold :math:`m_r` (``mean_cluster_size_random``)
tracers on average. The model's free particles are the tracers that have left their
cluster and are spread at random through the bulk, so the random baseline is *added to the
model*, with chance contacts independent of the kinetics:

* a free tracer of the model is single with probability :math:`f_r`, so the predicted
  ``frac_single`` is :math:`S f_r` and the predicted normalised
  :math:`S_\mathrm{meas} = \mathrm{frac\_single}/f_r` is the model's S itself: for S (and
  the intensity) adding the baseline and fitting the normalised series are the same;
* the free tracers that touch by chance, :math:`S(1-f_r)`, form
  :math:`S(1-f_r)/m_r` chance clusters, so the predicted mean size of clusters of two or
  more is :math:`(C^{(1)} + S(1-f_r))/(C^{(0)} + S(1-f_r)/m_r)`, divided by the first
  snapshot's measured mean size for ``scale``, and the predicted ``clusters`` is
  :math:`C^{(0)} + S(1-f_r)/m_r`.

Fitting the normalised scale against :math:`C^{avg}/C^{avg}_0` alone would not do: at late
times the measured mean size tends to the chance clusters' :math:`m_r` (2-3 tracers), the
model's to the plateau of its last surviving clusters (5-11 particles); on a 400-tracer
series that gap is fifty times σ of scale. Where the series has no baseline columns
(synthetic data, another tool's CSV), :math:`f_r = 1`: no chance contacts.

Numerics and speed
------------------
Each prediction integrates the sectional grid (exact classes up to :data:`EXACT_MAX`,
:data:`SECTIONS` pivots per doubling above, numba loops, the grid grown as mass rises)
once, at every data time and its τ-shifted copy together (:class:`~.objective.Objective`),
with no error-estimate rerun; the other parameters' sensitivities are forward differences
of step :data:`FD_STEP` in ln p (the optimum for a relative tolerance :data:`RTOL`). The
local fit starts from the same (ν, λ) fitted with the moment model (the two agree while
clusters are large), a warm start that saves the grid scan of the moment cases.

Intervals
---------
A 95 % interval is the Wald interval in ln p (scaled like the moment cases' standard
errors) where the likelihood bears it out, and the profile-likelihood interval where it
does not (:func:`checked_intervals`). The reason: on a 400-tracer series of S the discrete
fit often ends in a corner of the (α, β_eff) valley, α → 0, where α has no effect. Its
column of the Jacobian vanishes, so the others' Wald intervals are taken with α held at 0,
and the likelihood is far from quadratic in them (towards small β_eff it levels off). On
kmc data at P = 400 (0:1) every interval that missed the truth was such a fit: β_eff's Wald
interval [0.22, 4.0] left out 0.05, where χ² had risen by 8.0 against a threshold of 10.5.

The check costs one solve per end: χ² is evaluated at each end of the Wald interval with
the other parameters at their conditional mean given it (the profile's own path where the
likelihood is quadratic). That χ² bounds the profile from above, so where it has risen by
less than :data:`WALD_RISE_MIN` times the threshold :math:`q^2 s^2` the profile has too:
the Wald end is too close, and the parameter's interval is its profile,
:math:`\{p: \min_\text{others}\chi^2 \le \chi^2_\min + q^2 s^2\}`, each
point a refit of the others (:func:`profile_ends`; a profile that does not reach the
threshold within a factor :data:`PROFILE_SPAN` of the estimate leaves that end open, and
the parameter unidentified). Only intervals that identify their parameter are checked;
a Wald interval that does not (an open one, or one wider than a factor
:data:`~granmix.fit.uncertainty.IDENTIFIED_SPAN`) is reported open: its finite ends lie
along a direction the data do not fix.

Ridges. A large rise along the conditional path proves nothing where another parameter is
not identified or sits at a bound (:func:`_loose`): the Jacobian then sees that parameter
on one side only, or not at all, and the profile can follow a curved ridge that the
straight conditional path leaves at once. On kmc data at P = 400 (1:0, S only) this was
every miss: fits at τ ≈ 0.1 with α at its bound or unidentified, τ's Wald interval narrow
(seed 2: [0.033, 0.44]), while refitting α and β_eff at the true τ = 2 (from twenty
starts, all to the same point, α ≈ 1000, β_eff ≈ 0.66) raised χ² by only 0.15 against a
threshold of 10.2 (at seed 20 it lowered it: the fit was a local optimum). There, each Wald
end is also checked by refits of the others, from the profile's own start and from the
best of the fit's generic grid of starts (:func:`generic_grid`, one solve each; the lower
refit kept, :class:`_RidgeProfile`), and so are the search's far
ends, a factor :data:`PROFILE_SPAN` out (a confidence set in pieces: the profile may rise
past the threshold and fall below it again). An end whose refit has risen by less than the
fraction (or, far out, the threshold itself) sends the parameter to its profile, whose
refits are made the same way; an end beyond which the profile dips below the threshold again
is open (the interval is the hull of the pieces within the search). What this cannot see is
a valley that no start of the grid reaches. A well-determined fit (the 200-point
drum-like series of the benchmark: every parameter identified and inside its bounds) keeps
its Wald intervals at the cost of the one-solve check; a fit in a corner pays the profile
of the parameters concerned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model import MixingModel
from .cases import Prediction, case_label, parse_cases
from .core import CaseFit, assess, case_warnings, fit_candidate, split
from .data import MeasuredSeries
from .objective import FAIL_RESIDUAL, Candidate, Objective
from .uncertainty import Profile

#: The model prefixes of ``--cases`` and the JSON's ``model``.
MODELS = {"m": "moments", "d": "discrete", "k": "kmc"}
#: Exact integer classes and section pivots per doubling of the grid used while fitting.
EXACT_MAX, SECTIONS = 32, 8
#: Relative tolerance of the stiff integration while fitting.
RTOL = 1e-5
#: Forward-difference step in ln p (about 3 sqrt(RTOL)).
FD_STEP = 1e-2
#: Residual evaluations of the local fit.
MAX_NFEV = 40
#: The discrete solver's options a discrete fit takes (``--option``): its grid and its
#: stiff integration; the others (``accuracy``, ``eigenmode``, ...) choose a grid by an
#: error ladder, which a fit, solving at a fixed grid, does not use.
FIT_OPTIONS = ("mode", "exact_max", "sections_per_doubling", "rtol", "atol", "integrator",
               "max_steps", "time_limit")
#: Columns of ``granmix particles`` that carry the random baseline.
BASELINE_COLUMNS = ("frac_single_random", "mean_cluster_size_random", "mean_cluster_size")
#: α and β_eff tried beside the warm start (their ratio to it).
START_FACTORS = ((1.0, 1.0), (0.1, 1.0), (1.0, 0.1))
#: The starts that do not lean on the moment fit: a grid of α and β_eff, at the warm
#: start's τ and at τ of :data:`GENERIC_TAU` (times the last measured time). A moment fit
#: at a degenerate optimum (β_eff → 0 where the moment model cannot follow the data) is no
#: guide: d0:1 on lump-400 data stopped at χ²/dof = 19 from such a start.
GENERIC_TAU = (0.1,)
GENERIC_ALPHA = (1.0, 10.0, 100.0)
GENERIC_BETA = (1e-3, 1e-2, 1e-1)
#: χ²/dof above which the fit is restarted from the next best starts (with σ columns).
RESTART_CHI2_DOF = 2.0
#: A Wald end is too close where χ², the others at their conditional mean, has risen there
#: by less than this fraction of the threshold q² s² (a quadratic likelihood: exactly 1).
WALD_RISE_MIN = 0.75
#: Residual evaluations of each refit of a profile, refits after the bracket, the relative
#: error of the rise accepted at an end, and the factor beyond which an end is left open.
PROFILE_NFEV, PROFILE_REFITS, PROFILE_RTOL, PROFILE_SPAN = 5, 3, 0.05, 100.0
#: A parameter sits at a bound where its ln p is within this of it.
AT_BOUND = 1e-3


@dataclass(frozen=True)
class CandidateSpec:
    """One entry of ``--cases``: the model (moments, discrete, kmc) and its (ν, λ)."""

    model: str
    nu: float
    lam: float

    @property
    def label(self) -> str:
        base = case_label(self.nu, self.lam)
        return base if self.model == "moments" else f"{self.model[0]}{base}"


def parse_candidates(text) -> list[CandidateSpec]:
    """``"m0:1,d0:1,0.5:0.667"`` → moment 0:1, discrete 0:1, moment 0.5:0.667.

    A bare ``nu:lam`` is the moment model; ``m`` the moment model, ``d`` the discrete
    integer-size model, ``k`` the stochastic finite batch (not available as a fit candidate).
    """
    items = text.split(",") if isinstance(text, str) else list(text)
    out: list[CandidateSpec] = []
    for item in items:
        if isinstance(item, CandidateSpec):
            spec = item
        else:
            if not isinstance(item, str):  # a (nu, lam) pair: the moment model
                nu, lam = parse_cases([item])[0]
                spec = CandidateSpec("moments", nu, lam)
            else:
                item = item.strip()
                if not item:
                    continue
                prefix = item[0].lower() if item[0].isalpha() else "m"
                if item[0].isalpha() and prefix not in MODELS:
                    raise ParameterError(f"--cases: unknown model prefix {item[0]!r} in "
                                         f"{item!r}: m (moments), d (discrete) or k (kmc)")
                nu, lam = parse_cases(item[1:] if item[0].isalpha() else item)[0]
                spec = CandidateSpec(MODELS[prefix], nu, lam)
        if spec.model == "kmc":
            raise ParameterError(f"--cases: {spec.label}: kmc ensemble-mean candidates are not "
                                 "available; use d (the discrete model at the same lump)")
        if spec in out:
            raise ParameterError(f"--cases: case {spec.label} given twice")
        out.append(spec)
    if not out:
        raise ParameterError("--cases needs at least one nu:lam pair")
    return out


def lump_particles(lump_size, c00=None) -> int:
    """The initial lump :math:`n_0 = C^{(1)}_0/C^{(0)}_0` as a whole number of particles >= 2."""
    n = lump_size if lump_size is not None else (None if c00 is None else 1.0 / c00)
    if n is None:
        raise ParameterError("a discrete candidate needs the lump size: give --lump-size "
                             "(or a series of granmix particles, whose metadata has it)")
    n = float(n)
    k = int(round(n)) if math.isfinite(n) else 0
    if k < 2 or abs(n - k) > 1e-6 * max(1.0, n):
        raise ParameterError(f"a discrete candidate needs a whole lump of >= 2 particles, got "
                             f"{n:g} (C1_0/C0_0 must be an integer)")
    return k


def random_baseline(series: MeasuredSeries) -> dict | None:
    """The random-mixture columns of ``series`` (:data:`BASELINE_COLUMNS`), or None."""
    cols = getattr(series, "columns", {}) or {}
    if not all(c in cols for c in BASELINE_COLUMNS[:2]):
        return None
    return {c: np.asarray(cols[c], dtype=float) for c in BASELINE_COLUMNS if c in cols}


def fit_settings(options: dict | None = None, rtol: float | None = None) -> dict:
    """The grid and integration of a discrete fit: the defaults (:data:`EXACT_MAX`,
    :data:`SECTIONS`, :data:`RTOL`) with the discrete solver's ``options`` that a fit takes
    (:data:`FIT_OPTIONS`, validated by the solver's declarations) applied.

    ``rtol`` (the fit function's argument) is overridden by ``options["rtol"]``.
    """
    from ..solvers import validate_options
    from ..solvers.base import solvers_of

    given = {k: v for k, v in (options or {}).items() if v is not None}
    moment_names = {n for sv in solvers_of("auto") for n in sv.options}
    refused = sorted(k for k in given if k in solvers_of("discrete")[0].options
                     and k not in FIT_OPTIONS and k not in moment_names)
    if refused:
        raise ParameterError(f"--option {refused[0]}: a discrete fit solves on a fixed grid "
                             f"and takes only {', '.join(FIT_OPTIONS)} of the discrete "
                             "solver's options")
    discrete = validate_options("discrete", {k: v for k, v in given.items()
                                             if k in FIT_OPTIONS})
    out = {"mode": "sectional", "exact_max": EXACT_MAX, "sections_per_doubling": SECTIONS,
           "rtol": RTOL if rtol is None else float(rtol), "atol": 1e-12, "integrator": "BDF",
           "max_steps": 200_000, "time_limit": None}
    out.update(discrete)
    return out


def observed(quantities, S, C0, C1, n0: int, baseline: dict | None = None, times=None,
             t_real=None) -> dict:
    r"""What ``granmix particles`` measures of a state (S, :math:`C^{(0)}`, :math:`C^{(1)}`)
    at real times ``t_real``: z of each quantity (1 − S for S and the intensity).

    ``baseline`` holds the series' random-mixture columns at its times ``times``; with it the
    free tracers' chance clusters enter as in the module docstring, without it there are
    none. The arrays may carry a leading axis of runs (the finite batch's realisations,
    :mod:`granmix.fit.kinetic`): the baseline is the same for every run.
    """
    S, C0, C1 = (np.asarray(v, dtype=float) for v in (S, C0, C1))
    if baseline is not None:
        f_r = np.interp(t_real, times, baseline["frac_single_random"])
        m_r = np.maximum(np.interp(t_real, times, baseline["mean_cluster_size_random"]), 2.0)
        chance = np.maximum(S, 0.0) * (1.0 - f_r)
        first = float(baseline.get("mean_cluster_size", [n0])[0]) or float(n0)
    else:
        chance, m_r, first = np.zeros_like(S), 2.0, float(n0)
    z = {}
    for q in quantities:
        if q in ("S", "intensity"):
            z[q] = 1.0 - S
        elif q == "scale":
            with np.errstate(divide="ignore", invalid="ignore"):
                z[q] = (C1 + chance) / (C0 + chance / m_r) / first
        elif q == "clusters":
            z[q] = C0 + chance / m_r
        else:
            raise ParameterError(f"invalid quantity {q!r}")
    return z


def predict_discrete(nu: float, lam: float, values: dict, t_eff: np.ndarray, quantities,
                     n0: int, baseline: dict | None = None, times=None,
                     rtol: float = RTOL, settings: dict | None = None) -> Prediction:
    r"""The discrete model's z of each quantity at effective times ``t_eff`` (sorted).

    ``baseline`` holds the series' random-mixture columns at its times ``times`` (real
    times; ``t_eff + t0`` is looked up there): see the module docstring for how it enters.
    ``settings``: the grid and integration (:func:`fit_settings`; default: the fit's, at
    ``rtol``).
    """
    from ..solvers.discrete.grid import auto_top, make_grid
    from ..solvers.discrete.solver import integrate

    cfg = fit_settings(None, rtol) if settings is None else settings
    model = MixingModel(alpha=values["alpha"], beta=values["beta_eff"], daughters=2, nu=nu,
                        lam=lam, c00=1.0 / n0, c10=1.0)
    theta = np.asarray(t_eff, dtype=float) / values["tau"]
    spec = {k: cfg[k] for k in ("mode", "exact_max", "sections_per_doubling")}
    grid = make_grid(n0, max_size=auto_top(n0, 8 * n0, **spec), **spec)
    run = integrate(model, theta, grid, grow=spec, rtol=cfg["rtol"], atol=cfg["atol"],
                    integrator=cfg["integrator"], compiled=True, max_steps=cfg["max_steps"],
                    time_limit=cfg["time_limit"])
    n = run.theta.size
    if n == 0:
        raise ParameterError("the discrete solver returned no rows")
    C0, C1, _ = run.moments
    t_real = theta[:n] * values["tau"] + values.get("t0", 0.0)
    z = observed(quantities, run.S, C0, C1, n0, baseline, times, t_real)
    if n < theta.size:
        z = {q: np.concatenate([v, np.full(theta.size - n, v[-1])]) for q, v in z.items()}
    return Prediction(z=z, held=theta.size - n, stopped_at=run.stopped_at, status=run.status)


def discrete_candidate(series: MeasuredSeries, nu: float, lam: float, *, n0: int, onset,
                       rtol: float = RTOL, settings: dict | None = None) -> Candidate:
    """The :class:`~.objective.Candidate` of the discrete case (ν, λ) at a lump of n0
    (``settings``: :func:`fit_settings`)."""
    cfg = fit_settings(None, rtol) if settings is None else settings
    free = ["tau", "alpha", "beta_eff"]
    fixed = {"c00": 1.0 / n0, "c10": 1.0, "daughters": 2}
    if onset == "fit":
        free.append("t0")
    elif onset:
        fixed["t0"] = float(onset)
    baseline = random_baseline(series)
    quantities, times = series.quantities, series.t

    def predict_case(values, t_eff):
        return predict_discrete(nu, lam, values, t_eff, quantities, n0, baseline, times,
                                settings=cfg)

    return Candidate(label="d" + case_label(nu, lam), free=free, fixed=fixed,
                     predict=predict_case, time_scale="tau",
                     extra={"nu": nu, "lam": lam, "method": "discrete", "n0": n0,
                            "baseline": baseline is not None, "settings": cfg})


class DiscreteObjective(Objective):
    """:class:`~.objective.Objective` whose one solve also gives the onset's column.

    Each evaluation solves at the effective times, at those times :math:`e^{h}` (ln τ
    decreased by h) and at the times with t0 increased by its step, all in one integration,
    so that the forward-difference Jacobian costs one solve per rate parameter (α, β_eff)
    and none for τ and t0.
    """

    def __init__(self, series, candidate, h):
        super().__init__(series, candidate, h)
        self._onset_shifted: dict = {}

    def _shifted_pair(self, x):
        if "t0" not in self.free:
            return super()._shifted_pair(x)
        values = self.values(x)
        key = np.asarray(x, dtype=float).tobytes()
        step = self._onset_step(values)
        te = np.maximum(self.series.t - values["t0"], 0.0)
        grids = np.concatenate([te, te * math.exp(self.h),
                                np.maximum(self.series.t - values["t0"] - step, 0.0)])
        order = np.argsort(grids, kind="stable")
        z = self.predict_values(values, grids[order])
        if len(self._onset_shifted) > 64:
            self._onset_shifted.clear()
        if z is None:
            fail = np.full(self.n, FAIL_RESIDUAL)
            self._onset_shifted[key] = fail
            return fail, fail
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        m = te.size
        parts = [self._residuals_of({q: v[inv][k * m:(k + 1) * m] for q, v in z.items()})
                 for k in range(3)]
        self._onset_shifted[key] = parts[2]
        return parts[0], parts[1]

    def _onset_step(self, values: dict) -> float:
        """The onset's difference step: :data:`FD_STEP` τ, a shift of θ by the step of ln τ
        (a step of the data's span, 0.6 time units on the benchmark's series, is a third of
        τ there: its secant put the onset's Wald interval off by a factor, and every
        parameter was then profiled)."""
        return FD_STEP * values["tau"]

    def jacobian(self, x, central: bool = False, skip=()) -> np.ndarray:
        """Forward differences; τ and t0 from the shifted copies of the base solve.

        ``skip``: parameters whose column is not needed (left 0, no solve): the one a
        profile holds fixed.
        """
        if central:
            return super().jacobian(x, central)
        x = np.asarray(x, dtype=float)
        key = x.tobytes()
        base, tau_shifted = self._pair(x)
        onset_shifted = None
        if "t0" in self.free:
            if key not in self._onset_shifted:  # evicted from the cache: solve again
                self._cache.pop(key, None)
                base, tau_shifted = self._pair(x)
            onset_shifted = self._onset_shifted[key]
        J = np.zeros((self.n, x.size))
        for j, name in enumerate(self.free):
            h = self._steps[j]
            if name in skip:
                continue
            if name == "tau":
                J[:, j] = (base - tau_shifted) / h  # tau_shifted: residuals at ln τ - h
            elif name == "t0":
                J[:, j] = (onset_shifted - base) / self._onset_step(self.values(x))
            else:
                xp = x.copy()
                xp[j] += h
                J[:, j] = (self._pair(xp)[0] - base) / h
        return J


class _HeldObjective:
    """``obj`` whose Jacobian leaves out the column of the parameter a profile holds."""

    def __init__(self, obj: DiscreteObjective, held: str):
        self.obj, self.held = obj, (held,)

    def __call__(self, x):
        return self.obj(x)

    def jacobian(self, x, central: bool = False):
        return self.obj.jacobian(x, central, skip=self.held)


def _starts(obj: Objective, start: dict, generic: bool = True) -> list[np.ndarray]:
    """The warm start, a few (α, β_eff) around it and (``generic``) the generic grid
    (:func:`generic_grid`, with τ also at the warm start's), best first by χ²."""
    cand = obj.candidate
    points = [cand.to_x({k: v[k] for k in cand.free})
              for v in (dict(start, alpha=start["alpha"] * fa, beta_eff=start["beta_eff"] * fb)
                        for fa, fb in START_FACTORS)]
    points += generic_grid(obj, points[0]) if generic else []
    trials = []
    for x in points:
        r = obj(x)
        trials.append((float(r @ r), x))
    trials.sort(key=lambda c: c[0])
    return [x for _, x in trials]


def _multistart(series: MeasuredSeries, cand: Candidate, obj: Objective, starts, *,
                k: int, max_nfev: int, n_best: int = 2):
    """Fit from the ``n_best`` best starts; while χ²/dof > :data:`RESTART_CHI2_DOF` (with
    σ), again from the next ``n_best``, up to three rounds: the lowest χ² is kept."""
    best = None
    dof = max(1, series.n_points - series.n_censored - k)
    for r in range(3):
        group = starts[r * n_best:(r + 1) * n_best]
        if not group:
            break
        fitted = fit_candidate(series, cand, group, h=FD_STEP, k_eff=k, max_nfev=max_nfev,
                               obj=obj)
        if best is None or fitted.result.cost < best.result.cost:
            best = fitted
        if not series.has_sigma or 2.0 * best.result.cost / dof <= RESTART_CHI2_DOF:
            break
    return best


def warm_start(moment_fit: CaseFit | None, series: MeasuredSeries, onset) -> dict:
    """Start values from the moment fit of the same (ν, λ), or the moment fits' defaults."""
    v = {"tau": 0.1 * float(series.t.max()) or 1.0, "alpha": 1.0, "beta_eff": 1e-2,
         "t0": 0.0}
    if moment_fit is not None:
        v.update({k: float(moment_fit.values[k]) for k in ("tau", "alpha", "beta_eff", "t0")
                  if k in moment_fit.values})
    if onset == "fit":
        v["t0"] = min(max(v["t0"], 0.0), 0.45 * float(series.t.max()))
    return v


def fit_discrete_case(series: MeasuredSeries, nu: float, lam: float, *, n0: int,
                      onset=0.0, start: dict | None = None, rtol: float = RTOL,
                      max_nfev: int = MAX_NFEV, options: dict | None = None,
                      generic_starts: bool = True, profiled=(),
                      intervals: bool = True) -> CaseFit:
    r"""Fit the discrete integer-size model (ν, λ) at a lump of ``n0`` particles.

    Parameters
    ----------
    series : MeasuredSeries
        The data; its random-baseline columns are used when present (module docstring).
    nu, lam : float
        Mass exponents of breakage and of attachment/detachment (Eq. 8).
    n0 : int
        The initial lump in particles (:math:`C^{(1)}_0/C^{(0)}_0`).
    onset : "fit", float or None
        As for the moment cases: :math:`t = t_0 + \tau\theta`.
    start : dict, optional
        tau, alpha, beta_eff (and t0): the warm start (default: :func:`warm_start` of no
        moment fit).
    rtol : float
        Relative tolerance of the stiff integration.
    max_nfev : int
        Residual evaluations of the local fit.
    options : dict, optional
        The discrete solver's options of :data:`FIT_OPTIONS` (``--option``): the grid
        (``mode``, ``exact_max``, ``sections_per_doubling``) and the integration (``rtol``
        overrides ``rtol``, ``atol``, ``integrator``, ``max_steps``, ``time_limit``); options
        of the moment solvers are ignored here (:func:`fit_settings`).
    generic_starts : bool
        Also try the generic grid of α and β_eff (:data:`GENERIC_ALPHA`, ...); False starts
        from ``start`` and the few points around it only (a refit from a fit of the same
        data, as the second stage of :mod:`granmix.fit.kinetic`).
    profiled : sequence of str
        Parameters whose 95 % interval is the profile likelihood's (each point a refit of
        the others, :func:`granmix.fit.uncertainty.profile_interval`) whatever their Wald
        interval; some tens of solves each. The others keep the Wald interval in ln p where
        the likelihood bears it out, and get their profile where it does not
        (:func:`checked_intervals`, the module docstring's "Intervals").
    intervals : bool
        False keeps every Wald interval unchecked, for a fit whose intervals nobody reads
        (the replicates' single fits that only start compare's joint fits); the values and
        χ² are the same either way (the setting of :func:`fit_spec`, for both models).

    Returns
    -------
    CaseFit
        With ``model_kind = "discrete"`` and label ``d<nu>:<lam>``.
    """
    cfg = fit_settings(options, rtol)
    cand = discrete_candidate(series, nu, lam, n0=n0, onset=onset, settings=cfg)
    k = len(cand.free)
    if series.n_points - series.n_censored <= k:
        raise ParameterError(f"{series.source}: {series.n_points} data points but {k} "
                             f"parameters to fit for case {cand.label}")
    obj = DiscreteObjective(series, cand, FD_STEP)
    starts = _starts(obj, start or warm_start(None, series, onset), generic_starts)
    fitted = _multistart(series, cand, obj, starts, k=k, max_nfev=max_nfev)
    a = assess(series, fitted, k, None, profiled=tuple(profiled))
    notes = checked_intervals(fitted, a, skip=tuple(profiled)) if intervals else []
    fixed = {key: (float(v) if key != "daughters" else v) for key, v in cand.fixed.items()}
    warnings = case_warnings(fitted, a, [], None, series.quantities, None) + notes
    if series.metadata and not cand.extra["baseline"] and any(
            q in ("scale", "clusters") for q in series.quantities):
        warnings.append("no random-baseline columns (frac_single_random, "
                        "mean_cluster_size_random): the scale is predicted without chance "
                        "contacts")
    fit = CaseFit(nu=nu, lam=lam, method="discrete", params=a.params, fixed=fixed,
                  not_identifiable=[], criteria=a.criteria, correlation=a.corr, z=fitted.z,
                  residuals=split(series, fitted.r), gof=a.gof, warnings=warnings,
                  success=bool(fitted.result.success), message=str(fitted.result.message),
                  nfev=obj.nfev, starts=fitted.starts, held=fitted.held, c00_input=1.0 / n0,
                  solver_options={k: v for k, v in cfg.items() if v is not None},
                  model_kind="discrete", name=cand.label,
                  predictor=lambda values, te, _c=cand: _c.predict(values, te))
    fit.tail = _tail(series, fit)
    return fit


def checked_intervals(fitted, a, skip=()) -> list[str]:
    r"""Keep each Wald interval of ``a.params`` that the likelihood bears out; replace the
    others by their profile interval (module docstring, "Intervals"). Returns warnings.

    A Wald interval that identifies its parameter is checked at both ends: χ² is evaluated
    where the others follow their conditional mean (one solve per end). Where it has risen
    there by less than :data:`WALD_RISE_MIN` times the threshold :math:`q^2 s^2`, the
    profile has too (it is lower still), the end is too close, and the parameter's interval
    is its profile (:func:`profile_ends`). Where another parameter is not identified or sits
    at a bound (:func:`_loose`), that solve proves nothing (the profile may follow a ridge
    the conditional path leaves): each end is also checked by a refit of the others from
    the fit's generic grid too (:func:`generic_grid`, :class:`_RidgeProfile`), and so is each
    point of the profile.
    ``skip``: parameters already profiled. A Wald interval that does not identify its
    parameter is reported open (None, None): its finite ends, taken along a direction the
    data do not fix, would say more than the data do (a profile interval keeps the end it
    found).
    """
    from . import uncertainty as unc
    from .core import Estimate
    from .objective import LINEAR

    obj, x = fitted.obj, np.asarray(fitted.x, dtype=float)
    r0 = obj(x)
    chi2_min = float(r0 @ r0)
    delta = a.s2 * a.z95 ** 2
    notes: list[str] = []
    unc.open_unidentified(a.params, [n for n in a.params if n not in skip], LINEAR)
    for j, name in enumerate(obj.free):
        est = a.params[name]
        linear = name in LINEAR
        if name in skip or not unc.identified(est.ci95, linear):
            continue  # open, or wider than a factor IDENTIFIED_SPAN: reported open
        ridge = any(_loose(a, x, i, fitted.lo, fitted.hi) for i in range(x.size) if i != j)
        prof = _RidgeProfile(_HeldObjective(obj, name), x, j, fitted.lo, fitted.hi, a.cov,
                             max_nfev=PROFILE_NFEV,
                             ridge_starts=generic_grid(obj, x, held=j) if ridge else ())
        at = _Memo(prof)
        if _wald_holds(obj, x, j, a, chi2_min, delta, fitted.lo, fitted.hi,
                       at if ridge else None):
            continue
        ci = profile_ends(prof, x[j], chi2_min, delta, a.z95 * float(a.se_x[j]), linear,
                          at=at, far_probe=ridge)
        a.params[name] = Estimate(est.value, est.stderr, ci, unc.identified(ci, linear))
        if prof.best_found[0] < chi2_min - 1e-6 * max(1.0, chi2_min):
            notes.append(f"the profile of {name} found a better fit (chi2 "
                         f"{prof.best_found[0]:.6g} < {chi2_min:.6g}): the optimum may be "
                         "local")
    return notes


def _loose(a, x, i, lo, hi) -> bool:
    """Whether parameter i is not identified or sits within :data:`AT_BOUND` of a bound
    (where the Jacobian, and so the Wald intervals of the others, sees only one side)."""
    from . import uncertainty as unc
    from .objective import LINEAR

    name = list(a.params)[i]
    near = min(x[i] - lo[i], hi[i] - x[i]) < AT_BOUND
    return near or not unc.identified(a.params[name].ci95, name in LINEAR)


def generic_grid(obj, x, held: int | None = None) -> list[np.ndarray]:
    """The fit's generic grid of starts, in ln p (the onset as itself): τ at ``x``'s value
    and at :data:`GENERIC_TAU` times the last measured time, α over :data:`GENERIC_ALPHA`,
    β_eff over :data:`GENERIC_BETA`, any other parameter (the onset) at ``x``'s value;
    τ outermost, in the order of ``obj.free``.

    The fit's starts (:func:`_starts`, ``x`` the warm start) and a ridge profile's
    (:class:`_RidgeProfile`, ``x`` the estimate) are both this grid; ``held``: the index
    of the parameter a profile holds, left out of each point (the points are then starts
    of the others).
    """
    import itertools

    t_max = float(obj.series.t.max()) or 1.0
    axes = {"tau": (x[obj.free.index("tau")],
                    *(math.log(f * t_max) for f in GENERIC_TAU)),
            "alpha": tuple(math.log(v) for v in GENERIC_ALPHA),
            "beta_eff": tuple(math.log(v) for v in GENERIC_BETA)}
    return [np.array(c) for c in itertools.product(
        *(axes.get(n, (x[i],)) for i, n in enumerate(obj.free) if i != held))]


class _RidgeProfile(Profile):
    """:class:`~granmix.fit.uncertainty.Profile` whose refits also start from the ridge
    starts.

    Each point is refitted twice: from the profile's own start (the better of the
    conditional mean and the previous refit) and from the ridge start of lowest χ² there
    (one solve each); the lower refit is kept, and the next refit starts from it. So no
    point is above what either refit alone gives. (Refitting from the start of lowest χ²
    only, the first version, can end higher than the profile's own refit: it closed an end
    of a 0:1 trial that was open; a start can also be high and still lead down the ridge.)
    """

    def __init__(self, obj, x_best, j, lo, hi, cov=None, max_nfev: int = 30, ridge_starts=()):
        super().__init__(obj, x_best, j, lo, hi, cov, max_nfev=max_nfev)
        self.ridge = [np.asarray(y, dtype=float) for y in ridge_starts]

    def __call__(self, xj: float) -> float:
        chi2 = super().__call__(xj)
        if not self.ridge:
            return chi2
        lo, hi = self.lo[self.others], self.hi[self.others]
        first, best_y, best = self.y.copy(), None, math.inf
        for y in self.ridge:
            y = np.clip(y, lo + 1e-9, hi - 1e-9)
            r = self.obj(self.full(xj, y))
            if float(r @ r) < best:
                best_y, best = y, float(r @ r)
        again = self.refit(xj, best_y)
        if again >= chi2:
            self.y = first
        return min(chi2, again)


class _Memo:
    """``prof(xj)``, each value's refit made once (the check's refit at a Wald end is the
    profile's first point there)."""

    def __init__(self, prof):
        self.prof, self.done = prof, {}

    def __call__(self, xj: float) -> float:
        if xj not in self.done:
            self.done[xj] = self.prof(xj)
        return self.done[xj]


def _wald_holds(obj, x, j, a, chi2_min, delta, lo, hi, refit=None) -> bool:
    """Whether χ² at both Wald ends of parameter j has risen by at least
    :data:`WALD_RISE_MIN` times ``delta``: with the others at their conditional mean (one
    solve) and, given ``refit`` (the profile at a value of parameter j), refitted too (an
    end at a bound is not checked)."""
    cov = a.cov
    slope = cov[:, j] / cov[j, j] if cov[j, j] > 0 else np.eye(x.size)[j]
    for sign in (-1.0, 1.0):
        end = x[j] + sign * a.z95 * float(a.se_x[j])
        if not lo[j] < end < hi[j]:
            continue
        y = np.clip(x + slope * (end - x[j]), lo + 1e-9, hi - 1e-9)
        r = obj(y)
        rise = float(r @ r) - chi2_min
        if rise < WALD_RISE_MIN * delta:
            return False
        if refit is not None and refit(end) - chi2_min < WALD_RISE_MIN * delta:
            return False
    if refit is not None and obj.free[j] != "t0":  # a ridge may dip again farther out
        return all(refit(far) - chi2_min >= delta for far in _far_ends(x[j], j, lo, hi))
    return True


def _far_ends(x_hat: float, j: int, lo, hi) -> list[float]:
    """The ends of a profile's search for a log parameter: a factor :data:`PROFILE_SPAN`
    either side of the estimate, or the bound (none for the onset)."""
    d = math.log(PROFILE_SPAN)
    return [max(x_hat - d, float(lo[j])), min(x_hat + d, float(hi[j]))]


def profile_ends(prof, x_hat: float, chi2_min: float, delta: float, d_wald: float,
                 linear: bool, at=None, far_probe: bool = False) -> list:
    """The 95 % profile interval of ``prof``'s parameter (None for an open end).

    Per side: a refit at the Wald end; where the profile has not risen by ``delta`` there,
    one at :data:`PROFILE_SPAN` (a factor, or the bound); an end beyond that is open.
    The crossing is then narrowed by :data:`PROFILE_REFITS` refits (interpolation in the
    square root of the rise, geometric bisection in a wide bracket). ``at``: the profile as
    a function of the parameter (default ``prof`` itself; a :class:`_Memo` of it).
    ``far_probe`` (a profile along a ridge): an end whose profile falls below the
    threshold again at the search's end is open, the hull of a confidence set in pieces.

    The interval around the search is the moment cases'
    (:func:`~granmix.fit.uncertainty.profile_interval`: each side from the best point
    found, the back-transform, the onset's bound); the search is not. Each refit here is
    a discrete solve, so it spends at most five refits a side, within a factor 100, to 5 %
    of the threshold, where the moment cases' search tries secant steps, then steps out by
    doubling from a clamped first step and bisects (up to 14 refits, a factor 1e4, 2 %).
    Each refit starts from the previous one, so the ends depend on the points tried: one
    search for both would move every profiled interval of one model or the other.
    """
    from .uncertainty import profile_interval

    at = prof if at is None else at

    def end(sign, bound):
        d_max = abs(bound - x_hat)
        if not linear:
            d_max = min(d_max, math.log(PROFILE_SPAN))
        d = _profile_side(lambda dd: at(x_hat + sign * dd) - chi2_min, delta,
                          min(d_wald, d_max), d_max)
        if (far_probe and not linear and d is not None and d < d_max
                and at(x_hat + sign * d_max) - chi2_min < delta):
            d = None  # the profile dips below the threshold again farther out: open
        return None if d is None else x_hat + sign * d

    return profile_interval(prof, x_hat, chi2_min, delta, d_wald, linear, end=end)


def _profile_side(rise, delta: float, d1: float, d_max: float) -> float | None:
    """Distance at which ``rise(d)`` reaches ``delta``, or None (not within ``d_max``)."""
    r1 = rise(d1)
    if r1 >= delta:
        inside, outside = (0.0, 0.0), (d1, r1)
    elif d1 >= d_max:
        return None
    else:
        r_far = rise(d_max)
        if r_far < delta:
            return None
        inside, outside = (d1, max(r1, 0.0)), (d_max, r_far)
    for _ in range(PROFILE_REFITS):
        d = _crossing(inside, outside, delta)
        r = rise(d)
        if abs(r - delta) <= PROFILE_RTOL * delta:
            return d
        if r < delta:
            inside = (d, max(r, 0.0))
        else:
            outside = (d, r)
    return _crossing(inside, outside, delta)


def _crossing(inside, outside, delta: float) -> float:
    """Next trial distance in the bracket (inside, outside) of (distance, rise)."""
    from .uncertainty import sqrt_crossing

    (da, _), (db, _) = inside, outside
    if da > 0.0 and db > 4.0 * da:
        return math.sqrt(da * db)
    return sqrt_crossing(inside, outside, delta)


def _tail(series: MeasuredSeries, fit: CaseFit) -> list[dict]:
    """The tail slopes of data and fit; Table 1's laws are the moment model's, left out."""
    from .core import noise_sd
    from .tail import tail_comparison

    out = tail_comparison(series, fit, noise_sd(series, fit))
    for entry in out:
        entry.pop("table1", None)
        entry.pop("data_last", None)
    return out


def fit_spec(series: MeasuredSeries, spec: CandidateSpec, moment_fits: dict, *, c00: float,
             lump_size, fit_c00: bool, onset, rtol: float, n_starts=None,
             options: dict | None = None, intervals: bool = True) -> CaseFit:
    """Fit one entry of ``--cases``; a discrete one starts from the moment fit of its (ν, λ).

    ``options``: solver options of the moment fits (validated ones, as ``fit_case`` takes).
    ``intervals``: False for a fit whose intervals nobody reads (the single fits that only
    start compare's joint fits): a moment case then takes Wald intervals (no profile of τ
    and t0), a discrete one leaves its Wald intervals unchecked; values and χ² are the
    same either way.

    ``moment_fits`` maps (ν, λ) to the moment fits made so far (filled here); where the
    same (ν, λ) has no moment fit yet, one is made as the warm start and not reported.
    """
    from . import fit_case  # the package's name, which tests may replace

    key = (spec.nu, spec.lam)
    if spec.model == "moments":
        f = fit_case(series, spec.nu, spec.lam, c00=c00, fit_c00=fit_c00, onset=onset,
                     rtol=rtol, n_starts=n_starts, options=options,
                     **({} if intervals else {"profiled": ()}))
        moment_fits[key] = f
        return f
    n0 = lump_particles(lump_size)
    if key not in moment_fits:
        try:
            moment_fits[key] = fit_case(series, spec.nu, spec.lam, c00=1.0 / n0,
                                        onset=onset, rtol=rtol, n_starts=n_starts,
                                        options=options)
        except ParameterError:
            moment_fits[key] = None
    return fit_discrete_case(series, spec.nu, spec.lam, n0=n0, onset=onset,
                             start=warm_start(moment_fits[key], series, onset),
                             options=options, intervals=intervals)


def fit_each(specs, fit_one, *, desc: str, progress: bool | None = None) -> tuple[list, list]:
    """``fit_one(spec)`` for every candidate, with a progress bar: (fits, failed).

    A candidate whose solver fails (:class:`~.core.CaseFitError`) is listed in ``failed``
    and the others are ranked; with one candidate, or when none can be fitted, it raises.
    """
    from tqdm.auto import tqdm

    from .core import CaseFitError

    fits, failed, labels = [], [], []
    bar = tqdm(specs, desc=desc, unit="case", leave=False,
               disable=None if progress is None else not progress)
    for spec in bar:
        bar.set_postfix_str(spec.label)
        try:
            fits.append(fit_one(spec))
        except CaseFitError as exc:  # one candidate's solver fails: rank the others
            if len(specs) == 1:
                raise
            failed.append({"nu": spec.nu, "lam": spec.lam, "message": str(exc)}
                          | ({} if spec.model == "moments" else {"model": spec.model}))
            labels.append(spec.label)
    bar.close()
    if not fits:
        raise ParameterError("no case could be fitted: " + "; ".join(
            f"{label}: {f['message']}" for label, f in zip(labels, failed, strict=True)))
    return fits, failed


def exponential_baselines(series: MeasuredSeries, onset) -> list[CaseFit]:
    """The exponential curve, and its delayed form when the onset is fitted."""
    from .baseline import fit_baseline

    return [fit_baseline(series)] + ([fit_baseline(series, onset=True)] if onset == "fit"
                                     else [])
