r"""Compiled adaptive integrator of the moment ODEs over a batch of parameter sets.

Each point integrates Eqs. 23-24 (with Eqs. 26-27) for ν, λ ∈ {0, 1} in the log variables of
:mod:`granmix.solvers.moments` (:math:`y = \ln C^{(0)}`; :math:`I = \int C^{(0)}` for λ = 0,
:math:`z = \ln C^{(1)}` for λ = 1) with the Dormand-Prince 5(4) pair and its continuous
extension (the coefficients of scipy's ``RK45``). Points run in parallel (``prange``).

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

import numpy as np
from numba import njit, prange

# Dormand-Prince 5(4) (scipy.integrate.RK45): nodes, stages, weights, error, dense output
_C = np.array([0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [0.2, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0],
    [19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0],
    [9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0]])
_B = np.array([35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0,
               11.0 / 84.0])
_E = np.array([-71.0 / 57600.0, 0.0, 71.0 / 16695.0, -71.0 / 1920.0, 17253.0 / 339200.0,
               -22.0 / 525.0, 1.0 / 40.0])
_P = np.array([
    [1.0, -8048581381.0 / 2820520608.0, 8663915743.0 / 2820520608.0,
     -12715105075.0 / 11282082432.0],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200.0 / 32700410799.0, -68118460800.0 / 10900136933.0,
     87487479700.0 / 32700410799.0],
    [0.0, -1754552775.0 / 470086768.0, 14199869525.0 / 1410260304.0,
     -10690763975.0 / 1880347072.0],
    [0.0, 127303824393.0 / 49829197408.0, -318862633887.0 / 49829197408.0,
     701980252875.0 / 199316789632.0],
    [0.0, -282668133.0 / 205662961.0, 2019193451.0 / 616988883.0,
     -1453857185.0 / 822651844.0],
    [0.0, 40617522.0 / 29380423.0, -110615467.0 / 29380423.0, 69997945.0 / 29380423.0]])

#: Layout of the parameter rows: b = (N-1)β, a = α, C1_0, attachment, detachment, ν, λ,
#: the λ = 0 form of C1(I) (see :func:`log_mass_of_state`), I_d, ln(C1_0 - S_target).
P_B, P_A, P_C10, P_ATT, P_DET, P_NU, P_LAM, P_MODE, P_ID, P_LTARGET = range(10)
N_PARAMS = 10
#: λ = 0 forms of C1 from I: constant (no detachment), C1_0 - I (no attachment),
#: e^{-I} (C1_0 = 1), (1 - C1_0) expm1(I_d - I) (C1_0 < 1), C1_0 - 1 + e^{-I} (C1_0 > 1).
MODE_CONSTANT, MODE_LINEAR, MODE_UNIT, MODE_DISPERSING, MODE_SATURATING = range(5)

#: Per-point results: horizon, mixing time, ln C0 and θ at its largest interior maximum,
#: dispersal time, last θ integrated, status, steps, ln C0 and ln C1 at the end (just before
#: a dispersal) and at a tenth of the end.
(R_HORIZON, R_MIXING, R_LOG_C0_MAX, R_THETA_C0_MAX, R_DISPERSAL, R_THETA_END, R_STATUS,
 R_STEPS, R_LC0_END, R_LC1_END, R_LC0_TENTH, R_LC1_TENTH) = range(12)
N_RESULTS = 12
#: Status codes: covered the grid, dispersed, overflowed (C0 > 1e300), step budget spent.
ST_SUCCESS, ST_DISPERSED, ST_OVERFLOW, ST_BUDGET = 0, 1, 2, 3
LOG_OVERFLOW = 690.0


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _rhs(p, s0, s1, out):
    log_c1 = log_mass_of_state(p, s1)
    source = p[P_B] if p[P_NU] == 0.0 else p[P_B] * math.exp(log_c1 - s0)
    out[0] = source - p[P_A] * math.exp(s0)  # d ln C0/dθ (Eq. 23)
    if p[P_LAM] == 1.0:
        out[1] = p[P_ATT] * p[P_C10] - p[P_DET] - p[P_ATT] * math.exp(s1)  # S - 1 (Eq. 24)
    else:
        out[1] = math.exp(s0)  # dI/dθ


@njit(cache=True)
def _dense(y, K, h, sigma, out):
    """State at the fraction ``sigma`` of the step from y (continuous extension)."""
    s2, s3, s4 = sigma * sigma, sigma ** 3, sigma ** 4
    for i in range(2):
        acc = 0.0
        for j in range(7):
            acc += K[j, i] * (_P[j, 0] * sigma + _P[j, 1] * s2 + _P[j, 2] * s3 + _P[j, 3] * s4)
        out[i] = y[i] + h * acc


@njit(cache=True)
def _event_value(kind, p, state, work):
    if kind == 0:  # horizon: ln C1 - ln C0
        return log_mass_of_state(p, state[1]) - state[0]
    if kind == 1:  # mixing: ln C1 - ln(C1_0 - S_target)
        return log_mass_of_state(p, state[1]) - p[P_LTARGET]
    if kind == 2:  # maximum of C0: d ln C0/dθ
        _rhs(p, state[0], state[1], work)
        return work[0]
    if kind == 3:  # dispersal: I_d - I
        return p[P_ID] - state[1]
    return LOG_OVERFLOW - state[0]  # overflow


@njit(cache=True)
def _locate(kind, p, y, K, h, g0, g1, tmp, work):
    """Fraction of the step where event ``kind`` changes sign (Illinois regula falsi)."""
    lo, hi, glo, ghi = 0.0, 1.0, g0, g1
    side = 0
    sigma = 1.0
    for _ in range(100):
        if ghi == glo:
            break
        sigma = (lo * ghi - hi * glo) / (ghi - glo)
        if not (lo < sigma < hi):
            sigma = 0.5 * (lo + hi)
        _dense(y, K, h, sigma, tmp)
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


@njit(cache=True)
def _solve_point(p, y0, theta, tol, max_steps, log_c0, log_c1, res):
    n_out = theta.size
    t_end = theta[n_out - 1]
    y = np.empty(2)
    y[0], y[1] = y0[0], y0[1]
    ynew = np.empty(2)
    tmp = np.empty(2)
    work = np.empty(2)
    K = np.empty((7, 2))
    f = np.empty(2)
    for i in range(N_RESULTS):
        res[i] = math.nan
    res[R_STATUS] = ST_SUCCESS
    res[R_LOG_C0_MAX] = -math.inf  # interior maxima only; the ends are compared in Python
    has_disp = p[P_LAM] == 0.0 and p[P_ID] > 0.0 and math.isfinite(p[P_ID])
    found_h = False
    found_m = False
    g_h = _event_value(0, p, y, work)
    g_m = _event_value(1, p, y, work)
    if g_h < 0.0:
        res[R_HORIZON], found_h = 0.0, True
    if g_m <= 0.0:
        res[R_MIXING], found_m = 0.0, True
    t_tenth = 0.1 * t_end
    tenth_done = False
    k_out = 0
    while k_out < n_out and theta[k_out] <= 0.0:
        log_c0[k_out], log_c1[k_out] = y[0], log_mass_of_state(p, y[1])
        k_out += 1
    t = 0.0
    _rhs(p, y[0], y[1], f)
    scale = max(abs(f[0]), abs(f[1]), 1e-300)
    h = min(t_end, 1e-3 * tol ** 0.2 / scale) if t_end > 0 else 0.0
    steps = 0
    stop = False
    while t < t_end and not stop:
        if steps >= max_steps:
            res[R_STATUS] = ST_BUDGET
            break
        h = min(h, t_end - t)
        for i in range(2):
            K[0, i] = f[i]
        for s in range(1, 6):
            for i in range(2):
                acc = 0.0
                for j in range(s):
                    acc += _A[s, j] * K[j, i]
                tmp[i] = y[i] + h * acc
            _rhs(p, tmp[0], tmp[1], work)
            K[s, 0], K[s, 1] = work[0], work[1]
        for i in range(2):
            acc = 0.0
            for j in range(6):
                acc += _B[j] * K[j, i]
            ynew[i] = y[i] + h * acc
        _rhs(p, ynew[0], ynew[1], work)
        K[6, 0], K[6, 1] = work[0], work[1]
        err = 0.0
        for i in range(2):
            acc = 0.0
            for j in range(7):
                acc += _E[j] * K[j, i]
            sc = tol + 1e-14 * max(abs(y[i]), abs(ynew[i]))
            err += (h * acc / sc) ** 2
        err = math.sqrt(0.5 * err)
        if not math.isfinite(err):
            h *= 0.2
            steps += 1
            continue
        if err > 1.0:
            h *= max(0.2, 0.9 * err ** -0.2)
            steps += 1
            continue
        steps += 1
        t_new = t + h if t + h < t_end else t_end
        # terminal events end the step early
        frac_stop = 2.0
        if has_disp:
            g0, g1 = p[P_ID] - y[1], p[P_ID] - ynew[1]
            if g0 > 0.0 and g1 <= 0.0:
                frac_stop = _locate(3, p, y, K, h, g0, g1, tmp, work)
                res[R_STATUS] = ST_DISPERSED
        if ynew[0] >= LOG_OVERFLOW:
            fr = _locate(4, p, y, K, h, LOG_OVERFLOW - y[0], LOG_OVERFLOW - ynew[0], tmp,
                         work)
            if fr < frac_stop:
                frac_stop = fr
                res[R_STATUS] = ST_OVERFLOW
        t_stop = t_new if frac_stop > 1.0 else t + frac_stop * h
        if frac_stop <= 1.0:
            _dense(y, K, h, frac_stop, ynew)
            stop = True
        # non-terminal events inside [t, t_stop]
        if not found_h:
            g1 = _event_value(0, p, ynew, work)
            if g1 < 0.0:
                fr = _locate(0, p, y, K, h, g_h, g1, tmp, work)
                res[R_HORIZON], found_h = t + fr * h, True
            g_h = g1
        if not found_m:
            g1 = _event_value(1, p, ynew, work)
            if g1 <= 0.0:
                fr = _locate(1, p, y, K, h, g_m, g1, tmp, work)
                res[R_MIXING], found_m = t + fr * h, True
            g_m = g1
        d0 = f[0]
        _rhs(p, ynew[0], ynew[1], work)
        d1 = work[0]
        if d0 > 0.0 and d1 <= 0.0:
            fr = _locate(2, p, y, K, h, d0, d1, tmp, work)
            _dense(y, K, h, fr, tmp)
            if tmp[0] > res[R_LOG_C0_MAX]:
                res[R_LOG_C0_MAX], res[R_THETA_C0_MAX] = tmp[0], t + fr * h
        if not tenth_done and t_tenth <= t_stop:
            _dense(y, K, h, (t_tenth - t) / h, tmp)
            res[R_LC0_TENTH], res[R_LC1_TENTH] = tmp[0], log_mass_of_state(p, tmp[1])
            tenth_done = True
        while k_out < n_out and theta[k_out] <= t_stop:
            if theta[k_out] == t_new and not stop:
                tmp[0], tmp[1] = ynew[0], ynew[1]
            else:
                _dense(y, K, h, (theta[k_out] - t) / h, tmp)
            log_c0[k_out], log_c1[k_out] = tmp[0], log_mass_of_state(p, tmp[1])
            k_out += 1
        y[0], y[1] = ynew[0], ynew[1]
        t = t_stop
        f[0], f[1] = work[0], work[1]
        if stop:
            _rhs(p, y[0], y[1], f)
        h *= min(10.0, 0.9 * max(err, 1e-10) ** -0.2)
    res[R_STEPS] = steps
    res[R_THETA_END] = t
    status = res[R_STATUS]
    if status == ST_DISPERSED:
        res[R_DISPERSAL] = t
        if not found_m and p[P_LTARGET] == -math.inf:
            res[R_MIXING] = t  # S reaches C1_0 when the last mass leaves the clusters
        if not found_h:
            res[R_HORIZON] = t
        while k_out < n_out:
            log_c0[k_out], log_c1[k_out] = -math.inf, -math.inf
            k_out += 1
    else:
        while k_out < n_out:
            log_c0[k_out], log_c1[k_out] = math.nan, math.nan
            k_out += 1
    res[R_LC0_END], res[R_LC1_END] = y[0], log_mass_of_state(p, y[1])


@njit(parallel=True, cache=True)
def integrate_batch(params, states0, theta, tol, max_steps, log_c0, log_c1, results):
    """Integrate every row of ``params`` (see the P_* layout) on ``theta``, in parallel."""
    for k in prange(params.shape[0]):
        _solve_point(params[k], states0[k], theta, tol, max_steps, log_c0[k], log_c1[k],
                     results[k])
