r"""Compiled adaptive integrator of the moment ODEs over a batch of parameter sets.

Each point integrates Eqs. 23-24 (with Eqs. 26-27) for ν, λ ∈ {0, 1} in the log variables of
:mod:`granmix.solvers.moments` (:math:`y = \ln C^{(0)}`; :math:`I = \int C^{(0)}` for λ = 0,
:math:`z = \ln C^{(1)}` for λ = 1) with the Dormand-Prince 8(5,3) method and its 7th-order
continuous extension (scipy's ``DOP853``: its coefficients, error norm and step-size control).
Points run in parallel (``prange``). The three extra stages of the continuous extension are
computed only in a step that holds a grid point, an event or a maximum; the higher order
takes about a third of the right-hand-side evaluations of a 5(4) pair at the tolerances used
here (benchmarks/bench_sweep.py).

The right-hand side, the stage, the step and the tests an accepted step makes are inlined
into their callers (``inline="always"``, numba's own inlining): called, the right-hand side
cost more than the stage's arithmetic, and a point took 1.45x the CPU time (BENCHMARKS.md).
Inlining every small function gains 1.26x more but takes 6x the compile time (56 s of CPU
on a cold cache). Inlining changes no rounding
(no fast-math flags): the results are the same to the last bit as without it.

What runs on every step passes no array to a function, inlined or not: numba counts the
references of an array argument with atomic operations, which took more than a third of a
step's time. So the parameters travel as a tuple (:func:`_as_params`), the per-step tests
take scalars, and only a step that holds a grid point, an event or a maximum calls
:func:`_accept` with the work arrays.

The error of a step is measured against ``tol`` in absolute terms on the log variables, which
is ``tol`` relative on :math:`C^{(0)}` and :math:`C^{(1)}` (for λ = 0, :math:`\ln C^{(1)}`
changes by :math:`dI` to first order).

Along the way the integrator locates, on the continuous extension of each step, by the
Illinois variant of regula falsi:

* the validity horizon, first :math:`\ln C^{(1)} - \ln C^{(0)} = 0` going down;
* the mixing time, first :math:`\ln C^{(1)} = \ln(C^{(1)}_0 - S_{target})` going down;
* every interior maximum of :math:`C^{(0)}`, where :math:`d\ln C^{(0)}/d\theta` changes sign
  from + to − (the largest is kept, and compared with both ends);
* a dispersal (λ = 0, :math:`I = I_d`) and an overflow (:math:`\ln C^{(0)} = 690`), which end
  the integration.
"""

from __future__ import annotations

import math
import os
import threading

import numba
import numpy as np
from numba import njit, prange

from . import _dop853_tableau as _dop
from .batch import LOG_OVERFLOW

# The threading layer of integrate_batch's prange. numba prefers TBB where a libtbb is found
# (Debian's libtbb12 comes with the system tools), and TBB can spin for ever in tbb::finalize
# as the interpreter exits (numba issue 10556; seen here after a long run of fits). OpenMP
# (GNU) is not fork-safe, and maps fork their worker processes. The work-sharing queue is
# fork-safe; it is not thread-safe, so every launch holds LAUNCH_LOCK. A user's own
# NUMBA_THREADING_LAYER is respected.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"
#: Held around every launch of :func:`integrate_batch` (one launch at a time per process).
LAUNCH_LOCK = threading.Lock()


# Dormand-Prince 8(5,3) (Hairer's DOP853, as in scipy.integrate.DOP853): the twelve stages of
# a step, its 5th- and 3rd-order error estimates, and the three extra stages and weights of
# the 7th-order dense output (granmix.solvers._dop853_tableau).
_A = np.ascontiguousarray(_dop.A)
_B = np.ascontiguousarray(_dop.B)
_E3 = np.ascontiguousarray(_dop.E3)
_E5 = np.ascontiguousarray(_dop.E5)
_D = np.ascontiguousarray(_dop.D)
N_STAGES = _dop.N_STAGES
N_STAGES_EXTENDED = _dop.N_STAGES_EXTENDED
N_DENSE = _dop.INTERPOLATOR_POWER

#: Layout of the parameter rows: b = (N-1)β, a = α, C1_0, attachment, detachment, ν, λ,
#: the λ = 0 form of C1(I) (see :func:`log_mass_of_state`), I_d, ln(C1_0 - S_target).
P_B, P_A, P_C10, P_ATT, P_DET, P_NU, P_LAM, P_MODE, P_ID, P_LTARGET = range(10)
N_PARAMS = 10
#: λ = 0 forms of C1 from I: constant (no detachment), C1_0 - I (no attachment),
#: e^{-I} (C1_0 = 1), (1 - C1_0) expm1(I_d - I) (C1_0 < 1), C1_0 - 1 + e^{-I} (C1_0 > 1).
MODE_CONSTANT, MODE_LINEAR, MODE_UNIT, MODE_DISPERSING, MODE_SATURATING = range(5)

#: Per-point results: horizon, mixing time, ln C0 and θ at its largest interior maximum,
#: dispersal time, last θ integrated, status, steps (attempted), ln C0 and ln C1 at the end
#: (just before a dispersal) and at a tenth of the end, steps rejected.
(R_HORIZON, R_MIXING, R_LOG_C0_MAX, R_THETA_C0_MAX, R_DISPERSAL, R_THETA_END, R_STATUS,
 R_STEPS, R_LC0_END, R_LC1_END, R_LC0_TENTH, R_LC1_TENTH, R_REJECTED) = range(13)
N_RESULTS = 13
#: Steps of a point tried again to end on an event's estimate, at most (see _solve_point).
MAX_MARKS = 8
#: The longest step against the stiff mode of Eq. 23, h |J| with J = ∂(d ln C0/dθ)/∂ ln C0
#: (:func:`_rates_and_stiffness`). DOP853's stability function stays below 1 on the real
#: axis down to -6.39 (computed from the table); |J| is a little above the stiff eigenvalue
#: of the pair, and a step near the edge is rejected by the error estimate. Measured on
#: 10^4 random ν = 1 points at rtol 1e-6: no cap 167 steps per point (16 rejected), 6.0:
#: 160 (0), 6.5: 153 (0.3), 7.0: 155 (2.8); the capped runs' C1 is also more accurate.
STABLE_STEP = 6.5
#: Status codes: covered the grid, dispersed, overflowed (C0 > 1e300), step budget spent.
ST_SUCCESS, ST_DISPERSED, ST_OVERFLOW, ST_BUDGET = 0, 1, 2, 3


@njit(cache=True, error_model="numpy", inline="always")
def _as_params(row):
    """A parameter row as a tuple: passed by value, so the helpers called on every step take
    no reference count (numba's atomic incref/decref of an array argument cost more than a
    third of the step's time)."""
    return (row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7], row[8], row[9])


@njit(cache=True, error_model="numpy")
def log_mass_of_state(p, s1):
    """ln C1 from the second state variable (I for λ = 0, ln C1 for λ = 1)."""
    if p[P_LAM] == 1.0:
        return s1
    mode = int(p[P_MODE])
    c10 = p[P_C10]
    if mode == MODE_CONSTANT:
        return math.log(c10)
    if mode == MODE_LINEAR:
        return math.log(c10 - s1) if s1 < c10 else -math.inf
    if mode == MODE_UNIT:
        return -s1
    if mode == MODE_DISPERSING:
        gap = p[P_ID] - s1
        return math.log1p(-c10) + math.log(math.expm1(gap)) if gap > 0 else -math.inf
    return math.log(c10 - 1.0 + math.exp(-s1))


@njit(cache=True, error_model="numpy")
def log_mass_rate(p, log_c0, log_c1):
    r""":math:`d\ln C^{(1)}/d\theta = (a_t S - d_t)\,C^{(\lambda)}/C^{(1)}` (Eqs. 24, 26).

    Written as :math:`(a_t C^{(1)}_0 - d_t) C^{(\lambda)}/C^{(1)} - a_t C^{(\lambda)}` so that
    the exact cancellation at :math:`C^{(1)}_0 = 1` leaves no rounding error.
    """
    const = p[P_ATT] * p[P_C10] - p[P_DET]
    if p[P_LAM] == 1.0:
        return const - p[P_ATT] * math.exp(log_c1)
    out = -p[P_ATT] * math.exp(log_c0)
    if const != 0.0:
        out += const * math.exp(log_c0 - log_c1)
    return out


@njit(cache=True, error_model="numpy")
def _rhs(p, s0, s1, out):
    """The right-hand side into out (see :func:`_rates`)."""
    out[0], out[1] = _rates(p, s0, s1)


@njit(cache=True, error_model="numpy", inline="always")
def _rates(p, s0, s1):
    """Eqs. 23-24 (with 26-27) in the log variables (see :func:`_rates_and_stiffness`)."""
    d0, d1, _ = _rates_and_stiffness(p, s0, s1)
    return d0, d1


@njit(cache=True, error_model="numpy", inline="always")
def _rates_and_stiffness(p, s0, s1):
    """Eqs. 23-24 (with 26-27) in the log variables: d ln C0/dθ = b C^(ν)/C0 - a C0, and
    d ln C1/dθ = a_t C1_0 - d_t - a_t C1 for λ = 1, dI/dθ = C0 for λ = 0; and
    |∂(d ln C0/dθ)/∂ ln C0| = b C^(ν)/C0 [ν = 1] + a C0, the rate of the stiff mode of Eq.
    23, from the same two exponentials (C1 = (C1/C0) C0 for ν = λ = 1). Where the rate is
    not used, the compiler drops its two operations."""
    c0 = math.exp(s0)
    log_c1 = log_mass_of_state(p, s1)
    if p[P_NU] == 0.0:
        ratio = math.exp(s1) / c0 if p[P_LAM] == 1.0 else 0.0
        d0 = p[P_B] - p[P_A] * c0
        fast = p[P_A] * c0
    else:
        ratio = math.exp(log_c1 - s0)  # C1/C0
        d0 = p[P_B] * ratio - p[P_A] * c0
        fast = p[P_B] * ratio + p[P_A] * c0
    if p[P_LAM] == 1.0:
        return d0, p[P_ATT] * p[P_C10] - p[P_DET] - p[P_ATT] * (ratio * c0), fast
    return d0, c0, fast


@njit(cache=True, error_model="numpy", inline="always")
def _stage(p, y, K, h, s):
    """K[s] = f(y + h Σ_{j<s} A[s, j] K[j]), the stage s of a step."""
    a0 = 0.0
    a1 = 0.0
    for j in range(s):
        a0 += _A[s, j] * K[j, 0]
        a1 += _A[s, j] * K[j, 1]
    K[s, 0], K[s, 1] = _rates(p, y[0] + h * a0, y[1] + h * a1)


@njit(cache=True, error_model="numpy", inline="always")
def _step(p, y, h, tol, K, ynew, tmp):
    """One DOP853 step of size h from y, with K[0] = f(y): the stages K[1..12] (K[12] is
    f(ynew)), ynew; returns the error norm of scipy's DOP853 (its 5th- and 3rd-order
    estimates combined) against ``tol`` in the log variables, and the stiff rate at ynew
    (:func:`_rates_and_stiffness`)."""
    for s in range(1, N_STAGES):
        _stage(p, y, K, h, s)
    b0 = 0.0
    b1 = 0.0
    for j in range(N_STAGES):
        b0 += _B[j] * K[j, 0]
        b1 += _B[j] * K[j, 1]
    ynew[0], ynew[1] = y[0] + h * b0, y[1] + h * b1
    K[N_STAGES, 0], K[N_STAGES, 1], fast = _rates_and_stiffness(p, ynew[0], ynew[1])
    e5 = 0.0
    e3 = 0.0
    for i in range(2):
        a5 = 0.0
        a3 = 0.0
        for j in range(N_STAGES + 1):
            a5 += _E5[j] * K[j, i]
            a3 += _E3[j] * K[j, i]
        sc = tol + 1e-14 * max(abs(y[i]), abs(ynew[i]))
        e5 += (a5 / sc) ** 2
        e3 += (a3 / sc) ** 2
    if e5 == 0.0 and e3 == 0.0:
        return 0.0, fast
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * 2.0), fast


@njit(cache=True, error_model="numpy")
def _prepare_dense(p, y, ynew, h, K, F, tmp):
    """The 7th-order continuous extension of the step y → ynew: three more stages, then the
    coefficients F of scipy's ``Dop853DenseOutput``."""
    for s in range(N_STAGES + 1, N_STAGES_EXTENDED):
        _stage(p, y, K, h, s)
    for i in range(2):
        dy = ynew[i] - y[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2.0 * dy - h * (K[N_STAGES, i] + K[0, i])
        for r in range(N_DENSE - 3):
            acc = 0.0
            for j in range(N_STAGES_EXTENDED):
                acc += _D[r, j] * K[j, i]
            F[3 + r, i] = h * acc


@njit(cache=True, error_model="numpy")
def _dense(y, F, x, out):
    """State at the fraction ``x`` of the step from y (continuous extension)."""
    for i in range(2):
        acc = 0.0
        for k in range(N_DENSE):
            acc += F[N_DENSE - 1 - k, i]
            acc *= x if k % 2 == 0 else 1.0 - x
        out[i] = y[i] + acc


@njit(cache=True, error_model="numpy", inline="always")
def _crossing_values(p, y0, y1):
    """The event values of the horizon and the mixing time at the state (y0, y1) (kinds 0
    and 1 of :func:`_event_value`)."""
    log_c1 = log_mass_of_state(p, y1)
    return log_c1 - y0, log_c1 - p[P_LTARGET]


@njit(cache=True, error_model="numpy")
def _event_value(kind, p, state, work):
    if kind == 0:  # horizon: ln C1 - ln C0
        return _crossing_values(p, state[0], state[1])[0]
    if kind == 1:  # mixing: ln C1 - ln(C1_0 - S_target)
        return _crossing_values(p, state[0], state[1])[1]
    if kind == 2:  # maximum of C0: d ln C0/dθ
        _rhs(p, state[0], state[1], work)
        return work[0]
    if kind == 3:  # dispersal: I_d - I
        return p[P_ID] - state[1]
    return LOG_OVERFLOW - state[0]  # overflow


@njit(cache=True, error_model="numpy")
def _locate(kind, p, y, F, hi, g0, g1, tmp, work):
    """Fraction in [0, hi] of the step where event ``kind`` changes sign from g0 to g1
    (Illinois regula falsi on the continuous extension). A step that starts on the root
    (g0 = 0, the horizon of a step that ended on it to the last bit) has it at 0."""
    if g0 == 0.0:
        return 0.0
    lo, glo, ghi = 0.0, g0, g1
    side = 0
    sigma = hi
    for _ in range(100):
        if ghi == glo:
            break
        sigma = (lo * ghi - hi * glo) / (ghi - glo)
        if not (lo < sigma < hi):
            sigma = 0.5 * (lo + hi)
        _dense(y, F, sigma, tmp)
        g = _event_value(kind, p, tmp, work)
        if g == 0.0 or hi - lo < 4e-16:
            break
        if (g > 0.0) == (glo > 0.0):
            lo, glo = sigma, g
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi, ghi = sigma, g
            if side == 1:
                glo *= 0.5
            side = 1
        if hi - lo < 1e-15:
            break
    return sigma


@njit(cache=True, error_model="numpy")
def _terminal_fraction(p, y, ynew, F, res, tmp, work):
    """Fraction of the step where a dispersal or an overflow ends the integration (with the
    status set), or 2 where neither happens. Needs the continuous extension in F."""
    frac = 2.0
    g0, g1 = p[P_ID] - y[1], p[P_ID] - ynew[1]
    if p[P_LAM] == 0.0 and p[P_ID] > 0.0 and math.isfinite(p[P_ID]) and g0 > 0.0 >= g1:
        frac = _locate(3, p, y, F, 1.0, g0, g1, tmp, work)
        res[R_STATUS] = ST_DISPERSED
    if ynew[0] >= LOG_OVERFLOW:
        fr = _locate(4, p, y, F, 1.0, LOG_OVERFLOW - y[0], LOG_OVERFLOW - ynew[0], tmp, work)
        if fr < frac:
            frac = fr
            res[R_STATUS] = ST_OVERFLOW
    return frac


@njit(cache=True, error_model="numpy", inline="always")
def _terminal_possible(p, y1, ynew0, ynew1):
    """Whether the step from second state variable y1 to (ynew0, ynew1) may hold a dispersal
    or an overflow."""
    disp = p[P_LAM] == 0.0 and p[P_ID] > 0.0 and p[P_ID] - y1 > 0.0 >= p[P_ID] - ynew1
    return disp or ynew0 >= LOG_OVERFLOW


@njit(cache=True, error_model="numpy", inline="always")
def _crossed(horizon, mixing, g_horizon, g_mixing):
    """Whether the horizon or the mixing time, not yet found (NaN), has been passed."""
    return (math.isnan(horizon) and g_horizon < 0.0) or (math.isnan(mixing) and g_mixing <= 0.0)


@njit(cache=True, error_model="numpy")
def _events_ahead(p, ynew, res, g):
    """Event values of the horizon and the mixing time at ynew into g[2], g[3] (g[0], g[1]
    hold them at the step's start); whether one of them, not yet found, changed sign."""
    g[2], g[3] = _crossing_values(p, ynew[0], ynew[1])
    return _crossed(res[R_HORIZON], res[R_MIXING], g[2], g[3])


@njit(cache=True, error_model="numpy")
def _crossings(p, t, h, frac, y, F, g, res, tmp, work):
    """Locate the horizon and the mixing time where they fall in [t, t + frac h] (F ready),
    from the event values in g (see :func:`_events_ahead`); g[0], g[1] move to the end."""
    for kind, slot in ((0, R_HORIZON), (1, R_MIXING)):
        if not math.isnan(res[slot]):
            continue
        g1 = g[2 + kind]
        if g1 < 0.0 or (kind == 1 and g1 == 0.0):
            res[slot] = t + _locate(kind, p, y, F, frac, g[kind], g1, tmp, work) * h
        g[kind] = g1


@njit(cache=True, error_model="numpy")
def _first_event(p, y, ynew, h, K, F, g, res, terminal, tmp, work):
    """Fraction of the step y → ynew (stages in K, event values at ynew in g by
    :func:`_events_ahead`) where its first event lies (a crossing not yet found, a maximum
    of C0 that may be the largest, a dispersal or an overflow), or 2 where it holds none.
    Builds the continuous extension in F and changes nothing else."""
    d0, d1 = K[0, 0], K[N_STAGES, 0]
    _prepare_dense(p, y, ynew, h, K, F, tmp)
    first = 2.0
    if terminal:
        first = _terminal_fraction(p, y, ynew, F, res, tmp, work)
        res[R_STATUS] = ST_SUCCESS  # only a step that is kept ends the integration
    for kind, slot in ((0, R_HORIZON), (1, R_MIXING)):
        g1 = g[2 + kind]
        if math.isnan(res[slot]) and (g1 < 0.0 or (kind == 1 and g1 == 0.0)):
            first = min(first, _locate(kind, p, y, F, 1.0, g[kind], g1, tmp, work))
    if d0 > 0.0 >= d1 and max(y[0], ynew[0]) > res[R_LOG_C0_MAX] - 1e-3:
        first = min(first, _locate(2, p, y, F, 1.0, d0, d1, tmp, work))  # a new largest?
    return first


@njit(cache=True, error_model="numpy")
def _interior_maximum(p, t, h, frac, y, d0, d1, F, res, tmp, work):
    """Keep the maximum of ln C0 inside the step where d ln C0/dθ goes from + (d0) to − (d1)."""
    fr = _locate(2, p, y, F, frac, d0, d1, tmp, work)
    _dense(y, F, fr, tmp)
    if tmp[0] > res[R_LOG_C0_MAX]:
        res[R_LOG_C0_MAX], res[R_THETA_C0_MAX] = tmp[0], t + fr * h


@njit(cache=True, error_model="numpy")
def _write_grid(p, theta, k_out, t, h, t_new, t_stop, stop, y, ynew, F, log_c0, log_c1, tmp):
    """The grid values inside [t, t_stop]; returns the next grid index."""
    while k_out < theta.size and theta[k_out] <= t_stop:
        if theta[k_out] == t_new and not stop:
            tmp[0], tmp[1] = ynew[0], ynew[1]
        else:
            _dense(y, F, (theta[k_out] - t) / h, tmp)
        log_c0[k_out], log_c1[k_out] = tmp[0], log_mass_of_state(p, tmp[1])
        k_out += 1
    return k_out


@njit(cache=True, error_model="numpy", inline="always")
def _quiet_step(crossing, terminal, d0, d1, next_grid, tenth_pending, t_tenth, t_new):
    """Whether an accepted step ending at t_new holds nothing to find or write (no event, no
    maximum of C0 with d ln C0/dθ going from d0 to d1, no grid point, not θ_end/10), so
    that it needs no continuous extension."""
    return not (crossing or terminal or d0 > 0.0 >= d1 or next_grid <= t_new
                or (tenth_pending and t_tenth <= t_new))


@njit(cache=True, error_model="numpy")
def _accept(p, t, h, t_end, theta, k_out, y, ynew, K, F, g, res, log_c0, log_c1, terminal,
            tmp, work):
    """Events and output of an accepted step [t, t + h] that is not quiet
    (:func:`_quiet_step`): ynew holds its end, K its stages, g the event values at both
    ends (:func:`_events_ahead`), and ``terminal`` says whether :func:`_terminal_possible`
    found that it may end the integration.

    Returns the grid index reached, the θ where the step ends and whether a terminal event
    ended the integration there; on return ynew holds the state at that θ and K[N_STAGES]
    its derivative. A quiet step is handled in :func:`_solve_point` (it only moves g on):
    passing these arrays to a function costs numba's reference counting on each.
    """
    t_new = t + h if t + h < t_end else t_end
    t_tenth = 0.1 * t_end
    d0, d1 = K[0, 0], K[N_STAGES, 0]
    _prepare_dense(p, y, ynew, h, K, F, tmp)
    frac = _terminal_fraction(p, y, ynew, F, res, tmp, work) if terminal else 2.0
    stop = frac <= 1.0
    t_stop = t_new
    if stop:
        t_stop = t + frac * h
        _dense(y, F, frac, ynew)
        K[N_STAGES, 0], K[N_STAGES, 1] = _rates(p, ynew[0], ynew[1])
        d1 = K[N_STAGES, 0]
        _events_ahead(p, ynew, res, g)
    else:
        frac = 1.0
    _crossings(p, t, h, frac, y, F, g, res, tmp, work)
    if d0 > 0.0 >= d1:
        _interior_maximum(p, t, h, frac, y, d0, d1, F, res, tmp, work)
    if math.isnan(res[R_LC0_TENTH]) and t_tenth <= t_stop:
        _dense(y, F, (t_tenth - t) / h, tmp)
        res[R_LC0_TENTH], res[R_LC1_TENTH] = tmp[0], log_mass_of_state(p, tmp[1])
    k_out = _write_grid(p, theta, k_out, t, h, t_new, t_stop, stop, y, ynew, F, log_c0, log_c1,
                        tmp)
    return k_out, t_stop, stop


@njit(cache=True, error_model="numpy")
def _start(p, y, theta, log_c0, log_c1, g, res, work):
    """Results reset, the events already true at θ = 0, and the grid rows at θ = 0."""
    for i in range(N_RESULTS):
        res[i] = math.nan
    res[R_STATUS] = ST_SUCCESS
    res[R_LOG_C0_MAX] = -math.inf  # interior maxima only; the ends are compared in Python
    g[0] = _event_value(0, p, y, work)
    g[1] = _event_value(1, p, y, work)
    if g[0] < 0.0:
        res[R_HORIZON] = 0.0
    if g[1] <= 0.0:
        res[R_MIXING] = 0.0
    k_out = 0
    while k_out < theta.size and theta[k_out] <= 0.0:
        log_c0[k_out], log_c1[k_out] = y[0], log_mass_of_state(p, y[1])
        k_out += 1
    return k_out


@njit(cache=True, error_model="numpy")
def _finish(p, y, t, steps, k_out, log_c0, log_c1, res):
    """End values, the dispersal's consequences, and the rows past the end (0 after a
    dispersal, NaN after any other early stop)."""
    res[R_STEPS] = steps
    res[R_THETA_END] = t
    fill = math.nan
    if res[R_STATUS] == ST_DISPERSED:
        res[R_DISPERSAL] = t
        if math.isnan(res[R_MIXING]) and p[P_LTARGET] == -math.inf:
            res[R_MIXING] = t  # S reaches C1_0 when the last mass leaves the clusters
        if math.isnan(res[R_HORIZON]):
            res[R_HORIZON] = t
        fill = -math.inf
    for k in range(k_out, log_c0.size):
        log_c0[k], log_c1[k] = fill, fill
    res[R_LC0_END], res[R_LC1_END] = y[0], log_mass_of_state(p, y[1])


@njit(cache=True, error_model="numpy", inline="always")
def _landing(next_grid, t_tenth, tenth_pending, t_mark):
    """The next θ a stiff step must end on: the next grid point, θ_end/10 (the tail rate's
    second point) or the estimate of an event (``t_mark``)."""
    t_land = min(t_mark, next_grid)
    if tenth_pending and t_tenth < t_land:
        t_land = t_tenth
    return t_land


@njit(cache=True, error_model="numpy")
def _solve_point(row, y0, theta, tol, max_steps, log_c0, log_c1, res):  # noqa: C901 (hot loop)
    """Integrate one point (a row of parameters) from y0 over ``theta``: the adaptive DOP853
    loop with scipy's step-size control (exponent 1/8, factors 0.2 to 10, no growth right
    after a rejection), each step held to h |J| <= :data:`STABLE_STEP`.

    Where a step is long against the stiff mode of Eq. 23 (h |J| > 1) the continuous
    extension is not controlled by the error estimate and errs inside the step by up to
    1e-5 in the log variables (the step's ends do not, and the error falls as the square of
    the distance to an end). So a stiff step ends on the next grid point or θ_end/10 instead
    of interpolating to it; and a stiff step that holds an event (a crossing, a maximum, a
    dispersal) away from its ends is tried again, once, to end on the event's first estimate,
    which then lies at an end of a step (``_first_event``). After a step cut short to end on
    such a point, the step size goes back to the one the controller chose before the cut.
    """
    p = _as_params(row)
    t_end = theta[theta.size - 1]
    y = y0.copy()
    ynew, tmp, work, g = np.empty(2), np.empty(2), np.empty(2), np.empty(4)
    K = np.empty((N_STAGES_EXTENDED, 2))
    F = np.empty((N_DENSE, 2))
    k_out = _start(p, y, theta, log_c0, log_c1, g, res, work)
    t = 0.0
    t_tenth = 0.1 * t_end
    t_mark = math.inf
    K[0, 0], K[0, 1], rate = _rates_and_stiffness(p, y[0], y[1])  # rate: at y, as K[0]
    scale = max(abs(K[0, 0]), abs(K[0, 1]), 1e-300)
    h = min(t_end, 1e-2 * tol ** 0.125 / scale) if t_end > 0 else 0.0
    steps = rejections = marks = 0
    rejected = False
    h_free = 0.0  # the controller's step before a cut to a landing point (0: no cut)
    while t < t_end:
        if steps >= max_steps:
            res[R_STATUS] = ST_BUDGET
            break
        steps += 1
        h = min(h, t_end - t)
        if h * rate > STABLE_STEP:  # past DOP853's stability interval the step would be rejected
            h = STABLE_STEP / rate
        next_grid = theta[k_out] if k_out < theta.size else math.inf
        tenth_pending = math.isnan(res[R_LC0_TENTH])
        t_land = _landing(next_grid, t_tenth, tenth_pending, t_mark)
        if t_land < t + h and h * rate > 1.0:
            h_free = max(h_free, h)
            h = t_land - t
        err, rate_new = _step(p, y, h, tol, K, ynew, tmp)
        if not err <= 1.0:  # too large, or not finite
            h *= max(0.2, 0.9 * err ** -0.125) if math.isfinite(err) else 0.2
            h_free = 0.0
            rejected = True
            rejections += 1
            continue
        g[2], g[3] = _crossing_values(p, ynew[0], ynew[1])
        crossing = _crossed(res[R_HORIZON], res[R_MIXING], g[2], g[3])
        terminal = _terminal_possible(p, y[1], ynew[0], ynew[1])
        if ((crossing or terminal or K[0, 0] > 0.0 >= K[N_STAGES, 0]) and t + h < t_mark
                and marks < MAX_MARKS and h * rate > 1.0):
            first = _first_event(p, y, ynew, h, K, F, g, res, terminal, tmp, work)
            if 1e-3 < first < 1.0 - 1e-3:  # again, to end on the event's estimate
                t_mark = t + first * h
                marks += 1
                continue
        t_new = t + h if t + h < t_end else t_end
        if _quiet_step(crossing, terminal, K[0, 0], K[N_STAGES, 0], next_grid, tenth_pending,
                       t_tenth, t_new):
            g[0], g[1] = g[2], g[3]
            t, stop = t_new, False
        else:
            k_out, t, stop = _accept(p, t, h, t_end, theta, k_out, y, ynew, K, F, g, res,
                                     log_c0, log_c1, terminal, tmp, work)
        y[0], y[1] = ynew[0], ynew[1]
        K[0, 0], K[0, 1] = K[N_STAGES, 0], K[N_STAGES, 1]
        rate = rate_new
        if stop:
            break
        if t >= t_mark:
            t_mark = math.inf
        grow = 10.0 if err == 0.0 else min(10.0, 0.9 * err ** -0.125)
        h *= min(grow, 1.0) if rejected else grow
        if h_free > h:
            h = h_free
        h_free = 0.0
        rejected = False
    _finish(p, y, t, steps, k_out, log_c0, log_c1, res)
    res[R_REJECTED] = rejections


@njit(parallel=True, cache=True, error_model="numpy")
def integrate_batch(params, states0, theta, tol, max_steps, log_c0, log_c1, results):
    """Integrate every row of ``params`` (see the P_* layout) on ``theta``, in parallel."""
    for k in prange(params.shape[0]):
        _solve_point(params[k], states0[k], theta, tol, max_steps, log_c0[k], log_c1[k],
                     results[k])


@njit(cache=True, error_model="numpy")
def log_mass_rates(params, log_c0, log_c1):
    """:func:`log_mass_rate` for every row of ``params``."""
    out = np.empty(params.shape[0])
    for k in range(params.shape[0]):
        out[k] = log_mass_rate(params[k], log_c0[k], log_c1[k])
    return out
