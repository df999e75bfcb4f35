r"""Many parameter sets at once: :func:`solve_batch` and the measures of a solution.

:func:`solve_batch` solves a sequence of :class:`~granmix.model.MixingModel` on one θ grid and
returns an :class:`xarray.Dataset` with dims ``(point, theta)``:

* ν = 1, λ ∈ {0, 1} (and any integer case with ``method="moments"``): the moment ODEs,
  Eqs. 23-27 and 34-36 in the log variables of :mod:`granmix.solvers.moments`, integrated
  for all points in parallel by a compiled Dormand-Prince 5(4) integrator
  (:mod:`granmix.solvers._batch_numba`) at a relative tolerance ``rtol`` (default 1e-8);
  a point that spends its step budget (a stiff corner) is solved again by the scalar
  ``moments`` solver, and counted in ``attrs["fallbacks"]``;
* ν = 0, λ ∈ {0, 1}: the closed forms of Eqs. 28-33 (:mod:`granmix.solvers.analytic`),
  with :math:`C^{(2)}` from its linear equation where ``second_moment`` is on;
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
from ..rates import final_intensity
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
#: The compiled integrator holds each step's error to rtol x this: the global error of C1 over
#: θ to 1e4 is then below rtol for the median point and below 10 rtol for 99 % of random
#: ν = 1 points (benchmarks/bench_sweep.py); per-step control at rtol itself gave 40 rtol.
LOCAL_TOLERANCE = 0.01
#: An interior maximum of C0 counts where it stands above both ends by this much in ln C0;
#: otherwise C0 rises to a plateau (or falls from the start) and the maximum is at an end.
PLATEAU = 1e-7


def largest_cluster_number(log_start: float, log_end: float, theta_end: float,
                           log_interior: float = -math.inf, theta_interior: float = math.nan):
    """(max C0, θ of it) from ln C0 at both ends of [0, θ_end] and at an interior maximum."""
    log_ends = max(log_start, log_end)
    if log_interior > log_ends + PLATEAU:
        return math.exp(log_interior), theta_interior
    return (math.exp(log_start), 0.0) if log_start >= log_end else (math.exp(log_end),
                                                                     theta_end)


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


def _s_final(model: MixingModel) -> float:
    """The θ → ∞ mixing effectiveness: min(C1_0, 1), all of C1_0 without attachment
    (:func:`granmix.rates.final_intensity`)."""
    return model.c10 - final_intensity(model.rates())


def _params_row(model: MixingModel, target_S: float) -> np.ndarray:
    from . import _batch_numba as nb
    from . import analytic

    row = np.zeros(nb.N_PARAMS)
    row[nb.P_B], row[nb.P_A], row[nb.P_C10] = model.beta_eff, model.alpha_eff, model.c10
    row[nb.P_ATT], row[nb.P_DET] = float(model.attachment), float(model.detachment)
    row[nb.P_NU], row[nb.P_LAM] = model.nu, model.lam
    if not model.detachment:
        mode = nb.MODE_CONSTANT
    elif not model.attachment:
        mode = nb.MODE_LINEAR
    elif model.c10 == 1.0:
        mode = nb.MODE_UNIT
    else:
        mode = nb.MODE_DISPERSING if model.c10 < 1.0 else nb.MODE_SATURATING
    row[nb.P_MODE] = mode
    i_d = analytic.dispersal_integral(model) if model.lam == 0 else None
    row[nb.P_ID] = -1.0 if i_d is None else i_d
    gap = model.c10 - target_S
    # above C1_0 the target is never reached (NaN never crosses); at C1_0, at dispersal
    row[nb.P_LTARGET] = math.log(gap) if gap > 0 else (-math.inf if gap == 0 else math.nan)
    return row


def tail_law(rate_end: float, rate_tenth: float, theta_end: float) -> tuple[float, float]:
    r"""(exponent, rate) of the tail of :math:`C^{(1)}` from :math:`k = -d\ln C^{(1)}/d\theta`
    at θ_end and θ_end/10: a power law where k fell more than :math:`\sqrt{10}`-fold over the
    decade (exponent :math:`-\theta k`, rate NaN), an exponential otherwise (rate k,
    exponent NaN); both NaN where C1 does not decay (it levels off where C1_0 > 1):
    :math:`\theta k < 10^{-3}` at the end, less than 0.1 % per e-fold of θ."""
    if not (rate_end > 0 and rate_tenth > 0 and theta_end > 0) or theta_end * rate_end < 1e-3:
        return math.nan, math.nan
    if rate_end / rate_tenth < 10 ** -0.5:
        return -theta_end * rate_end, math.nan
    return math.nan, rate_end


def _mixing_status(model, t_mix, horizon, stopped, target_S) -> int:
    if math.isfinite(t_mix):
        return 1 if horizon is not None and math.isfinite(horizon) and t_mix > horizon else 0
    if target_S >= _s_final(model) and not (target_S == model.c10 and model.c10 < 1):
        return 3
    return 4 if stopped else 2


def _empty_point(n_theta: int) -> dict:
    out = {m: math.nan for m in MEASURES}
    out.update(log_c0=np.full(n_theta, math.nan), log_c1=np.full(n_theta, math.nan),
               C2=None, status=0, mixing_status=0, method=0, steps=0)
    return out


def _finish_point(model, out, rate_end, rate_tenth, target_S):
    """Tail law, end values and mixing status from the log moments at the end."""
    out["tail_exponent"], out["tail_rate"] = tail_law(rate_end, rate_tenth, out["theta_end"])
    stopped = out["status"] in (2, 3)
    out["mixing_status"] = _mixing_status(model, out["mixing_time"], out["horizon"], stopped,
                                          target_S)


# --- the ν = 0 closed forms ----------------------------------------------------------------
def first_crossing(f, theta, values, *, strict: bool = False, zooms: int = 3,
                   points: int = 257) -> float:
    """First θ where ``f`` (vectorised over θ, with ``values = f(theta)``) falls to 0
    (below 0 if ``strict``), NaN if it does not on ``theta``.

    The first grid bracket is narrowed ``zooms`` times by evaluating ``f`` on ``points``
    values inside it (a factor 256 each), then interpolated linearly. For a monotone ``f``
    (the closed forms of ν = 0) the bracket holds the only root.
    """
    def below(v):
        return v < 0 if strict else v <= 0

    hit = np.nonzero(below(values))[0]
    if hit.size == 0:
        return math.nan
    k = int(hit[0])
    if k == 0:
        return float(theta[0])
    lo, hi, f_lo, f_hi = theta[k - 1], theta[k], values[k - 1], values[k]
    for _ in range(zooms):
        if hi - lo <= 4e-16 * hi:
            break
        grid = np.linspace(lo, hi, points)
        v = f(grid)
        j = max(int(np.argmax(below(v))), 1)
        lo, hi, f_lo, f_hi = grid[j - 1], grid[j], v[j - 1], v[j]
    if not np.isfinite(f_hi) or f_lo == f_hi:
        return float(hi)
    return float(lo + f_lo / (f_lo - f_hi) * (hi - lo))


def _closed_form_point(model: MixingModel, theta, target_S, second_moment, rtol) -> dict:
    from . import analytic
    from ._batch_numba import log_mass_rate

    out = _empty_point(theta.size)
    out["method"] = METHOD_CODES.index("analytic")
    t_end = float(theta[-1])
    t_disp = analytic.dispersal_time(model) if model.lam == 0 else None
    if t_disp is not None and not (math.isfinite(t_disp) and t_disp <= t_end):
        t_disp = None
    t_stop = t_end
    if model.alpha_eff == 0 and model.beta_eff > 0:  # C0 = C0_0 e^{bθ} leaves the floats
        t_over = (690.0 - math.log(model.c00)) / model.beta_eff
        if t_over < t_end:
            t_stop, out["status"] = t_over, 2
    if t_disp is not None:
        t_stop, out["status"], out["dispersal_time"] = t_disp, 1, t_disp
    inside = theta <= t_stop if out["status"] == 2 else np.ones(theta.size, dtype=bool)
    # one evaluation of the closed forms on the grid, θ_stop and θ_stop/10
    n_live = int(np.count_nonzero(theta < t_stop))
    ts = np.concatenate([theta[:n_live], [t_stop, 0.1 * t_stop]])
    lc0_all = analytic.log_cluster_number(model, ts)
    lc1_all = analytic.log_mass(model, ts)
    lc0, lc1 = np.full(theta.size, -np.inf), np.full(theta.size, -np.inf)
    lc0[:n_live], lc1[:n_live] = lc0_all[:n_live], lc1_all[:n_live]
    if t_disp is None:  # rows at θ_stop = θ_end (after a dispersal they stay 0)
        lc0[n_live:], lc1[n_live:] = lc0_all[n_live], lc1_all[n_live]
    out["log_c0"][inside], out["log_c1"][inside] = lc0[inside], lc1[inside]
    out["theta_end"] = t_stop
    pts, lc0_pts, lc1_pts = ts[:-1], lc0_all[:-1], lc1_all[:-1]
    out["horizon"] = first_crossing(
        lambda t: analytic.log_mass(model, t) - analytic.log_cluster_number(model, t),
        pts, lc1_pts - lc0_pts, strict=True)
    # mixing time: C1 is monotone (Eqs. 28, 32), so the first grid bracket holds the root
    gap = model.c10 - target_S
    row = _params_row(model, target_S)
    l0_ends = lc0_all[[0, -1, -2]]  # θ = 0, θ_stop/10, θ_stop
    l1_ends = lc1_all[[0, -1, -2]]
    if gap > 0:
        out["mixing_time"] = first_crossing(lambda t: analytic.log_mass(model, t) - math.log(gap),
                                            pts, lc1_pts - math.log(gap))
    elif gap == 0 and t_disp is not None:
        out["mixing_time"] = t_disp
    # C0 is monotone in θ (the logistic Eq. 30): its maximum lies at an end of [0, θ_stop]
    out["clusters_max"], out["theta_clusters_max"] = largest_cluster_number(
        float(l0_ends[0]), float(l0_ends[2]), t_stop)
    if t_disp is not None:
        out["intensity_end"], out["scale_end"] = 0.0, 0.0
        rate_end = rate_tenth = math.nan
    else:
        out["intensity_end"] = float(np.exp(l1_ends[2]))
        out["scale_end"] = float(np.exp(l1_ends[2] - l0_ends[2]) / model.cavg0)
        rate_end = -log_mass_rate(row, l0_ends[2], l1_ends[2])
        rate_tenth = -log_mass_rate(row, l0_ends[1], l1_ends[1])
    if second_moment:
        c2, _ = analytic.second_moment_linear(model, theta[inside], t_disp,
                                              max(rtol, 2.3e-14))
        out["C2"] = np.full(theta.size, math.nan)
        out["C2"][inside] = c2
    _finish_point(model, out, rate_end, rate_tenth, target_S)
    return out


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
    from ._batch_numba import LOG_OVERFLOW

    out = _empty_point(theta.size)
    out["method"] = METHOD_CODES.index(name) if name in METHOD_CODES else len(METHOD_CODES)
    n = res.theta.size
    with np.errstate(divide="ignore"):
        out["log_c0"][:n], out["log_c1"][:n] = np.log(res.C0), np.log(res.C1)
    if res.C2 is not None:
        out["C2"] = np.full(theta.size, math.nan)
        out["C2"][:n] = res.C2
    th = res.theta
    t_stop = float(th[-1])
    out["theta_end"] = t_stop
    out["status"] = {SUCCESS: 0, DISPERSED: 1, STOPPED_OVERFLOW: 2}.get(res.status, 3)
    t_disp = res.dispersal_time
    if t_disp is not None and t_disp <= t_stop:
        out["dispersal_time"] = out["theta_end"] = t_stop = t_disp
    else:
        t_disp = None
    live = th if t_disp is None else th[th < t_disp]

    def run(ts):
        ts = np.unique(np.concatenate([[0.0], ts]))
        r = solve(model, ts, method=name, **options)
        return r.theta, r

    gap = model.c10 - target_S
    jobs = {}
    if gap > 0:
        hit = np.nonzero(res.S >= target_S)[0]
        if hit.size:
            jobs["mixing_time"] = ("down", int(hit[0]), lambda r: r.C1 - gap)
    elif gap == 0 and t_disp is not None:
        out["mixing_time"] = t_disp
    cavg_gap = np.log(res.C1[:live.size]) - np.log(res.C0[:live.size]) \
        if live.size else np.array([])
    below = np.nonzero(cavg_gap < 0)[0]
    if below.size:
        with np.errstate(divide="ignore"):
            jobs["horizon"] = ("down", int(below[0]),
                               lambda r: np.log(r.C1) - np.log(r.C0))
    elif t_disp is not None and live.size:
        out["horizon"] = t_disp
    if res.horizon is not None and name in ("moments", "analytic"):
        jobs.pop("horizon", None)
        out["horizon"] = res.horizon  # located by the solver's own event or root finding
    kmax = int(np.argmax(res.C0[:max(live.size, 1)]))
    log_start = math.log(res.C0[0])
    log_end = math.log(res.C0[live.size - 1]) if live.size else log_start
    if t_disp is not None:  # C0 just before the mass is gone
        ts, r = run(np.array([t_disp * (1 - 1e-13)]))
        log_end = math.log(r.C0[-1])
    last = {}  # the right end of a maximum's bracket, where the grid's last point is past it
    if 0 < kmax < live.size - 1:
        jobs["clusters_max"] = ("max", kmax, lambda r: np.log(r.C0))
    elif 0 < kmax == live.size - 1 and t_disp is not None:  # a maximum just before dispersal
        jobs["clusters_max"] = ("max", kmax, lambda r: np.log(r.C0))
        last["clusters_max"] = t_disp * (1 - 1e-13)
    out["clusters_max"], out["theta_clusters_max"] = largest_cluster_number(
        log_start, log_end, t_stop)
    brackets = {}
    for key, (kind, k, fn) in jobs.items():
        if k == 0:
            out[key] = 0.0
            continue
        brackets[key] = (th[k - 1], last.get(key, th[min(k + 1, n - 1)]) if kind == "max"
                         else th[k])
        if kind == "down":  # the grid's estimate stands if the solver cannot zoom in
            v0, v1 = fn(res)[k - 1:k + 1]
            w = v0 / (v0 - v1) if np.isfinite(v1) and v0 != v1 else 1.0
            out[key] = float(th[k - 1] + w * (th[k] - th[k - 1]))
        else:
            out["clusters_max"], out["theta_clusters_max"] = largest_cluster_number(
                log_start, log_end, t_stop, math.log(res.C0[k]), float(th[k]))
    for level in range(3):
        if not brackets:
            break
        grids = {key: np.linspace(lo, hi, _ZOOM_POINTS) for key, (lo, hi) in brackets.items()}
        ts, r = run(np.concatenate(list(grids.values())))
        for key in list(brackets):
            kind, _, fn = jobs[key]
            g = grids[key]
            with np.errstate(divide="ignore", invalid="ignore"):
                vals = np.interp(g, ts, fn(r)) if r.theta.size == ts.size else None
            if vals is None or not np.all(np.isfinite(vals)):
                del brackets[key]
                continue
            if kind == "down":
                j = int(np.nonzero(vals <= 0)[0][0]) if np.any(vals <= 0) else g.size - 1
                j = max(j, 1)
                if level == 2 or g[j] - g[j - 1] < 1e-15 * g[j]:
                    v0, v1 = vals[j - 1], vals[j]
                    w = v0 / (v0 - v1) if v0 != v1 else 1.0
                    out[key] = float(g[j - 1] + w * (g[j] - g[j - 1]))
                    del brackets[key]
                else:
                    brackets[key] = (g[j - 1], g[j])
            else:
                j_max = int(np.argmax(vals))
                if j_max in (0, g.size - 1):  # no interior maximum: C0 is largest at an end
                    out["clusters_max"], out["theta_clusters_max"] = largest_cluster_number(
                        log_start, log_end, t_stop, float(vals[j_max]), float(g[j_max]))
                    del brackets[key]
                    continue
                j = j_max
                if level == 2:
                    # the vertex of the parabola through the three points around the maximum
                    x, y = g[j - 1:j + 2], vals[j - 1:j + 2]
                    denom = (y[0] - 2 * y[1] + y[2])
                    dx = 0.5 * (y[0] - y[2]) / denom if denom < 0 else 0.0
                    out["clusters_max"], out["theta_clusters_max"] = largest_cluster_number(
                        log_start, log_end, t_stop, float(y[1] - 0.25 * (y[0] - y[2]) * dx),
                        float(x[1] + dx * (x[2] - x[1])))
                    del brackets[key]
                else:
                    brackets[key] = (g[j - 1], g[j + 1])
    # tail: d ln C1/dθ at θ_end and θ_end/10 by second-order one-sided differences
    rate_end = rate_tenth = math.nan
    if t_disp is None and t_stop > 0 and np.log(res.C1[-1]) > -LOG_OVERFLOW:
        eps = 1e-4
        pts = np.array([0.1 * t_stop * (1 - 2 * eps), 0.1 * t_stop * (1 - eps), 0.1 * t_stop,
                        t_stop * (1 - 2 * eps), t_stop * (1 - eps), t_stop])
        ts, r = run(pts)
        if r.theta.size == ts.size:
            with np.errstate(divide="ignore"):
                lc1 = np.log(np.interp(pts, ts, r.C1))
            for i, t in ((0, 0.1 * t_stop), (3, t_stop)):
                d = (3 * lc1[i + 2] - 4 * lc1[i + 1] + lc1[i]) / (2 * eps * t)
                if i == 0:
                    rate_tenth = -d
                else:
                    rate_end = -d
    if t_disp is not None:
        out["intensity_end"], out["scale_end"] = 0.0, 0.0
    else:
        out["intensity_end"] = float(res.C1[-1])
        out["scale_end"] = float(res.Cavg_norm[-1])
    out["result"] = res
    _finish_point(model, out, rate_end, rate_tenth, target_S)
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
    points: list[dict | None] = [None] * len(models)
    batch_idx = [i for i, r in enumerate(routes) if r == "batch-moments"]
    fallbacks = 0
    if batch_idx:
        from . import _batch_numba as nb

        params = np.array([_params_row(models[i], target_S) for i in batch_idx])
        states0 = np.array([[math.log(models[i].c00),
                             0.0 if models[i].lam == 0 else math.log(models[i].c10)]
                            for i in batch_idx])
        lc0 = np.empty((len(batch_idx), theta.size))
        lc1 = np.empty_like(lc0)
        info = np.empty((len(batch_idx), nb.N_RESULTS))
        nb.integrate_batch(params, states0, theta, float(rtol) * LOCAL_TOLERANCE,
                           int(max_steps), lc0, lc1, info)
        for j, i in enumerate(batch_idx):
            m, r = models[i], info[j]
            if r[nb.R_STATUS] == nb.ST_BUDGET:
                points[i] = solution_measures(m, theta, "moments", target_S)
                fallbacks += 1
                continue
            out = _empty_point(theta.size)
            out.update(log_c0=lc0[j], log_c1=lc1[j], status=int(r[nb.R_STATUS]),
                       steps=int(r[nb.R_STEPS]), method=0)
            out["mixing_time"], out["horizon"] = r[nb.R_MIXING], r[nb.R_HORIZON]
            out["clusters_max"], out["theta_clusters_max"] = largest_cluster_number(
                states0[j, 0], r[nb.R_LC0_END], r[nb.R_THETA_END], r[nb.R_LOG_C0_MAX],
                r[nb.R_THETA_C0_MAX])
            out["theta_end"], out["dispersal_time"] = r[nb.R_THETA_END], r[nb.R_DISPERSAL]
            rate_end = rate_tenth = math.nan
            if out["status"] == nb.ST_DISPERSED:
                out["intensity_end"] = out["scale_end"] = 0.0
            else:
                with np.errstate(over="ignore", under="ignore"):
                    out["intensity_end"] = math.exp(min(r[nb.R_LC1_END], 709.0))
                    out["scale_end"] = math.exp(min(r[nb.R_LC1_END] - r[nb.R_LC0_END],
                                                    709.0)) / m.cavg0
                if out["status"] == nb.ST_SUCCESS:
                    rate_end = -nb.log_mass_rate(params[j], r[nb.R_LC0_END], r[nb.R_LC1_END])
                    rate_tenth = -nb.log_mass_rate(params[j], r[nb.R_LC0_TENTH],
                                                   r[nb.R_LC1_TENTH])
            _finish_point(m, out, rate_end, rate_tenth, target_S)
            points[i] = out
    for i, route in enumerate(routes):
        if route == "analytic":
            points[i] = _closed_form_point(models[i], theta, target_S, second_moment, rtol)
        elif route == "solver":
            points[i] = solution_measures(models[i], theta, method, target_S, **options)
    return _to_dataset(models, theta, points, method=method, rtol=rtol, target_S=target_S,
                       fallbacks=fallbacks)


def _to_dataset(models, theta, points, **attrs):
    import xarray as xr

    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        lc0 = np.array([p["log_c0"] for p in points])
        lc1 = np.array([p["log_c1"] for p in points])
        C0, C1 = np.exp(lc0), np.exp(lc1)
        c10 = np.array([m.c10 for m in models])[:, None]
        cavg0 = np.array([m.cavg0 for m in models])[:, None]
        cavg = np.where(C0 > 0, np.exp(lc1 - lc0), np.where(np.isnan(C0), np.nan, 0.0))
    data = {"C0": (("point", "theta"), C0), "C1": (("point", "theta"), C1),
            "S": (("point", "theta"), c10 - C1), "Cavg": (("point", "theta"), cavg),
            "Cavg_norm": (("point", "theta"), cavg / cavg0)}
    if any(p["C2"] is not None for p in points):
        c2 = np.array([p["C2"] if p["C2"] is not None else np.full(theta.size, np.nan)
                       for p in points])
        data["C2"] = (("point", "theta"), c2, {"note": "NaN where C2 does not close (nu != 0) "
                                                       "or was not computed"})
    for name in MEASURES:
        data[name] = ("point", np.array([p[name] for p in points], dtype=float))
    for name, meanings in (("status", STATUS), ("mixing_status", MIXING_STATUS),
                           ("method", METHOD_CODES)):
        data[name] = ("point", np.array([p[name] for p in points], dtype=np.int8),
                      {"flag_values": list(range(len(meanings))),
                       "flag_meanings": "; ".join(meanings)})
    data["steps"] = ("point", np.array([p["steps"] for p in points], dtype=np.int64))
    ds = xr.Dataset(data, coords={"point": np.arange(len(models)), "theta": theta})
    ds.attrs.update({k: v for k, v in attrs.items() if v is not None})
    return ds
