r"""The ν = 0 closed forms (Eqs. 28-33) and their measures over a whole batch of points.

The formulas are those of :mod:`granmix.solvers.analytic` (Eq. 30 for :math:`C^{(0)}`, the
integral :math:`I = \int C^{(0)}` and Eq. 32 for λ = 0, the logistic Eq. 28 for λ = 1),
written over numpy arrays of points so that a chunk of a map costs a few array operations
instead of one Python call per point. Points are grouped by λ and by the form of
:math:`C^{(1)}` (:data:`granmix.solvers._batch_numba.MODE_CONSTANT` ...), and each group is
evaluated on its own rows.

The measures come from the closed forms themselves:

* the mixing time inverts them exactly: :math:`C^{(1)} = C^{(1)}_0 - S_{target}` gives
  :math:`I^* = -\ln(1 - S_{target})` for λ = 0 (:math:`C^{(1)} - (C^{(1)}_0 - 1) = e^{-I}`;
  :math:`I^* = S_{target}` without attachment), then θ from
  :math:`I(\theta) = \ln(1 + \alpha E)/\alpha`, :math:`E = C^{(0)}_0 (e^{b\theta}-1)/b`;
  for λ = 1 the logistic Eq. 28 solved for θ;
* the validity horizon (first :math:`C^{(1)} = C^{(0)}`) by vectorised root finding
  (Illinois regula falsi, bisection where a bracket end is :math:`-\infty`) inside the first
  grid bracket, as the scalar solver brackets it;
* :math:`C^{(0)}` is monotone (the logistic Eq. 30), so its maximum lies at an end;
* the tail law from :math:`d\ln C^{(1)}/d\theta` at θ_end and θ_end/10.
"""

from __future__ import annotations

import math

import numpy as np

from . import _batch_numba as nb

#: Most Illinois iterations of the horizon (each narrows the bracket; 60 halvings suffice).
ROOT_ITERATIONS = 100


def _phi(rate, theta):
    r""":math:`\varphi(r,\theta) = (1 - e^{-r\theta})/r`, θ at r = 0 (arrays)."""
    safe = np.where(rate != 0, rate, 1.0)
    return np.where(rate != 0, -np.expm1(-rate * theta) / safe, theta)


class ClosedForms:
    """The ν = 0 closed forms of a batch of points (rows of the table of
    :func:`granmix.solvers.batch._model_table`); θ arrays are (points,) or (points, m)."""

    def __init__(self, table: dict, params: np.ndarray):
        self.b, self.a = table["beta_eff"], table["alpha_eff"]
        self.c00, self.c10, self.lam = table["c00"], table["c10"], table["lam"]
        self.att, self.det = table["attachment"], table["detachment"]
        self.params = params
        self.mode = params[:, nb.P_MODE].astype(int)
        self.i_d = params[:, nb.P_ID]
        self.groups = [(lam, mode, np.nonzero((self.lam == lam) & (self.mode == mode))[0])
                       for lam in (0.0, 1.0) for mode in range(5)]
        self.groups = [g for g in self.groups if g[2].size]

    def _cols(self, rows, theta, *names):
        """The parameters ``names`` of ``rows``, shaped to broadcast against ``theta``."""
        shape = (-1,) + (1,) * (theta.ndim - 1)
        return [getattr(self, n)[rows].reshape(shape) for n in names]

    def log_cluster_number(self, theta):
        r""":math:`\ln C^{(0)}` (Eq. 30 in overflow-free form); :math:`\ln C^{(0)}_0 + b\theta`
        without aggregation."""
        b, a, c00 = self._cols(slice(None), theta, "b", "a", "c00")
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            logistic = np.log(c00) - np.log(np.exp(-b * theta) + a * c00 * _phi(b, theta))
            return np.where(a == 0, np.log(c00) + b * theta, logistic)

    def _integral(self, rows, theta):
        r""":math:`I(\theta) = \int_0^\theta C^{(0)}` of ``rows`` (log of Eq. 32)."""
        b, a, c00 = self._cols(rows, theta, "b", "a", "c00")
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            bt = b * theta
            grown = np.where(bt > 30, bt + np.log(-np.expm1(-np.maximum(bt, 30))),
                             np.log(np.expm1(np.minimum(bt, 30))))
            log_e = np.where(b > 0, np.log(c00) - np.log(np.where(b > 0, b, 1.0)) + grown,
                             np.log(c00) + np.log(theta))
            safe_a = np.where(a > 0, a, 1.0)
            log_ae = np.log(safe_a) + log_e
            with_agg = np.where(log_ae < 30, np.log1p(np.exp(np.minimum(log_ae, 30))),
                                log_ae + np.log1p(np.exp(-np.maximum(log_ae, 30)))) / safe_a
            out = np.where(a > 0, with_agg, np.exp(log_e))
        return np.where(theta == 0, 0.0, out)

    def _log_mass_group(self, lam, mode, rows, theta):
        c10, = self._cols(rows, theta, "c10")
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            if mode == nb.MODE_CONSTANT:
                return np.broadcast_to(np.log(c10), theta.shape)
            if lam == 1.0:
                if mode == nb.MODE_LINEAR:  # no attachment: C1 = C1_0 e^{-θ}
                    return np.log(c10) - theta
                final = c10 - 1.0
                if mode in (nb.MODE_UNIT, nb.MODE_SATURATING):  # Eq. 28 generalised
                    return np.log(c10) - np.log(np.exp(-final * theta) + c10 * _phi(final, theta))
                decay = -final
                return np.log(c10) - decay * theta - np.log1p((c10 / decay)
                                                              * -np.expm1(-decay * theta))
            integral = self._integral(rows, theta)
            if mode == nb.MODE_LINEAR:  # C1 = C1_0 - I
                return np.log(np.maximum(c10 - integral, 0.0))
            if mode == nb.MODE_UNIT:  # Eq. 32
                return -integral
            if mode == nb.MODE_DISPERSING:
                i_d, = self._cols(rows, theta, "i_d")
                return np.log1p(-c10) + np.log(np.expm1(np.maximum(i_d - integral, 0.0)))
            return np.log(c10 - 1.0 + np.exp(-integral))

    def log_mass(self, theta):
        r""":math:`\ln C^{(1)}` (Eq. 32 for λ = 0, Eq. 28 for λ = 1, generalised to any
        :math:`C^{(1)}_0` and to either transfer switched off); -inf once the mass is gone."""
        out = np.empty(theta.shape)
        for lam, mode, rows in self.groups:
            out[rows] = self._log_mass_group(lam, mode, rows, theta[rows])
        return out

    def theta_of_integral(self, integral):
        r"""θ where :math:`I(\theta)` reaches ``integral`` (per point): inverting
        :math:`I = \ln(1+\alpha E)/\alpha` and :math:`E = C^{(0)}_0 (e^{b\theta}-1)/b`;
        inf where it is never reached in floats."""
        a, b = self.a, self.b
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            e = np.where(a > 0, np.expm1(a * integral) / np.where(a > 0, a, 1.0), integral)
            x = e / self.c00
            theta = np.where(b > 0, np.log1p(b * x) / np.where(b > 0, b, 1.0), x)
        return np.where(np.isnan(integral), np.nan, np.where(np.isinf(e), np.inf, theta))

    def dispersal_time(self):
        """θ where the cluster mass reaches zero (λ = 0: I = I_d), NaN where it never does."""
        finite = (self.lam == 0) & (self.i_d > 0) & np.isfinite(self.i_d)
        return np.where(finite, self.theta_of_integral(np.where(finite, self.i_d, np.nan)),
                        np.nan)

    def mixing_time(self, target_S: float):
        r"""θ where :math:`S = C^{(1)}_0 - C^{(1)}` first reaches ``target_S`` (exact
        inverse of the closed forms); NaN where :math:`C^{(1)}` never falls that far."""
        c10, lam = self.c10, self.lam
        gap = c10 - target_S
        final = c10 - 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            # lam = 0: C1 - (C1_0 - 1) = e^{-I}; without attachment C1 = C1_0 - I
            i_star = np.where(self.att, -math.log1p(-target_S) if target_S < 1 else np.inf,
                              target_S)
            lam0 = self.theta_of_integral(i_star)
            # lam = 1: the logistic Eq. 28 solved for θ; without attachment C1_0 e^{-θ}
            safe = np.where(final != 0, final, 1.0)
            logistic = np.where(final != 0, -(np.log1p(final) + np.log1p(-final / gap)) / safe,
                                1.0 / gap - 1.0)
            lam1 = np.where(self.att, logistic, -np.log1p(-target_S / c10))
            out = np.where(lam == 0, lam0, lam1)
        floor = np.where(self.att, np.maximum(final, 0.0), 0.0)  # C1 as θ → ∞
        reachable = self.det & (gap > 0) & (gap > floor)
        return np.where(reachable & np.isfinite(out), out, np.nan)

    def take(self, rows) -> ClosedForms:
        """The closed forms of a subset of the points."""
        sub = object.__new__(ClosedForms)
        for name in ("b", "a", "c00", "c10", "lam", "att", "det", "params", "mode", "i_d"):
            setattr(sub, name, getattr(self, name)[rows])
        sub.groups = [(lam, mode, np.nonzero((sub.lam == lam) & (sub.mode == mode))[0])
                      for lam in (0.0, 1.0) for mode in range(5)]
        sub.groups = [g for g in sub.groups if g[2].size]
        return sub

    def horizon_gap(self, theta):
        r""":math:`\ln C^{(1)} - \ln C^{(0)}`, zero at the validity horizon."""
        return self.log_mass(theta) - self.log_cluster_number(theta)


def first_root(closed: ClosedForms, lo, hi, g_lo, g_hi):
    """Where ``closed.horizon_gap`` changes sign inside [lo, hi] (per point, g_lo >= 0 > g_hi):
    Illinois regula falsi, with bisection where g_hi is -inf; then the last bracket is
    interpolated linearly."""
    lo, hi, g_lo, g_hi = (np.array(v, dtype=float) for v in (lo, hi, g_lo, g_hi))
    side = np.zeros(lo.size, dtype=int)
    active = np.arange(lo.size)
    for _ in range(ROOT_ITERATIONS):
        done = (hi[active] - lo[active] <= 4e-16 * hi[active]) | (g_hi[active] == g_lo[active])
        active = active[~done]
        if active.size == 0:
            break
        l, h, gl, gh = lo[active], hi[active], g_lo[active], g_hi[active]
        with np.errstate(invalid="ignore", over="ignore"):
            sigma = (l * gh - h * gl) / (gh - gl)
        sigma = np.where(np.isfinite(gh) & (l < sigma) & (sigma < h), sigma, 0.5 * (l + h))
        g = closed.take(active).horizon_gap(sigma)
        exact = g == 0
        lo[active[exact]] = hi[active[exact]] = sigma[exact]
        left = (g > 0) | np.isnan(g)  # NaN cannot happen inside a live bracket
        s = side[active]
        # the root lies right of sigma: sigma is the new lo (halve g_hi after two such)
        r = active[left & ~exact]
        lo[r], g_lo[r] = sigma[left & ~exact], g[left & ~exact]
        g_hi[r[s[left & ~exact] == -1]] *= 0.5
        side[r] = -1
        q = active[~left & ~exact]
        hi[q], g_hi[q] = sigma[~left & ~exact], g[~left & ~exact]
        g_lo[q[s[~left & ~exact] == 1]] *= 0.5
        side[q] = 1
    with np.errstate(invalid="ignore", divide="ignore"):
        w = g_lo / (g_lo - g_hi)
    return np.where(np.isfinite(g_hi) & np.isfinite(w) & (g_lo != g_hi), lo + w * (hi - lo), hi)


def closed_form_points(table: dict, params: np.ndarray, theta, target_S: float) -> dict:
    """The columns of the ν = 0 points of ``table`` (see ``batch._columns``): the grid rows of
    ln C0 and ln C1, and every measure."""
    from .batch import largest_cluster_number, mixing_status, tail_law

    closed = ClosedForms(table, params)
    n, t_end = closed.b.size, float(theta[-1])
    status = np.zeros(n, np.int8)
    t_stop = np.full(n, t_end)
    with np.errstate(divide="ignore", invalid="ignore"):  # C0 = C0_0 e^{bθ} leaves the floats
        t_over = np.where((closed.a == 0) & (closed.b > 0),
                          (nb.LOG_OVERFLOW - np.log(closed.c00)) / closed.b, np.inf)
    over = t_over < t_end
    t_stop[over], status[over] = t_over[over], 2
    t_disp = closed.dispersal_time()
    dispersed = np.isfinite(t_disp) & (t_disp <= t_end)
    t_stop[dispersed], status[dispersed] = t_disp[dispersed], 1
    over &= ~dispersed  # the mass is gone before C0 leaves the floats
    # the grid rows, θ clipped to where each point stops
    clipped = np.minimum(theta[None, :], t_stop[:, None])
    lc0, lc1 = closed.log_cluster_number(clipped), closed.log_mass(clipped)
    gap = lc1 - lc0
    rows_c0, rows_c1 = lc0.copy(), lc1.copy()
    gone = dispersed[:, None] & (theta[None, :] >= t_stop[:, None])
    rows_c0[gone], rows_c1[gone] = -np.inf, -np.inf
    past = over[:, None] & (theta[None, :] > t_stop[:, None])
    rows_c0[past], rows_c1[past] = np.nan, np.nan
    part = {"log_c0": rows_c0, "log_c1": rows_c1, "status": status, "steps": 0,
            "method": 1, "theta_end": t_stop, "dispersal_time": np.where(dispersed, t_disp,
                                                                         np.nan)}
    part["horizon"] = _horizon(closed, clipped, gap)
    mixing = closed.mixing_time(target_S)
    mixing = np.where(mixing <= t_stop, mixing, np.nan)
    at_dispersal = dispersed & (table["c10"] - target_S == 0)
    part["mixing_time"] = np.where(at_dispersal, t_disp, mixing)
    ends = np.column_stack([t_stop, 0.1 * t_stop])
    l0_ends, l1_ends = closed.log_cluster_number(ends), closed.log_mass(ends)
    part["clusters_max"], part["theta_clusters_max"] = largest_cluster_number(
        np.log(closed.c00), l0_ends[:, 0], t_stop)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        part["intensity_end"] = np.where(dispersed, 0.0, np.exp(l1_ends[:, 0]))
        part["scale_end"] = np.where(dispersed, 0.0, np.exp(l1_ends[:, 0] - l0_ends[:, 0])
                                     * closed.c00 / closed.c10)
        rate_end = np.where(dispersed, np.nan,
                            -nb.log_mass_rates(params, l0_ends[:, 0], l1_ends[:, 0]))
        rate_tenth = np.where(dispersed, np.nan,
                              -nb.log_mass_rates(params, l0_ends[:, 1], l1_ends[:, 1]))
    part["tail_exponent"], part["tail_rate"] = tail_law(rate_end, rate_tenth, t_stop)
    part["mixing_status"] = mixing_status(part["mixing_time"], part["horizon"], status,
                                          table["c10"], table["attachment"],
                                          table["detachment"], target_S)
    return part


def _horizon(closed: ClosedForms, clipped, gap):
    """First θ with C1 < C0: the first grid bracket (grid clipped to θ_end), then
    :func:`first_root` inside it."""
    below = gap < 0
    hit = below.any(axis=1)
    k = np.argmax(below, axis=1)
    out = np.full(gap.shape[0], np.nan)
    at_start = hit & (k == 0)
    out[at_start] = clipped[at_start, 0]
    inner = np.nonzero(hit & (k > 0))[0]
    if inner.size:
        kk = k[inner]
        out[inner] = first_root(closed.take(inner), clipped[inner, kk - 1], clipped[inner, kk],
                                gap[inner, kk - 1], gap[inner, kk])
    return out
