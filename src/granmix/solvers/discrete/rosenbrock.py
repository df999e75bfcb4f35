r"""A compiled stiff integrator for the discrete system: the Rosenbrock-W method ROS34PW2.

The coarse-tolerance path of the discrete solver (``integrator="Rosenbrock"``). scipy's BDF
spends most of a loose solve in Python around each step (about 0.1 ms a step plus a sparse
mat-vec per right side); here the steps between two events of the driver (an output θ, the
grid's growth, a fall of C0) are one call into numba.

The method (Rang & Angermann 2005, BIT Numer. Math. 45:761): four stages

.. math::

   (I - h\gamma J)\,k_i = h f\Bigl(y + \sum_{j<i} a_{ij} k_j\Bigr)
                          + hJ \sum_{j<i} \gamma_{ij} k_j,\qquad
   y_{new} = y + \sum_i b_i k_i,

third order with an embedded second-order solution (weights :math:`\hat b_i`) for the
error, L-stable, and a W-method (the order holds with an approximate Jacobian): W and its
LU are kept for up to :data:`REUSE_STEPS` steps while the step size controller would grow the
step by at most :data:`REUSE_GROWTH` (a rejected step with an older Jacobian evaluates it
again first), which saves 3-4 of every 4 factorisations on Scott's case. Output between
steps is the cubic Hermite interpolant of the step's ends (third order too).
The right side is the system's (:class:`~granmix.solvers.discrete.system.DiscreteSystem`):
the drift of :func:`~granmix.solvers.discrete._numba.drift_rate`, the breakage matrix, and
the fixed-pivot aggregation pairs of :func:`~granmix.solvers.discrete._numba.aggregation_rate`.
Its Jacobian is exact for breakage and aggregation (the pair rates are products) and, for the
drift, a forward difference over five interleaved groups of columns: an output of the drift
depends only on the pivots within two of it, so the five groups separate every entry (the
free particles' row is exact, :func:`~granmix.solvers.discrete._numba.drift_free`). W is
factored by a small LU with partial pivoting compiled with the step (a few hundred classes:
no library call would avoid importing scipy.linalg for it). The step size control is the
usual one on the root mean square of :math:`e/(atol + rtol\,\max(|y|, |y_{new}|))`.

The stepper has the interface of scipy's ``OdeSolver`` that the driver
(:mod:`granmix.solvers.discrete.solver`) uses: ``step()``, ``t``, ``y``, ``status``,
``step_size``, a writable ``atol``, ``dense_output()`` and the counters ``nfev``, ``njev``,
``nlu``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._numba import aggregation_rate, drift_free, drift_rate, pair_rates

#: Groups of interleaved columns of the drift's difference Jacobian (its bandwidth is 2).
_GROUPS = 5
#: W = I - hγJ (and its LU) is kept for at most REUSE_STEPS steps while the step size
#: controller asks for between 1 and REUSE_GROWTH times its step.
REUSE_STEPS = 10
REUSE_GROWTH = 1.5


@njit(cache=True)
def _rhs(y, sysa, flags, floor, out):
    """dy/dθ of the discrete system into ``out`` (y = [C, S])."""
    G_att, G_det, lo, hi, brk, brk_free, pk, pl, pt, pt1, pw, pcoef, row_start = sysa[:13]
    drift_on, anti, brk_on, agg_on, cat = flags
    K = y.shape[0] - 1
    C = y[:K]
    out[:] = 0.0
    dC = out[:K]
    if drift_on:
        out[K] += drift_rate(C, y[K], G_att, G_det, lo, hi, anti, dC)
    if brk_on:
        for j in range(K):
            c = C[j]
            if c != 0.0:
                for i in range(K):
                    dC[i] += brk[i, j] * c
                out[K] += brk_free[j] * c
    if agg_on and cat:
        x, pc, pv, B, M = sysa[13:]
        _cell_sums(C, pk, pl, pc, pv, pcoef, row_start, floor, B, M, dC, np.empty(pk.shape[0]))
        for c in range(K):
            if B[c] != 0.0:
                lo_c, w = _cell_side(c, M[c] / B[c], x)
                dC[lo_c] += B[c] * w
                dC[lo_c + 1] += B[c] * (1.0 - w)
    elif agg_on:
        aggregation_rate(C, pk, pl, pt, pt1, pw, pcoef, row_start, floor, dC)


@njit(cache=True)
def _cell_sums(C, pk, pl, pc, pv, pcoef, row_start, floor, B, M, loss, r):
    """Number B and mass M of the aggregates born in each cell per unit θ; the partners'
    losses are added into ``loss`` (the pair rates, :func:`pair_rates`, left in ``r``)."""
    B[:] = 0.0
    M[:] = 0.0
    pair_rates(C, pl, pcoef, row_start, floor, r)
    for p in range(pk.shape[0]):
        rp = r[p]
        if rp != 0.0:
            B[pc[p]] += rp
            M[pc[p]] += rp * pv[p]
            loss[pk[p]] -= rp
            loss[pl[p]] -= rp


@njit(cache=True)
def _cell_side(c, mean, x):
    """The lower pivot and the weight to it of the cell-average split of cell c at its mean
    size (DiscreteSystem.cell_average_targets)."""
    K = x.shape[0]
    lo_c = c if (mean >= x[c] or c == 0) and c < K - 1 else c - 1
    return lo_c, (x[lo_c + 1] - mean) / (x[lo_c + 1] - x[lo_c])


@njit(cache=True)
def _aggregation_jacobian(C, pk, pl, pt, pt1, pw, pcoef, row_start, floor, J, cat, x, pc, pv,
                          B, M):
    """The derivative of :func:`aggregation_rate` (the same pairs skipped), added into J; of
    the cell-average rule with ``cat`` (each pair split on its cell's side, which is fixed
    between the kinks where a cell's mean crosses its pivot)."""
    r = np.empty(pk.shape[0])
    if cat:
        tmp = np.zeros(C.shape[0])
        _cell_sums(C, pk, pl, pc, pv, pcoef, row_start, floor, B, M, tmp, r)
    else:
        pair_rates(C, pl, pcoef, row_start, floor, r)
    for p in range(pk.shape[0]):
        if r[p] != 0.0:
            k, l = pk[p], pl[p]
            ck = C[k]
            if k == l:
                a = 2.0 * pcoef[p] * ck
                b = 0.0
            else:
                a = pcoef[p] * C[l]  # dr/dC_k
                b = pcoef[p] * ck  # dr/dC_l
            t, t1, w = pt[p], pt1[p], pw[p]
            if cat:
                c = pc[p]
                t, _ = _cell_side(c, M[c] / B[c] if B[c] != 0.0 else pv[p], x)
                t1 = t + 1
                w = (x[t1] - pv[p]) / (x[t1] - x[t])
            J[t, k] += w * a
            J[t1, k] += (1.0 - w) * a
            J[k, k] -= a
            J[l, k] -= a
            if b != 0.0:
                J[t, l] += w * b
                J[t1, l] += (1.0 - w) * b
                J[k, l] -= b
                J[l, l] -= b


@njit(cache=True)
def _drift_only(y, sysa, anti, out):
    """The drift part of :func:`_rhs` alone."""
    G_att, G_det, lo, hi = sysa[0], sysa[1], sysa[2], sysa[3]
    K = y.shape[0] - 1
    out[:] = 0.0
    out[K] = drift_rate(y[:K], y[K], G_att, G_det, lo, hi, anti, out[:K])


@njit(cache=True)
def _jacobian(y, sysa, flags, floor, atol, J, base, pert, ytmp):
    """The Jacobian of :func:`_rhs` at y into J (see the module doc)."""
    G_att, G_det, lo, hi, brk, brk_free, pk, pl, pt, pt1, pw, pcoef, row_start = sysa[:13]
    x, pc, pv, B, M = sysa[13:]
    drift_on, anti, brk_on, agg_on, cat = flags
    K = y.shape[0] - 1
    J[:, :] = 0.0
    if drift_on:
        eps = 1.4901161193847656e-08
        _drift_only(y, sysa, anti, base)
        for g in range(_GROUPS):
            ytmp[:] = y
            for j in range(g, K, _GROUPS):
                ytmp[j] += eps * max(abs(y[j]), atol[j])
            _drift_only(ytmp, sysa, anti, pert)
            for j in range(g, K, _GROUPS):
                dj = ytmp[j] - y[j]
                for i in range(max(0, j - 2), min(K, j + 3)):
                    J[i, j] += (pert[i] - base[i]) / dj
        ytmp[:] = y
        ytmp[K] += eps * max(abs(y[K]), atol[K])
        dS = ytmp[K] - y[K]
        _drift_only(ytmp, sysa, anti, pert)
        for i in range(K + 1):
            J[i, K] += (pert[i] - base[i]) / dS
        drift_free(y[K], G_att, G_det, lo, hi, pert)
        for j in range(K):
            J[K, j] += pert[j]
    if brk_on:
        for i in range(K):
            for j in range(K):
                J[i, j] += brk[i, j]
        for j in range(K):
            J[K, j] += brk_free[j]
    if agg_on:
        _aggregation_jacobian(y[:K], pk, pl, pt, pt1, pw, pcoef, row_start, floor, J, cat, x,
                              pc, pv, B, M)


@njit(cache=True)
def _lu_factor(A, piv):
    """LU with partial pivoting of A in place (row swaps in ``piv``); False when singular."""
    n = A.shape[0]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        piv[k] = p
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            A[i, k] *= inv
            f = A[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
    return True


@njit(cache=True)
def _lu_solve(LU, piv, b):
    """Solve with the factors of :func:`_lu_factor`, b overwritten by the solution."""
    n = LU.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= LU[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * b[j]
        b[i] = s / LU[i, i]


#: ROS34PW2 (Rang & Angermann 2005, BIT 45:761): 4 stages, order 3 (embedded 2), L-stable,
#: a W-method (its order holds with an approximate Jacobian).
_GAMMA = 0.43586652150845900
_A = np.array([[0.0, 0.0, 0.0],
               [0.87173304301691801, 0.0, 0.0],
               [0.84457060015369423, -0.11299064236484185, 0.0],
               [0.0, 0.0, 1.0]])
_G = np.array([[0.0, 0.0, 0.0],
               [-0.87173304301691801, 0.0, 0.0],
               [-0.90338057013044082, 0.054180672388095326, 0.0],
               [0.24212380706095346, -1.2232505839045147, 0.54526025533510214]])
_B = np.array([0.24212380706095346, -1.2232505839045147, 1.5452602553351020,
               0.43586652150845900])
_BHAT = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.21793326075422950])


@njit(cache=True)
def _step(t, y, h, t_bound, rtol, atol, sysa, flags, floor, f0, J, ws, wstate):  # noqa: C901 - one step with its retries, kept in one compiled function
    """One accepted step from (t, y) with a first try of size h (see the module doc).

    ``ws`` holds the work arrays (W, piv, k (4 x n), u, v, ynew, base, pert, ytmp).
    ``wstate`` = [h of the LU held in W (0: none), steps since J was evaluated, 1 if J is
    older than y]: W is factored again only when h differs; a rejected step with an older J
    first evaluates J at y. Returns (status, h_taken, h_next, nfev, nlu): status 0
    accepted, 1 the step size fell below the floating-point resolution of t. The new state
    is left in ``ynew``.
    """
    W, piv, k, u, v, ynew = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5]
    n = y.shape[0]
    nfev = 0
    nlu = 0
    min_h = 16.0 * np.spacing(max(abs(t), 1e-300))
    while True:
        h = min(h, t_bound - t)
        if h < min_h:
            return 1, h, h, nfev, nlu
        if h != wstate[0]:
            for i in range(n):
                for j in range(n):
                    W[i, j] = -h * _GAMMA * J[i, j]
                W[i, i] += 1.0
            nlu += 1
            wstate[0] = 0.0
            if not _lu_factor(W, piv):
                h *= 0.25
                continue
            wstate[0] = h
        for st in range(4):
            # stage st: (I - h γ J) k_st = h f(y + Σ a k) + h J Σ γ k
            for i in range(n):
                s_a = y[i]
                s_g = 0.0
                for j in range(st):
                    s_a += _A[st, j] * k[j, i]
                    s_g += _G[st, j] * k[j, i]
                u[i] = s_a
                ynew[i] = s_g
            if st == 0:
                v[:] = f0
            else:
                _rhs(u, sysa, flags, floor, v)
                nfev += 1
            for i in range(n):
                acc = 0.0
                if st > 0:
                    for j in range(n):
                        acc += J[i, j] * ynew[j]
                k[st, i] = h * (v[i] + acc)
            _lu_solve(W, piv, k[st])
        err = 0.0
        for i in range(n):
            yn = y[i]
            e = 0.0
            for st in range(4):
                yn += _B[st] * k[st, i]
                e += (_B[st] - _BHAT[st]) * k[st, i]
            ynew[i] = yn
            r = e / (atol[i] + rtol * max(abs(y[i]), abs(yn)))
            err += r * r
        err = np.sqrt(err / n) if err == err else np.inf  # RMS, as scipy's; NaN: reject
        if err <= 1.0:
            fac = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** (-1.0 / 3.0))
            return 0, h, h * fac, nfev, nlu
        if wstate[2] != 0.0:  # an older Jacobian: evaluate it at y and try again
            _jacobian(y, sysa, flags, floor, atol, J, ws[6], ws[7], ws[8])
            nfev += _GROUPS + 1
            wstate[0] = wstate[1] = wstate[2] = 0.0
            continue
        h *= max(0.2, 0.9 * err ** (-1.0 / 3.0)) if err < np.inf else 0.2


@njit(cache=True)
def _run(t, y, h, t_bound, rtol, atol, sysa, flags, floor, f0, J, ws, yold, watch, wstate):
    """Accepted steps from (t, y) until one of the watched events (see Rosenbrock.watch).

    ``watch`` = (t_stop, c0_below, top_from, grow_mass, max_steps, stall_step). Returns
    (status, t, h_last, h_next, steps, tiny, nfev, nlu, njev): status 0 running, 1 failed,
    2 finished; y, yold (the state before the last step), f0 and J are updated in place.
    """
    t_stop, c0_below, top_from, grow_mass, max_steps, stall_step = watch
    x = sysa[13]
    K = y.shape[0] - 1
    ynew, base, pert, ytmp, fold = ws[5], ws[6], ws[7], ws[8], ws[9]
    steps = tiny = nfev = nlu = njev = 0
    h_taken = h
    while True:
        status, h_taken, h, fe, lu = _step(t, y, h, t_bound, rtol, atol, sysa, flags, floor,
                                           f0, J, ws, wstate)
        nfev += fe
        nlu += lu
        if status != 0:
            return 1, t, h_taken, h, steps, tiny, nfev, nlu, njev
        yold[:] = y
        fold[:] = f0
        y[:] = ynew
        t = t_bound if t_bound - t <= h_taken else t + h_taken
        steps += 1
        if h_taken < stall_step * t:
            tiny += 1
        _rhs(y, sysa, flags, floor, f0)
        nfev += 1
        if t >= t_bound:
            return 2, t, h_taken, h, steps, tiny, nfev, nlu, njev
        if wstate[1] < REUSE_STEPS and wstate[0] <= h <= REUSE_GROWTH * wstate[0]:
            # a W-method keeps its order with an older Jacobian: keep W (and its LU) while
            # the controller would not grow the step by more than REUSE_GROWTH
            h = wstate[0]
            wstate[1] += 1.0
            wstate[2] = 1.0
        else:
            _jacobian(y, sysa, flags, floor, atol, J, base, pert, ytmp)
            nfev += _GROUPS + 1
            njev += 1
            wstate[0] = wstate[1] = wstate[2] = 0.0
        c0 = 0.0
        top = 0.0
        for i in range(K):
            c0 += y[i]
            if i >= top_from:
                top += y[i] * x[i]
        if t >= t_stop or c0 < c0_below or top > grow_mass or steps >= max_steps:
            return 0, t, h_taken, h, steps, tiny, nfev, nlu, njev


class Rosenbrock:
    """ROS34PW2 stepped in numba, with the interface of scipy's OdeSolver that the
    discrete driver uses (see the module doc). ``system`` is a
    :class:`~granmix.solvers.discrete.system.DiscreteSystem`."""

    def __init__(self, system, t0, y0, t_bound, *, rtol, atol, first_step=None):
        self.system = system
        if system.agg_on and not hasattr(system, "pk"):
            system._build_pairs()  # the exact grids use the convolution in numpy
        self.sysa, self.flags = _compiled_arrays(system)
        self.t, self.t_bound = float(t0), float(t_bound)
        self.y = np.array(y0, dtype=float)
        self.rtol = float(rtol)
        self.atol = np.broadcast_to(np.asarray(atol, dtype=float), self.y.shape).copy()
        n = self.y.size
        self.J = np.empty((n, n))
        self.f = np.empty(n)
        self._ws = (np.empty((n, n)), np.empty(n, dtype=np.int64), np.empty((4, n)),
                    *(np.empty(n) for _ in range(7)))
        self._old = None
        self._yold = np.empty(n)
        self._wstate = np.zeros(3)
        self._watch = None
        self.steps = self.tiny_steps = 0
        self.nfev = self.njev = self.nlu = 0
        self._eval_at(self.y)
        self.h = float(first_step) if first_step else self._initial_step()
        self.step_size = None
        self.status = "running" if self.t < self.t_bound else "finished"

    def _eval_at(self, y):
        floor = float(self.system.rate_floor)
        _rhs(y, self.sysa, self.flags, floor, self.f)
        ws = self._ws
        _jacobian(y, self.sysa, self.flags, floor, self.atol, self.J, ws[6], ws[7], ws[8])
        self.nfev += 1 + _GROUPS + 1
        self.njev += 1

    def _initial_step(self):
        """Hairer's first guess: a step that changes y by 1 % of its scale."""
        scale = self.atol + self.rtol * np.abs(self.y)
        d0 = float(np.max(np.abs(self.y) / scale))
        d1 = float(np.max(np.abs(self.f) / scale))
        h = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        return min(h, self.t_bound - self.t)

    def watch(self, t_stop, c0_below, top_from, grow_mass, max_steps, stall_step):
        """Let the next :meth:`step` take many steps in one compiled call, stopping after the
        first that passes t_stop, takes C0 below c0_below, puts more than grow_mass of
        cluster mass on the pivots from top_from on, or makes max_steps (``steps`` and
        ``tiny_steps``, those shorter than stall_step θ, count them)."""
        self._watch = (float(t_stop), float(c0_below), int(top_from), float(grow_mass),
                       int(max_steps), float(stall_step))

    def step(self):
        """One accepted step, or, after :meth:`watch`, the steps up to the first event."""
        ws = self._ws
        watch = self._watch or (-np.inf, -np.inf, self.y.size, np.inf, 1, 0.0)
        status, t, h, h_next, steps, tiny, nfev, nlu, njev = _run(
            self.t, self.y, self.h, self.t_bound, self.rtol, self.atol, self.sysa, self.flags,
            float(self.system.rate_floor), self.f, self.J, ws, self._yold, watch, self._wstate)
        self.nfev += nfev
        self.nlu += nlu
        self.njev += njev
        self.steps, self.tiny_steps = steps, tiny
        if status == 1:
            self.status = "failed"
            return
        if steps:
            self._old = (t - h, h, self._yold.copy(), ws[9].copy(), self.y.copy(),
                         self.f.copy())
        self.t, self.step_size, self.h = t, h, h_next
        if status == 2:
            self.status = "finished"

    def dense_output(self):
        """y within the last step: the cubic Hermite interpolant of its ends (third order,
        as the method)."""
        t0, h, y0, f0, y1, f1 = self._old

        def at(t):
            s = (t - t0) / h
            h00, h01 = (1 + 2 * s) * (1 - s) ** 2, s * s * (3 - 2 * s)
            h10, h11 = s * (1 - s) ** 2, s * s * (s - 1)
            return h00 * y0 + h01 * y1 + h * (h10 * f0 + h11 * f1)

        return at


def _compiled_arrays(system):
    """The system's arrays and switches in the order the compiled functions take them."""
    K = system.K
    empty_i = np.zeros(0, dtype=np.int64)
    empty_f = np.zeros(0)
    drift_on = bool(system.det_on or system.att_on)
    agg = bool(system.agg_on)
    brk = system.brk if system.brk_on else np.zeros((0, 0))
    sysa = (np.ascontiguousarray(system.G_att, dtype=float),
            np.ascontiguousarray(system.G_det, dtype=float),
            np.ascontiguousarray(system.d_lo, dtype=float),
            np.ascontiguousarray(system._hi_finite, dtype=float),
            np.ascontiguousarray(brk, dtype=float),
            np.ascontiguousarray(system.brk_free, dtype=float),
            *((np.ascontiguousarray(a, dtype=np.int64) for a in
               (system.pk, system.pl, system.pt, system.pt1)) if agg else
              (empty_i,) * 4),
            *((np.ascontiguousarray(system.pw, dtype=float),
               np.ascontiguousarray(system.pcoef, dtype=float)) if agg else (empty_f,) * 2),
            np.ascontiguousarray(system.row_start, dtype=np.int64) if agg
            else np.zeros(K + 1, dtype=np.int64),
            np.ascontiguousarray(system.x, dtype=float),
            np.ascontiguousarray(system.pc, dtype=np.int64) if agg else empty_i,
            np.ascontiguousarray(system.pv, dtype=float) if agg else empty_f,
            np.zeros(K), np.zeros(K))  # work arrays of the cell sums
    flags = (drift_on, bool(system.antidiffusion), bool(system.brk_on), agg,
             bool(system.cell_average) and agg)
    return sysa, flags
