"""The discretised population balance on a size grid: right side and Jacobian."""

from __future__ import annotations

import functools

import numpy as np

from ... import rates
from ...model import MixingModel
from ...numerics.fixed_pivot import fixed_pivot_split
from .fragments import fragment_operator
from .grid import SizeGrid

#: Grids of at most this many classes keep their aggregation pairs (:func:`pair_structure`)
#: for later systems on the same grid: building them is a tenth to a fifth of a coarse
#: solve on a small grid, and their memory (about 70 bytes a pair) stays below 1 MB each.
PAIRS_CACHED_UP_TO = 160


def pair_structure(pivots: np.ndarray) -> tuple:
    """The aggregation pairs of a grid, which depend on its pivots alone.

    Returns ``(k, l, t, t1, w, v, cell, self_pair, row_start, n_allowed)``: the pairs of
    pivots k <= l whose aggregate v = x_k + x_l fits below the top (row by row in k), the
    fixed-pivot split of v over pivots t, t1 = t + 1 with weight w to t, the cell of v (cells
    end half-way between pivots; the cell-average rule), whether k = l, where each row k
    starts, and for each pivot the number of partners whose aggregate fits. Small grids'
    are kept (:data:`PAIRS_CACHED_UP_TO`), read-only.
    """
    if pivots.size <= PAIRS_CACHED_UP_TO:
        return _cached_pairs(np.ascontiguousarray(pivots, dtype=np.int64).tobytes())
    return _pairs(pivots.astype(float))


@functools.lru_cache(maxsize=32)
def _cached_pairs(pivot_bytes: bytes) -> tuple:
    out = _pairs(np.frombuffer(pivot_bytes, dtype=np.int64).astype(float))
    for a in out:
        a.flags.writeable = False
    return out


def _pairs(x: np.ndarray) -> tuple:
    K = x.size
    kk, ll = np.triu_indices(K)
    v = x[kk] + x[ll]
    ok = v <= x[-1]
    kk, ll, v = kk[ok], ll[ok], v[ok]
    t, t1, w = fixed_pivot_split(x, v)
    row_start = np.searchsorted(kk, np.arange(K + 1)).astype(np.int64)
    cell = np.searchsorted((x[:-1] + x[1:]) / 2.0, v, side="right").astype(np.int64)
    # pairs whose product would pass the top pivot are not formed (reported): the partners
    # of pivot k whose aggregate fits are the first n_k pivots
    n_allowed = np.searchsorted(x, x[-1] - x, side="right")
    return kk, ll, t, t1, w, v, cell, kk == ll, row_start, n_allowed


class DiscreteSystem:
    """The discretised population balance of one model on one grid: right side and Jacobian.

    The state is ``y = [C_0, ..., C_{K-1}, S]`` with ``C_k`` the number concentration at
    pivot k (clusters of exactly ``pivots[k]`` particles on exact classes).
    """

    def __init__(self, model: MixingModel, grid: SizeGrid, antidiffusion: bool = True,
                 compiled: bool = False, cell_average: bool = False):
        self.model = model
        #: aggregates placed by the cell-average rule (:meth:`cell_average_targets`) instead
        #: of the fixed-pivot rule (the same on exact grids)
        self.cell_average = bool(cell_average) and not grid.is_exact
        self.compiled = bool(compiled)
        self.antidiffusion = bool(antidiffusion) and not grid.is_exact
        self.grid = grid
        x = grid.pivots.astype(float)
        self.x = x
        K = x.size
        self.K = K
        r = rates.rates_of(model)
        self.rates = r
        # --- detachment and attachment: the ±1 shifts (see drift_weights) ---------------
        self.det_on = r.detachment > 0
        self.att_on = r.attachment > 0
        #: rates per cluster at each pivot: detachment i^λ, attachment per unit S (S i^λ)
        self.G_det = rates.detachment_rate(r, x)
        self.G_att = rates.attachment_rate(r, x, 1.0)
        self.d_lo = np.concatenate([[1.0], np.diff(x)])   # to the pivot below (or size 1)
        self.d_hi = np.concatenate([np.diff(x), [np.inf]])  # to the pivot above
        self._hi_finite = np.concatenate([np.diff(x), [1.0]])
        self._hi_or_zero = np.concatenate([np.diff(x), [0.0]])
        # --- breakage -------------------------------------------------------------------
        self.brk_on = r.beta > 0
        if self.brk_on:
            F, free = fragment_operator(grid, model, compiled=self.compiled)
            rate = rates.breakage_rate(r, x)
            self.brk = (F - np.eye(K)) * rate[None, :]
            self.brk_free = free * rate
        else:
            self.brk = None
            self.brk_free = np.zeros(K)
        # --- aggregation: constant kernel 2α per unordered pair -------------------------
        self.alpha = rates.aggregation_rate(r) / 2.0  # α: the pair rate 2α, halved for i = j
        #: aggregation pair rates below this are skipped (set by the solver from its atol)
        self.rate_floor = 0.0
        self.agg_on = self.alpha > 0
        #: on consecutive sizes (full grid) aggregation is a direct convolution (np.convolve)
        self.by_convolution = grid.is_exact
        if self.agg_on and not self.by_convolution:
            self._build_pairs()

    # --- detachment and attachment -------------------------------------------------------
    def drift_weights(self, S):
        r"""Rates (per cluster) of moving one pivot up and one pivot down, and their S-derivatives.

        An event shifts a cluster at pivot x by ±1: detachment at rate :math:`x^\lambda`,
        attachment at rate :math:`S x^\lambda`. Over the pivots the shift becomes moves to the
        neighbours, a distance :math:`\Delta_\pm` away, at rates :math:`w_\pm` chosen so that
        the moves have the events' mean :math:`m = (S - 1)x^\lambda` (cluster mass, hence
        the mass balance, exactly) and, where the weights stay non-negative, their variance
        :math:`V = (1 + S)x^\lambda`:

        .. math::

           w_+ = \frac{V + m\Delta_-}{\Delta_+(\Delta_+ + \Delta_-)},\qquad
           w_- = \frac{V - m\Delta_+}{\Delta_-(\Delta_+ + \Delta_-)} .

        On exact classes (:math:`\Delta_\pm = 1`) these are the events themselves,
        :math:`w_+ = S x^\lambda`, :math:`w_- = x^\lambda`. In wide sections, where matching
        V would need a negative weight, the move is upwind (:math:`w = |m|/\Delta`),
        number- and mass-conserving with extra spread. Matching V where it can matters when
        S is near 1: attachment and detachment then nearly cancel, and moving them apart
        (each upwind) would spread the sizes by a random walk of section width.
        From the smallest class (2 particles) the move down is the cluster's dissolution.
        """
        c = self._drift_coefficients()
        top = c["top"]
        m = S * self.G_att - self.G_det
        # the three-point weights are linear in S: w = S a + b
        up, dup = S * c["up_a"] + c["up_b"], c["up_a"]
        down, ddown = S * c["dn_a"] + c["dn_b"], c["dn_a"]
        # where matching V needs a negative weight, move upwind and keep the missing
        # (negative) weight as the coefficient of a limited anti-diffusive transfer
        clip = up < 0
        if clip.any():
            anti_dn = np.where(clip, -up, 0.0)
            up, dup = np.where(clip, 0.0, up), np.where(clip, 0.0, dup)
            down = np.where(clip, -m * c["inv_lo"], down)
            ddown = np.where(clip, -self.G_att * c["inv_lo"], ddown)
        else:
            anti_dn = c["zeros"]
        clip = down < 0
        if clip.any():
            anti_up = np.where(clip & ~top, -down, 0.0)
            up = np.where(clip, m * c["inv_hi"], up)
            dup = np.where(clip, self.G_att * c["inv_hi"], dup)
            down, ddown = np.where(clip, 0.0, down), np.where(clip, 0.0, ddown)
        else:
            anti_up = c["zeros"]
        if not self.antidiffusion:
            anti_dn = anti_up = c["zeros"]
        # the largest limiter weights that keep every concentration non-negative
        with np.errstate(divide="ignore", invalid="ignore"):
            lim_dn = np.where(anti_dn > 0, -m * c["inv_hi"] / anti_dn, 1.0)
            lim_up = np.where(anti_up > 0, m * c["inv_lo"] / anti_up, 1.0)
        return up, down, dup, ddown, (anti_dn, anti_up, lim_dn, lim_up)

    def _drift_coefficients(self):
        """The S-independent parts of :meth:`drift_weights` (computed once per grid)."""
        c = getattr(self, "_drift_c", None)
        if c is not None:
            return c
        lo = self.d_lo
        top = np.isinf(self.d_hi)
        hi = np.where(top, 1.0, self.d_hi)  # placeholder at the top, where w+ = 0
        Ga, Gd = self.G_att, self.G_det
        # w+ = (V + m lo)/(hi (hi + lo)), w- = (V - m hi)/(lo (hi + lo)), with
        # m = S Ga - Gd and V = S Ga + Gd; at the top w+ = 0 and w- = -m/lo
        up_a = np.where(top, 0.0, Ga * (1.0 + lo) / (hi * (hi + lo)))
        up_b = np.where(top, 0.0, Gd * (1.0 - lo) / (hi * (hi + lo)))
        dn_a = np.where(top, -Ga / lo, Ga * (1.0 - hi) / (lo * (hi + lo)))
        dn_b = np.where(top, Gd / lo, Gd * (1.0 + hi) / (lo * (hi + lo)))
        self._drift_c = c = {"top": top, "up_a": up_a, "up_b": up_b, "dn_a": dn_a,
                             "dn_b": dn_b, "inv_lo": 1.0 / lo,
                             "inv_hi": np.where(top, 0.0, 1.0 / hi), "zeros": np.zeros_like(lo)}
        return c

    def _antidiffusion(self, C, anti, jac=None, S=None):
        r"""The limited anti-diffusive transfers of wide sections, added to dC/dθ (or to J).

        Where detachment outweighs attachment so much that the three-point weights would
        need :math:`w_+ = -a < 0` at pivot k, the clusters move upwind and a transfer
        :math:`T = a\,H`, :math:`H = \ell C_kC_{k+1}/(C_{k+1} + \ell C_k)`, goes from pivot
        k+1 to k, with :math:`(\Delta_+/\Delta_-)T` less moved down from k. This keeps
        number and mass exactly and the variance of the shifts where the distribution is
        smooth. The limiter weight :math:`\ell = |m|/(\Delta_+ a) > 1` is the largest for
        which both :math:`T \le a C_{k+1}` and the reduced move down stays >= 0, so no
        concentration can be driven negative. The mirror image serves attachment-dominated
        drift (S > 1). ``S`` is needed for the Jacobian's S-column (by central difference).
        """
        anti_dn, anti_up, lim_dn, lim_up = anti
        K = self.K
        Cp = np.maximum(C, 0.0)
        lo_c, hi_c = Cp[:-1], Cp[1:]
        finite_hi = np.where(np.isinf(self.d_hi), 0.0, self.d_hi)
        # down-drift: pair (k, k+1), coefficient at pivot k
        a, ld = anti_dn[:-1], lim_dn[:-1]
        rho = finite_hi[:-1] / self.d_lo[:-1]
        # up-drift: pair (k-1, k), coefficient at pivot k
        b, lu = anti_up[1:], lim_up[1:]
        rho_u = self.d_lo[1:] / np.where(finite_hi[1:] > 0, finite_hi[1:], 1.0)
        den_d = hi_c + ld * lo_c
        den_u = lo_c + lu * hi_c
        with np.errstate(invalid="ignore", divide="ignore"):
            Hd = np.where(den_d > 0, ld * lo_c * hi_c / den_d, 0.0)
            Hu = np.where(den_u > 0, lu * lo_c * hi_c / den_u, 0.0)
        if jac is None:
            out = np.zeros(K)
            T = a * Hd
            out[:-1] += (1.0 + rho) * T
            out[1:] -= T
            out[:-2] -= (rho * T)[1:]
            Tu = b * Hu
            out[1:] += (1.0 + rho_u) * Tu
            out[:-1] -= Tu
            out[2:] -= (rho_u * Tu)[:-1]
            return out
        with np.errstate(invalid="ignore", divide="ignore"):
            dHd_lo = np.where(den_d > 0, ld * (hi_c / den_d) ** 2, 0.0)
            dHd_hi = np.where(den_d > 0, (ld * lo_c / den_d) ** 2, 0.0)
            dHu_lo = np.where(den_u > 0, (lu * hi_c / den_u) ** 2, 0.0)
            dHu_hi = np.where(den_u > 0, lu * (lo_c / den_u) ** 2, 0.0)
        J = jac
        n = K - 1
        k = np.arange(n)
        for coef, rows_shift in (((1.0 + rho), 0), (-np.ones(n), 1), (-rho, -1)):
            rows = k + rows_shift
            ok = (rows >= 0) & (rows < K)
            np.add.at(J, (rows[ok], k[ok]), (coef * a * dHd_lo)[ok])
            np.add.at(J, (rows[ok], k[ok] + 1), (coef * a * dHd_hi)[ok])
        # up-drift pairs (k-1, k) = (k', k'+1) with coefficient at k'+1
        for coef, rows_shift in (((1.0 + rho_u), 1), (-np.ones(n), 0), (-rho_u, 2)):
            rows = k + rows_shift
            ok = (rows >= 0) & (rows < K)
            np.add.at(J, (rows[ok], k[ok]), (coef * b * dHu_lo)[ok])
            np.add.at(J, (rows[ok], k[ok] + 1), (coef * b * dHu_hi)[ok])
        # dependence on S (through a and the limiter weight): central difference
        h = 1e-7 * max(1.0, abs(S))
        plus = self._antidiffusion(C, self.drift_weights(S + h)[4])
        minus = self._antidiffusion(C, self.drift_weights(S - h)[4])
        J[:K, K] += (plus - minus) / (2.0 * h)
        return J

    def _drift_free(self, up, down):
        """Free particles made per unit C_k by the moves: mass moved down minus mass moved up
        (a cluster of 2 that moves down dissolves: both its particles become free)."""
        free = down * self.d_lo - up * self._hi_or_zero
        free[0] += down[0]  # the remnant single particle of a dissolved pair
        return free

    # --- aggregation ------------------------------------------------------------------------
    def _build_pairs(self):
        p = pair_structure(self.grid.pivots)
        self.pk, self.pl, self.pt, self.pt1, self.pw, self.pv, self.pc, self.pself, \
            self.row_start, self._n_allowed = p
        self.pcoef = np.where(self.pself, self.alpha, 2.0 * self.alpha)
        self._gains = None

    @property
    def _gain_matrix(self):
        """Gains as a sparse map from the pair products C_k C_l (k <= l) to the pivots they go
        to (numpy path; built on first use)."""
        if self._gains is None:
            from scipy import sparse

            P = self.pk.size
            self._gains = sparse.csr_matrix(
                (np.concatenate([self.pcoef * self.pw, self.pcoef * (1.0 - self.pw)]),
                 (np.concatenate([self.pt, self.pt1]), np.tile(np.arange(P), 2))),
                shape=(self.K, P))
        return self._gains

    def _allowed_sum(self, C):
        """For each k, the sum of C_j over the partners j whose aggregate fits the grid."""
        if self.by_convolution:
            # sizes x_k = k + 2: partner j allowed when x_k + x_j <= x_top
            top = int(self.x[-1])
            csum = np.concatenate([[0.0], np.cumsum(C)])
            limit = np.clip(top - self.grid.pivots - 1, 0, self.K)  # number of allowed j
            return csum[limit]
        return np.concatenate([[0.0], np.cumsum(C)])[self._n_allowed]

    def cell_average_targets(self, C):
        r"""Where each pair's aggregate goes under the cell-average rule: ``(pt, pt1, pw)``.

        The cell-average technique (Kumar et al. 2006, Chem. Eng. Sci. 61:3327) gathers the
        aggregates born in each cell (from half-way to the pivot below to half-way to the one
        above) and places their total number B and mass M on the cell's pivot :math:`x_c`
        and the neighbour on the side of their mean size :math:`\bar v = M/B`, so that
        number and mass are kept: :math:`(B x_{c+1} - M)/(x_{c+1} - x_c)` to :math:`x_c` and
        :math:`(M - B x_c)/(x_{c+1} - x_c)` to :math:`x_{c+1}` when :math:`\bar v \ge x_c`
        (mirror image below). Per pair this is the fixed-pivot split with the neighbour
        chosen by the cell's mean instead of the aggregate's own size, so the weight to
        ``pt`` may leave [0, 1] while each cell's sum stays non-negative. It spreads the
        sizes much less than the fixed-pivot rule on coarse sections (PSD_opt's discrete
        PBE uses it). A cell without births takes the pair's own side.
        """
        x, pc, v = self.x, self.pc, self.pv
        r = self.pcoef * C[self.pk] * C[self.pl]
        B = np.bincount(pc, r, minlength=self.K)
        M = np.bincount(pc, r * v, minlength=self.K)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(B[pc] != 0.0, M[pc] / np.where(B[pc] != 0.0, B[pc], 1.0), v)
        up = ((mean >= x[pc]) | (pc == 0)) & (pc < self.K - 1)
        lo = np.where(up, pc, pc - 1)
        hi = lo + 1
        w = (x[hi] - v) / (x[hi] - x[lo])
        return lo, hi, w

    def aggregation_rate(self, C):
        """Aggregation part of dC/dθ (number- and mass-conserving fixed-pivot convolution, or
        the cell-average rule with ``cell_average``)."""
        K = self.K
        if self.cell_average:
            t, t1, w = self.cell_average_targets(C)
            r = self.pcoef * C[self.pk] * C[self.pl]
            gain = np.bincount(t, r * w, minlength=K) + np.bincount(t1, r * (1.0 - w),
                                                                    minlength=K)
            return gain - 2.0 * self.alpha * C * self._allowed_sum(C)
        if self.by_convolution:
            conv = np.convolve(C, C)  # index m <-> size m + 4
            gain = np.zeros(K)
            # size v = k + 2 gets conv[v - 4] = conv[k - 2]
            gain[2:] = self.alpha * conv[:K - 2]
            return gain - 2.0 * self.alpha * C * self._allowed_sum(C)
        if not self.compiled:
            gain = self._gain_matrix @ (C[self.pk] * C[self.pl])
            return gain - 2.0 * self.alpha * C * self._allowed_sum(C)
        from ._numba import aggregation_rate

        out = np.zeros(K)
        aggregation_rate(np.ascontiguousarray(C), self.pk, self.pl, self.pt, self.pt1,
                         self.pw, self.pcoef, self.row_start, self.rate_floor, out)
        return out

    def aggregation_jacobian(self, C):
        K = self.K
        if self.by_convolution:
            idx = np.arange(K)
            diff = idx[:, None] - idx[None, :] - 2  # index of partner size (v - x_i) - 2
            J = np.where(diff >= 0, 2.0 * self.alpha * C[np.clip(diff, 0, K - 1)], 0.0)
            top = int(self.x[-1])
            allowed = (self.x[:, None] + self.x[None, :]) <= top
            J -= 2.0 * self.alpha * C[:, None] * allowed
            J[idx, idx] -= 2.0 * self.alpha * self._allowed_sum(C)
            return J
        pt, pt1, pw = self.cell_average_targets(C) if self.cell_average else \
            (self.pt, self.pt1, self.pw)
        a = self.pcoef * C[self.pl]  # d r / d C_k (for k != l)
        b = self.pcoef * C[self.pk]  # d r / d C_l
        a = np.where(self.pself, 2.0 * self.pcoef * C[self.pk], a)
        rows, cols, vals = [], [], []
        for row, sign in ((pt, pw), (pt1, 1.0 - pw),
                          (self.pk, -1.0), (self.pl, -1.0)):
            rows += [row, row]
            cols += [self.pk, self.pl]
            s = np.broadcast_to(sign, a.shape)
            vals += [s * a, np.where(self.pself, 0.0, s * b)]
        rows = np.concatenate(rows)
        cols = np.concatenate(cols)
        vals = np.concatenate(vals)
        return np.bincount(rows * K + cols, vals, minlength=K * K).reshape(K, K)

    # --- the whole right side -------------------------------------------------------------
    def initial_state(self, initial_size: int) -> np.ndarray:
        y = np.zeros(self.K + 1)
        y[self.grid.index(initial_size)] = self.model.c00
        return y

    def rhs_numpy(self, t, y):
        """The drift part of :meth:`rhs` (attachment and detachment) in numpy."""
        out = np.zeros(self.K + 1)
        self._drift_into(y[:-1], y[-1], out)
        return out

    def _drift_into(self, C, S, out):
        """Add the drift part of dy/dθ (attachment and detachment) into ``out``."""
        up, down, _, _, anti = self.drift_weights(S)
        dC = out[:-1]
        uC, dnC = up * C, down * C
        dC -= uC + dnC
        dC[1:] += uC[:-1]
        dC[:-1] += dnC[1:]
        out[-1] += self._drift_free(up, down) @ C
        if self.antidiffusion and (anti[0].any() or anti[1].any()):
            dC += self._antidiffusion(C, anti)

    def rhs(self, t, y):
        C, S = y[:-1], y[-1]
        out = np.zeros(self.K + 1)
        dC = out[:-1]
        if (self.det_on or self.att_on) and self.compiled:
            from ._numba import drift_rate

            out[-1] += drift_rate(np.ascontiguousarray(C), float(S), self.G_att, self.G_det,
                                  self.d_lo, self._hi_finite, self.antidiffusion, dC)
        elif self.det_on or self.att_on:
            self._drift_into(C, S, out)
        if self.brk_on:
            dC += self.brk @ C
            out[-1] += self.brk_free @ C
        if self.agg_on:
            dC += self.aggregation_rate(C)
        return out

    def jac(self, t, y, aggregation=True):
        """The exact Jacobian of :meth:`rhs` (without the aggregation part when
        ``aggregation`` is False: the limit operator of the late decay)."""
        C, S = y[:-1], y[-1]
        K = self.K
        J = np.zeros((K + 1, K + 1))
        idx = np.arange(K)
        if self.det_on or self.att_on:
            up, down, dup, ddown, anti = self.drift_weights(S)
            J[idx, idx] -= up + down
            J[idx[1:], idx[:-1]] += up[:-1]
            J[idx[:-1], idx[1:]] += down[1:]
            J[K, :K] += self._drift_free(up, down)
            J[:K, K] -= (dup + ddown) * C
            J[1:K, K] += (dup * C)[:-1]
            J[:K - 1, K] += (ddown * C)[1:]
            J[K, K] += self._drift_free(dup, ddown) @ C
            if self.antidiffusion:
                self._antidiffusion(C, anti, jac=J, S=S)
        if self.brk_on:
            J[:K, :K] += self.brk
            J[K, :K] += self.brk_free
        if self.agg_on and aggregation:
            J[:K, :K] += self.aggregation_jacobian(C)
        return J

    def top_octave_mass(self, C) -> float:
        """Cluster mass in the top octave of the grid (sizes above max_size/2), over C1_0.

        Aggregates that would pass the top are not formed and attachment is blocked there,
        so this share should stay small: raise ``max_size`` when it does not.
        """
        top = self.x > self.x[-1] / 2.0
        return (C[..., top] @ self.x[top]) / self.model.c10

