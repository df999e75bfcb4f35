r"""Many parameter sets at once: :func:`solve_batch` and the measures of a solution.

:func:`solve_batch` solves a sequence of :class:`~granmix.model.MixingModel` on one θ grid and
returns an :class:`xarray.Dataset` with dims ``(point, theta)``:

* ν = 1, λ ∈ {0, 1} (and any integer case with ``method="moments"``): the moment ODEs,
  Eqs. 23-27 and 34-36 in the log variables of :mod:`granmix.solvers.moments`, integrated
  for all points in parallel by a compiled Dormand-Prince 8(5,3) integrator
  (:mod:`granmix.solvers._batch_numba`) at a relative tolerance ``rtol`` (default 1e-8);
  a point that spends its step budget (a stiff corner) is solved again by the scalar
  ``moments`` solver, and counted in ``attrs["fallbacks"]``;
* ν = 0, λ ∈ {0, 1}: the closed forms of Eqs. 28-33 evaluated over numpy arrays of all
  these points at once (:mod:`granmix.solvers._batch_closed`; the same formulas as
  :mod:`granmix.solvers.analytic`), the mixing time by inverting them and the horizon by
  vectorised root finding; :math:`C^{(2)}` from its linear equation, point by point, where
  ``second_moment`` is on;
* every other point (QMOM, discrete, or a method named explicitly): the ordinary solvers
  through :func:`granmix.solve`, with ``options`` passed on.

Besides the moments on the grid (``C0``, ``C1``, ``S``, ``Cavg``, ``Cavg_norm``, ``C2``
where it closes) the Dataset carries, per point, the measures of the solution itself, not
of the grid (:data:`MEASURES`):

``mixing_time``
    first θ with :math:`S \ge S_{target}`, found by root finding;
``horizon``
    the validity horizon, first θ with :math:`C^{avg} = 1`, found by root finding;
``clusters_max``, ``theta_clusters_max``
    the largest :math:`C^{(0)}` on [0, θ_end] and where it lies (Fig. 5a), by maximisation;
``intensity_end``, ``scale_end``
    :math:`C^{(1)}` and :math:`C^{avg}/C^{avg}_0` at θ_end;
``tail_exponent``, ``tail_rate``
    the tail law of :math:`C^{(1)}` at θ_end: with :math:`k = -d\ln C^{(1)}/d\theta`, a power
    law :math:`C^{(1)}\sim\theta^{p}` reports :math:`p = -\theta k` (Table 1's exponent) and
    an exponential decay :math:`e^{-k\theta}` its rate k; each is NaN where the other law
    holds (k falls tenfold over the last decade for a power law, stays for an exponential);
``theta_end``, ``dispersal_time``
    the last θ solved, and θ where the cluster mass reached zero (λ = 0, C1_0 < 1).

``mixing_status`` (:data:`MIXING_STATUS`) says why a mixing time is missing or doubtful,
``status`` (:data:`STATUS`) how each solve ended.

For the ordinary solvers (:func:`solution_measures`) the measures are refined locally with
the solver itself: the grid brackets each crossing or maximum, then two zooms of 257 points
narrow the bracket by a factor :math:`256^2` before the last interpolation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ParameterError
from ..model import MixingModel
from ..result import DISPERSED, STOPPED_OVERFLOW, SUCCESS
from . import choose_method, solve
from .base import check_theta, declared_options, validate_options

#: Per-point measures, in output order.
MEASURES = ("mixing_time", "horizon", "clusters_max", "theta_clusters_max", "intensity_end",
            "scale_end", "tail_exponent", "tail_rate", "theta_end", "dispersal_time")
#: ``mixing_status`` codes.
MIXING_STATUS = ("reached", "reached past the validity horizon", "not reached by theta_max",
                 "never reached: target above the final S", "solver stopped before the target")
#: ``status`` codes.
STATUS = ("success", "dispersed", "stopped: overflow", "stopped early")
#: Methods by code in the ``method`` variable.
METHOD_CODES = ("batch-moments", "analytic", "moments", "qmom", "discrete", "kmc")
_ZOOM_POINTS = 257
#: The compiled integrator holds each step's error to rtol x this. With DOP853 in the log
#: variables (and stiff steps ending on grid points) per-step control at rtol itself leaves a
#: global error of C1 over θ to 1e4 of about rtol/40 for the median random ν = 1 point and
#: about rtol for the 99th percentile (benchmarks/bench_sweep.py); the 5(4) pair needed
#: rtol/100 for that.
LOCAL_TOLERANCE = 1.0
#: ln C0 where the compiled integrator stops (overflow), and below which ln C1 has no tail.
LOG_OVERFLOW = 690.0
#: An interior maximum of C0 counts where it stands above both ends by this much in ln C0;
#: otherwise C0 rises to a plateau (or falls from the start) and the maximum is at an end.
PLATEAU = 1e-7


def largest_cluster_number(log_start, log_end, theta_end, log_interior=-math.inf,
                           theta_interior=math.nan):
    """(max C0, θ of it) from ln C0 at both ends of [0, θ_end] and at an interior maximum
    (scalars or arrays of points)."""
    with np.errstate(over="ignore", invalid="ignore"):
        log_start, log_end = np.asarray(log_start, float), np.asarray(log_end, float)
        log_interior = np.asarray(log_interior, float)
        interior = log_interior > np.maximum(log_start, log_end) + PLATEAU
        start = log_start >= log_end
        value = np.exp(np.where(interior, log_interior, np.where(start, log_start, log_end)))
        where = np.where(interior, theta_interior, np.where(start, 0.0, theta_end))
    if value.ndim == 0:
        return float(value), float(where)
    return value, where


def initial_rates(model: MixingModel) -> dict[str, float]:
    r"""The rates at which each process first acts, at θ = 0 (Eqs. 23, 24).

    Breakage :math:`(N-1)\beta\,C^{(\nu)}_0/C^{(0)}_0 = (N-1)\beta\,(C^{avg}_0)^\nu`
    (for ν = 1 and the base case, 500), aggregation :math:`\alpha C^{(0)}_0`, and the
    detachment of particles :math:`C^{(\lambda)}_0/C^{(1)}_0 = (C^{avg}_0)^{\lambda-1}`.
    """
    cavg0 = model.cavg0
    return {"breakage": model.beta_eff * cavg0 ** model.nu,
            "aggregation": model.alpha_eff * model.c00,
            "detachment": (cavg0 ** (model.lam - 1.0)) if model.detachment else 0.0}


def default_theta_min(models: MixingModel | Sequence[MixingModel]) -> float:
    """The start of a log θ grid that resolves the fastest initial rate of every model.

    A twentieth of the shortest initial time scale 1/rate (:func:`initial_rates`), rounded
    down to a power of ten: 1e-4 for ν = 1 at the paper's base values.
    """
    if isinstance(models, MixingModel):
        models = [models]
    fastest = max((max(initial_rates(m).values()) for m in models), default=0.0)
    fastest = max(fastest, 1e-300)
    return 10.0 ** math.floor(math.log10(0.05 / fastest) + 1e-9)


#: Fields of a model read by the compiled integrator, in the columns of :func:`_model_table`.
_TABLE = ("nu", "lam", "alpha_eff", "beta_eff", "c00", "c10", "attachment", "detachment")


def _model_table(models: Sequence[MixingModel]) -> dict[str, np.ndarray]:
    """The fields of :data:`_TABLE` as arrays over the models (one pass over the objects)."""
    rows = np.array([tuple(getattr(m, f) for f in _TABLE) for m in models],
                    dtype=float).reshape(len(models), len(_TABLE))
    table = {name: rows[:, k] for k, name in enumerate(_TABLE)}
    table["attachment"] = table["attachment"] > 0
    table["detachment"] = table["detachment"] > 0
    return table


def _params_table(table: dict, target_S: float) -> np.ndarray:
    """Parameter rows of the compiled integrator (the P_* layout), one per model."""
    from . import _batch_numba as nb

    c10, att, det = table["c10"], table["attachment"], table["detachment"]
    rows = np.zeros((c10.size, nb.N_PARAMS))
    rows[:, nb.P_B], rows[:, nb.P_A], rows[:, nb.P_C10] = (table["beta_eff"],
                                                           table["alpha_eff"], c10)
    rows[:, nb.P_ATT], rows[:, nb.P_DET] = att, det
    rows[:, nb.P_NU], rows[:, nb.P_LAM] = table["nu"], table["lam"]
    rows[:, nb.P_MODE] = np.select(
        [~det, ~att, c10 == 1.0, c10 < 1.0],
        [nb.MODE_CONSTANT, nb.MODE_LINEAR, nb.MODE_UNIT, nb.MODE_DISPERSING],
        nb.MODE_SATURATING)
    # I_d, where C1 reaches 0 for lam = 0 (numerics.log_moments.dispersal_integral)
    with np.errstate(divide="ignore", invalid="ignore"):
        i_d = np.where(att, -np.log1p(-np.minimum(c10, 1.0)), c10)
        gap = c10 - target_S
        # above C1_0 the target is never reached (NaN never crosses); at C1_0, at dispersal
        rows[:, nb.P_LTARGET] = np.where(gap > 0, np.log(np.maximum(gap, 1e-300)),
                                         np.where(gap == 0, -np.inf, np.nan))
    rows[:, nb.P_ID] = np.where(det & (table["lam"] == 0) & (~att | (c10 < 1.0)), i_d, -1.0)
    return rows


def _params_row(model: MixingModel, target_S: float) -> np.ndarray:
    return _params_table(_model_table([model]), target_S)[0]


def tail_law(rate_end, rate_tenth, theta_end):
    r"""(exponent, rate) of the tail of :math:`C^{(1)}` from :math:`k = -d\ln C^{(1)}/d\theta`
    at θ_end and θ_end/10 (scalars or arrays of points): a power law where k fell more than
    :math:`\sqrt{10}`-fold over the decade (exponent :math:`-\theta k`, rate NaN), an
    exponential otherwise (rate k, exponent NaN); both NaN where C1 does not decay (it levels
    off where C1_0 > 1): :math:`\theta k < 10^{-3}` at the end, less than 0.1 % per e-fold
    of θ."""
    k, k10, t = (np.asarray(v, float) for v in (rate_end, rate_tenth, theta_end))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        decays = (k > 0) & (k10 > 0) & (t > 0) & (t * k >= 1e-3)
        power = decays & (k / k10 < 10 ** -0.5)
        exponent = np.where(power, -t * k, np.nan)
        rate = np.where(decays & ~power, k, np.nan)
    if exponent.ndim == 0:
        return float(exponent), float(rate)
    return exponent, rate


def mixing_status(mixing_time, horizon, status, c10, attachment, detachment, target_S):
    """``mixing_status`` codes (:data:`MIXING_STATUS`), for scalars or arrays of points.

    The θ → ∞ mixing effectiveness C1_0 - :func:`granmix.rates.final_intensity` (over arrays)
    is min(C1_0, 1), all of C1_0 without attachment, 0 without detachment: a target at or
    above it is never reached (except S = C1_0 < 1, reached when the mass disperses)."""
    c10, attachment, detachment = (np.asarray(v) for v in (c10, attachment, detachment))
    s_final = np.where(~detachment, 0.0, np.where(attachment, np.minimum(c10, 1.0), c10))
    with np.errstate(invalid="ignore"):
        reached = np.isfinite(mixing_time)
        late = reached & np.isfinite(np.asarray(horizon, float)) & (
            np.asarray(mixing_time, float) > np.asarray(horizon, float))
        never = (target_S >= s_final) & ~((target_S == c10) & (c10 < 1))
        stopped = np.isin(status, (2, 3))
    return np.where(reached, np.where(late, 1, 0),
                    np.where(never, 3, np.where(stopped, 4, 2))).astype(np.int8)


def _empty_point(n_theta: int) -> dict:
    out = {m: math.nan for m in MEASURES}
    out.update(log_c0=np.full(n_theta, math.nan), log_c1=np.full(n_theta, math.nan),
               C2=None, status=0, mixing_status=0, method=0, steps=0)
    return out


def _finish_point(model, out, rate_end, rate_tenth, target_S):
    """Tail law, end values and mixing status from the log moments at the end."""
    out["tail_exponent"], out["tail_rate"] = tail_law(rate_end, rate_tenth, out["theta_end"])
    out["mixing_status"] = int(mixing_status(
        out["mixing_time"], out["horizon"], out["status"], model.c10, model.attachment,
        model.detachment, target_S))


# --- the ν = 0 closed forms ----------------------------------------------------------------
def _closed_form_points(models, theta, target_S, second_moment, rtol) -> dict:
    """The columns of ν = 0 points from the closed forms over the whole batch
    (:mod:`granmix.solvers._batch_closed`); C2, where asked for, from its linear equation
    integrated point by point."""
    from . import analytic
    from ._batch_closed import closed_form_points

    table = _model_table(models)
    part = closed_form_points(table, _params_table(table, target_S), theta, target_S)
    if second_moment:
        c2 = np.full((len(models), theta.size), math.nan)
        for p, model in enumerate(models):
            inside = theta <= part["theta_end"][p]
            t_disp = part["dispersal_time"][p]
            values, _ = analytic.second_moment_linear(
                model, theta[inside], t_disp if math.isfinite(t_disp) else None,
                max(rtol, 2.3e-14))
            if values is not None:
                c2[p, inside] = values
                if math.isfinite(t_disp):  # no cluster mass left: C2 = 0, as C0 and C1
                    c2[p, ~inside] = 0.0
        part["C2"] = c2
    return part


# --- the ordinary solvers, refined locally -------------------------------------------------
def solution_measures(model: MixingModel, theta, method: str = "auto", target_S: float = 0.99,
                      result=None, **options) -> dict:
    """The measures of :data:`MEASURES` for one model from an ordinary solver.

    Each crossing (mixing time, horizon) and the maximum of C0 is bracketed on ``theta``,
    then refined with two zooms of the solver on 257 points inside the bracket; the tail
    rate is a second-order difference of ln C1 over 1e-4 θ_end. Returns the measures with
    ``status``, ``mixing_status`` and the solved ``result``.
    """
    theta = check_theta(theta)
    name = choose_method(model) if method == "auto" else method
    if method == "auto":  # options checked for every candidate: this one takes its own
        options = declared_options(name, options)
    res = solve(model, theta, method=name, **options) if result is None else result
    with np.errstate(divide="ignore", invalid="ignore"):  # ln 0 = -inf where mass is gone
        return _refined_measures(model, theta, name, target_S, res, options)


def _refined_measures(model, theta, name, target_S, res, options):
    out = _empty_point(theta.size)
    out["method"] = METHOD_CODES.index(name) if name in METHOD_CODES else len(METHOD_CODES)
    n = res.theta.size
    with np.errstate(divide="ignore"):
        out["log_c0"][:n], out["log_c1"][:n] = np.log(res.C0), np.log(res.C1)
    if res.C2 is not None:
        out["C2"] = np.full(theta.size, math.nan)
        out["C2"][:n] = res.C2
    t_stop = float(res.theta[-1])
    out["theta_end"] = t_stop
    out["status"] = {SUCCESS: 0, DISPERSED: 1, STOPPED_OVERFLOW: 2}.get(res.status, 3)
    t_disp = res.dispersal_time
    if t_disp is not None and t_disp <= t_stop:
        out["dispersal_time"] = out["theta_end"] = t_stop = t_disp
    else:
        t_disp = None

    def run(ts):
        ts = np.unique(np.concatenate([[0.0], ts]))
        r = solve(model, ts, method=name, **options)
        return r.theta, r

    zoom = _Zoom(res, t_stop, t_disp, run)
    jobs = zoom.jobs(model, name, target_S, out)
    zoom.refine(jobs, out)
    rate_end, rate_tenth = _tail_rates(res, t_stop, t_disp, run)
    if t_disp is not None:
        out["intensity_end"], out["scale_end"] = 0.0, 0.0
    else:
        out["intensity_end"] = float(res.C1[-1])
        out["scale_end"] = float(res.Cavg_norm[-1])
    out["result"] = res
    _finish_point(model, out, rate_end, rate_tenth, target_S)
    return out


class _Zoom:
    """The crossings and the maximum of C0 of one solved result, bracketed on its grid and
    refined by solving again on :data:`_ZOOM_POINTS` points inside each bracket (twice), then
    interpolated (a crossing) or fitted by a parabola (the maximum)."""

    def __init__(self, res, t_stop, t_disp, run):
        self.res, self.t_stop, self.t_disp, self.run = res, t_stop, t_disp, run
        th = res.theta
        self.live = th if t_disp is None else th[th < t_disp]
        self.log_start = math.log(res.C0[0])
        self.log_end = math.log(res.C0[self.live.size - 1]) if self.live.size else \
            self.log_start
        if t_disp is not None:  # C0 just before the mass is gone (if the solver resolves it)
            _, r = run(np.array([t_disp * (1 - 1e-13)]))
            if r.C0[-1] > 0:
                self.log_end = math.log(r.C0[-1])
        self.last = {}  # a maximum's bracket end where the grid's last point is past it

    def jobs(self, model, name, target_S, out) -> dict:
        """(kind, grid index, function of a result) per measure to refine; measures that need
        no refinement are written into ``out``."""
        res, live, t_disp = self.res, self.live, self.t_disp
        gap = model.c10 - target_S
        jobs = {}
        if gap > 0:
            hit = np.nonzero(res.S >= target_S)[0]
            if hit.size:
                jobs["mixing_time"] = ("down", int(hit[0]), lambda r: r.C1 - gap)
        elif gap == 0 and t_disp is not None:
            out["mixing_time"] = t_disp
        below = np.nonzero(np.log(res.C1[:live.size]) - np.log(res.C0[:live.size]) < 0)[0]
        if res.horizon is not None and name in ("moments", "analytic"):
            out["horizon"] = res.horizon  # located by the solver's own event or root finding
        elif below.size:
            jobs["horizon"] = ("down", int(below[0]), lambda r: np.log(r.C1) - np.log(r.C0))
        elif t_disp is not None and live.size:
            out["horizon"] = t_disp
        kmax = int(np.argmax(res.C0[:max(live.size, 1)]))
        if 0 < kmax < live.size - 1 or (0 < kmax == live.size - 1 and t_disp is not None):
            jobs["clusters_max"] = ("max", kmax, lambda r: np.log(r.C0))
            if kmax == live.size - 1:  # a maximum just before dispersal
                self.last["clusters_max"] = t_disp * (1 - 1e-13)
        self._set_max(out)
        return jobs

    def _set_max(self, out, log_interior=-math.inf, theta_interior=math.nan):
        out["clusters_max"], out["theta_clusters_max"] = largest_cluster_number(
            self.log_start, self.log_end, self.t_stop, log_interior, theta_interior)

    def refine(self, jobs, out):
        th, n = self.res.theta, self.res.theta.size
        brackets = {}
        for key, (kind, k, fn) in jobs.items():
            if k == 0:
                out[key] = 0.0
                continue
            hi = self.last.get(key, th[min(k + 1, n - 1)]) if kind == "max" else th[k]
            brackets[key] = (th[k - 1], hi)
            if kind == "down":  # the grid's estimate stands if the solver cannot zoom in
                v0, v1 = fn(self.res)[k - 1:k + 1]
                w = v0 / (v0 - v1) if np.isfinite(v1) and v0 != v1 else 1.0
                out[key] = float(th[k - 1] + w * (th[k] - th[k - 1]))
            else:
                self._set_max(out, math.log(self.res.C0[k]), float(th[k]))
        for level in range(3):
            if not brackets:
                break
            grids = {key: np.linspace(lo, hi, _ZOOM_POINTS) for key, (lo, hi) in brackets.items()}
            ts, r = self.run(np.concatenate(list(grids.values())))
            for key in list(brackets):
                kind, _, fn = jobs[key]
                with np.errstate(divide="ignore", invalid="ignore"):
                    vals = np.interp(grids[key], ts, fn(r)) if r.theta.size == ts.size else None
                if vals is None or not np.all(np.isfinite(vals)):
                    new = None
                elif kind == "down":
                    new = self._zoom_crossing(key, grids[key], vals, level == 2, out)
                else:
                    new = self._zoom_maximum(grids[key], vals, level == 2, out)
                if new is None:
                    del brackets[key]
                else:
                    brackets[key] = new

    @staticmethod
    def _zoom_crossing(key, g, vals, final, out):
        """The next bracket of a crossing, or None once it is located (into out)."""
        j = max(int(np.nonzero(vals <= 0)[0][0]) if np.any(vals <= 0) else g.size - 1, 1)
        if final or g[j] - g[j - 1] < 1e-15 * g[j]:
            v0, v1 = vals[j - 1], vals[j]
            w = v0 / (v0 - v1) if v0 != v1 else 1.0
            out[key] = float(g[j - 1] + w * (g[j] - g[j - 1]))
            return None
        return g[j - 1], g[j]

    def _zoom_maximum(self, g, vals, final, out):
        """The next bracket of the maximum of ln C0, or None once it is located (into out)."""
        j = int(np.argmax(vals))
        if j in (0, g.size - 1):  # no interior maximum: C0 is largest at an end
            self._set_max(out, float(vals[j]), float(g[j]))
            return None
        if not final:
            return g[j - 1], g[j + 1]
        # the vertex of the parabola through the three points around the maximum
        x, y = g[j - 1:j + 2], vals[j - 1:j + 2]
        denom = (y[0] - 2 * y[1] + y[2])
        dx = 0.5 * (y[0] - y[2]) / denom if denom < 0 else 0.0
        self._set_max(out, float(y[1] - 0.25 * (y[0] - y[2]) * dx),
                      float(x[1] + dx * (x[2] - x[1])))
        return None


def _tail_rates(res, t_stop, t_disp, run):
    """-d ln C1/dθ at θ_end and θ_end/10, by second-order one-sided differences over
    1e-4 θ (NaN after a dispersal or below the float range)."""
    if t_disp is not None or t_stop <= 0 or not np.log(res.C1[-1]) > -LOG_OVERFLOW:
        return math.nan, math.nan
    eps = 1e-4
    pts = np.array([0.1 * t_stop * (1 - 2 * eps), 0.1 * t_stop * (1 - eps), 0.1 * t_stop,
                    t_stop * (1 - 2 * eps), t_stop * (1 - eps), t_stop])
    ts, r = run(pts)
    if r.theta.size != ts.size:
        return math.nan, math.nan
    with np.errstate(divide="ignore"):
        lc1 = np.log(np.interp(pts, ts, r.C1))
    rates = [-(3 * lc1[i + 2] - 4 * lc1[i + 1] + lc1[i]) / (2 * eps * t)
             for i, t in ((3, t_stop), (0, 0.1 * t_stop))]
    return rates[0], rates[1]


#: Methods whose result can be solved again on finer grids for the measures (deterministic,
#: and quick enough to run several times).
_REFINABLE = ("analytic", "moments", "qmom")


def cli_measures(model: MixingModel, theta, result, target_S: float, options: dict) -> dict:
    """The mixing time and the maximum of C0 of one solve, as ``granmix solve`` reports them
    (found like the map's, by :func:`solution_measures` on the solver itself, not read off
    the grid); None where missing, and nothing for a method that cannot be refined."""
    if result.method not in _REFINABLE or not 0 < target_S:
        return {}
    m = solution_measures(model, theta, result.method, target_S, result=result, **options)
    keys = ("mixing_time", "clusters_max", "theta_clusters_max")
    out = {k: (float(m[k]) if math.isfinite(m[k]) else None) for k in keys}
    out["mixing_target_S"] = float(target_S)
    out["mixing_status"] = MIXING_STATUS[m["mixing_status"]]
    return out


# --- the batch -----------------------------------------------------------------------------
def _route(model: MixingModel, method: str) -> str:
    integer = model.nu in (0.0, 1.0) and model.lam in (0.0, 1.0)
    if method == "auto":
        if integer:
            return "analytic" if model.nu == 0 else "batch-moments"
        return "solver"
    if method == "moments" and integer:
        return "batch-moments"
    if method == "analytic" and integer and model.nu == 0:
        return "analytic"
    return "solver"


def solve_batch(models: Sequence[MixingModel], theta, *, method: str = "auto",
                rtol: float = 1e-8, target_S: float = 0.99, second_moment: bool = True,
                max_steps: int = 200_000, **options):
    r"""Solve many models on one θ grid: the moments and their measures per point.

    Parameters
    ----------
    models : sequence of MixingModel
        The parameter sets (points).
    theta : array_like
        One non-decreasing θ grid for every point (Eq. 22).
    method : str
        ``"auto"``: the compiled moment ODEs for ν = 1, the closed forms for ν = 0 (λ ∈
        {0, 1}), the ordinary ``auto`` choice otherwise. ``"moments"`` sends every integer
        case to the compiled integrator; any other name goes to the ordinary solver.
    rtol : float
        Relative tolerance of the compiled integrator on C0 and C1 (each step's error, in the
        log variables, is held to ``rtol`` x :data:`LOCAL_TOLERANCE`), and of the closed
        forms' C2 integration.
    target_S : float
        Mixing effectiveness S (Eq. 15) that defines ``mixing_time``.
    second_moment : bool
        Compute C2 for the ν = 0 closed forms (its linear equation, one integration each).
    max_steps : int
        Step budget of the compiled integrator per point; past it the point is solved by the
        scalar ``moments`` solver.
    **options
        Options of the ordinary solvers (QMOM, discrete), passed on.

    Returns
    -------
    xarray.Dataset
        dims ``(point, theta)``: ``C0``, ``C1``, ``S``, ``Cavg``, ``Cavg_norm`` (and ``C2``
        where it closes, NaN elsewhere); per point the :data:`MEASURES`, ``status``,
        ``mixing_status`` and ``method`` (codes in their ``flag_meanings``).
        Rows past a solver's early stop are NaN and the point's ``status`` says why.
    """
    models = list(models)
    for m in models:
        if not isinstance(m, MixingModel):
            raise ParameterError(f"every point must be a MixingModel, got {type(m).__name__}")
    if not models:
        raise ParameterError("solve_batch needs at least one model")
    theta = check_theta(theta)
    if not 1e-14 <= rtol < 1e-2:
        raise ParameterError(f"rtol must lie in [1e-14, 0.01), got {rtol}")
    if not 0 < target_S:
        raise ParameterError(f"target S must be > 0, got {target_S}")
    if max_steps < 1:
        raise ParameterError("max_steps must be >= 1")
    options = validate_options(method, options)
    routes = [_route(m, method) for m in models]
    cols = _columns(len(models), theta.size)
    batch_idx = np.array([i for i, r in enumerate(routes) if r == "batch-moments"], dtype=int)
    fallbacks = 0
    if batch_idx.size:
        part, budget = _moment_points([models[i] for i in batch_idx], theta, rtol, target_S,
                                      max_steps)
        _put(cols, batch_idx, part)
        for j in budget:  # a stiff corner: the scalar solver
            i = int(batch_idx[j])
            _put(cols, i, solution_measures(models[i], theta, "moments", target_S))
        fallbacks = len(budget)
    closed_idx = np.array([i for i, r in enumerate(routes) if r == "analytic"], dtype=int)
    if closed_idx.size:
        _put(cols, closed_idx, _closed_form_points([models[i] for i in closed_idx], theta,
                                                   target_S, second_moment, rtol))
    for i, route in enumerate(routes):
        if route == "solver":
            _put(cols, i, solution_measures(models[i], theta, method, target_S, **options))
    return _to_dataset(models, theta, cols, method=method, rtol=rtol, target_S=target_S,
                       fallbacks=fallbacks)


def _moment_points(models, theta, rtol, target_S, max_steps):
    """The compiled integrator over ``models``: the columns of their points (see
    :func:`_columns`) and the positions whose step budget ran out."""
    from . import _batch_numba as nb

    table = _model_table(models)
    params = _params_table(table, target_S)
    states0 = np.column_stack([np.log(table["c00"]),
                               np.where(table["lam"] == 0, 0.0, np.log(table["c10"]))])
    n = len(models)
    lc0, lc1 = np.empty((n, theta.size)), np.empty((n, theta.size))
    info = np.empty((n, nb.N_RESULTS))
    with nb.LAUNCH_LOCK:
        nb.integrate_batch(params, states0, theta, float(rtol) * LOCAL_TOLERANCE,
                           int(max_steps), lc0, lc1, info)
    r = info.T
    status = r[nb.R_STATUS].astype(np.int8)
    part = {"log_c0": lc0, "log_c1": lc1, "status": status, "steps": r[nb.R_STEPS],
            "rejected_steps": r[nb.R_REJECTED],
            "method": 0, "mixing_time": r[nb.R_MIXING], "horizon": r[nb.R_HORIZON],
            "theta_end": r[nb.R_THETA_END], "dispersal_time": r[nb.R_DISPERSAL]}
    part["clusters_max"], part["theta_clusters_max"] = largest_cluster_number(
        np.log(table["c00"]), r[nb.R_LC0_END], r[nb.R_THETA_END], r[nb.R_LOG_C0_MAX],
        r[nb.R_THETA_C0_MAX])
    dispersed, success = status == nb.ST_DISPERSED, status == nb.ST_SUCCESS
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        part["intensity_end"] = np.where(dispersed, 0.0,
                                         np.exp(np.minimum(r[nb.R_LC1_END], 709.0)))
        part["scale_end"] = np.where(dispersed, 0.0, np.exp(np.minimum(
            r[nb.R_LC1_END] - r[nb.R_LC0_END], 709.0)) * table["c00"] / table["c10"])
        rate_end = np.where(success, -nb.log_mass_rates(params, r[nb.R_LC0_END],
                                                         r[nb.R_LC1_END]), np.nan)
        rate_tenth = np.where(success, -nb.log_mass_rates(params, r[nb.R_LC0_TENTH],
                                                           r[nb.R_LC1_TENTH]), np.nan)
    part["tail_exponent"], part["tail_rate"] = tail_law(rate_end, rate_tenth,
                                                        part["theta_end"])
    part["mixing_status"] = mixing_status(part["mixing_time"], part["horizon"], status,
                                          table["c10"], table["attachment"],
                                          table["detachment"], target_S)
    return part, np.nonzero(status == nb.ST_BUDGET)[0]


def _columns(n: int, n_theta: int) -> dict:
    """Empty columns of a batch of n points: grid rows, measures and codes."""
    cols = {m: np.full(n, math.nan) for m in MEASURES}
    cols.update(log_c0=np.full((n, n_theta), math.nan), log_c1=np.full((n, n_theta), math.nan),
                C2=None, status=np.zeros(n, np.int8), mixing_status=np.zeros(n, np.int8),
                method=np.zeros(n, np.int8), steps=np.zeros(n, np.int64),
                rejected_steps=np.zeros(n, np.int64))
    return cols


def _put(cols: dict, index, part: dict) -> None:
    """Write one point's results (or arrays over the points ``index``) into ``cols``."""
    for key, value in part.items():
        if key not in cols:
            continue  # e.g. the solved result of solution_measures
        if key == "C2":
            if value is None:
                continue
            if cols["C2"] is None:
                cols["C2"] = np.full(cols["log_c0"].shape, math.nan)
        cols[key][index] = value


def _to_dataset(models, theta, cols, **attrs):
    import xarray as xr

    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        lc0, lc1 = cols["log_c0"], cols["log_c1"]
        C0, C1 = np.exp(lc0), np.exp(lc1)
        c10 = np.array([m.c10 for m in models])[:, None]
        cavg0 = np.array([m.cavg0 for m in models])[:, None]
        cavg = np.where(C0 > 0, np.exp(lc1 - lc0), np.where(np.isnan(C0), np.nan, 0.0))
    data = {"C0": (("point", "theta"), C0), "C1": (("point", "theta"), C1),
            "S": (("point", "theta"), c10 - C1), "Cavg": (("point", "theta"), cavg),
            "Cavg_norm": (("point", "theta"), cavg / cavg0)}
    if cols["C2"] is not None:
        data["C2"] = (("point", "theta"), cols["C2"],
                      {"note": "NaN where C2 does not close (nu != 0) or was not computed"})
    for name in MEASURES:
        data[name] = ("point", cols[name].astype(float))
    for name, meanings in (("status", STATUS), ("mixing_status", MIXING_STATUS),
                           ("method", METHOD_CODES)):
        data[name] = ("point", cols[name].astype(np.int8),
                      {"flag_values": list(range(len(meanings))),
                       "flag_meanings": "; ".join(meanings)})
    data["steps"] = ("point", cols["steps"].astype(np.int64),
                     {"note": "steps of the compiled integrator, rejected ones included"})
    data["rejected_steps"] = ("point", cols["rejected_steps"].astype(np.int64))
    ds = xr.Dataset(data, coords={"point": np.arange(len(models)), "theta": theta})
    ds.attrs.update({k: v for k, v in attrs.items() if v is not None})
    return ds
