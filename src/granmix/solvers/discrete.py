r"""The particle-resolved model: a population balance over integer cluster sizes.

The moment equations (Eqs. 23-27 of McCoy & Madras 2005) treat cluster mass as continuous.
This solver follows the exact integer-size counterpart of Eqs. 3-4 and 9: clusters hold
i >= 2 whole particles, free particles are counted apart, and the full size distribution
:math:`C_i(\theta)` is computed.

The model (dimensionless, Eq. 22)
---------------------------------
:math:`C_i` is the scaled number concentration of clusters of i >= 2 particles
(:math:`c_i/m_f^{(0)}`) and S that of free particles (:math:`m^{(0)}/m_f^{(0)}`). All rates
are per cluster of i particles and per unit θ:

* **detachment** i → (i−1) + one free particle, at rate :math:`i^\lambda` (from
  :math:`\kappa_d x^\lambda/\kappa_d x_m^\lambda`); a cluster of 2 gives two free particles;
* **attachment** i + free particle → i+1, at rate :math:`i^\lambda S` (from
  :math:`\kappa_g x^\lambda m^{(0)}/\kappa_d x_m^\lambda`, with
  :math:`m_f^{(0)} = \kappa_d/\kappa_g`);
  free particles do not pair up into new clusters;
* **aggregation** i + j → i+j with the rates of Eq. 9, a constant kernel 2α per unordered
  pair of clusters:

  .. math::

     \Bigl(\frac{dC_k}{d\theta}\Bigr)_{agg} = \alpha \sum_{i+j=k} C_i C_j - 2\alpha C_k C^{(0)},

  so that aggregation alone gives :math:`dC^{(0)}/d\theta = -\alpha (C^{(0)})^2` (Eq. 23);
* **breakage** at rate :math:`\beta i^\nu`: the i particles are split multinomially over N
  parts with probabilities drawn from Dirichlet(q, ..., q) (power-law product kernel, Eq. 5a)
  or Dirichlet(q, 1, ..., 1) (power-law sum kernel, Eq. 5b); empty parts vanish, parts of one
  particle are free particles, and a split that leaves all i particles in one part changes
  nothing. Each part's count is beta-binomial, so with :math:`p_j(i)` the expected number of
  parts holding j particles (:meth:`~granmix.kernels.FragmentationKernel.part_count_pmf`)

  .. math::

     \Bigl(\frac{dC_j}{d\theta}\Bigr)_{br} = -\beta j^\nu C_j
       + \beta\sum_{i \ge j} i^\nu p_j(i)\,C_i,
     \qquad
     \Bigl(\frac{dS}{d\theta}\Bigr)_{br} = \beta \sum_i i^\nu p_1(i)\,C_i ;

* **mass balance** :math:`S + \sum_{i\ge2} i\,C_i = C^{(1)}_0` (Eq. 26). S is integrated from
  its own rate equation (the discrete Eq. 10) and the balance is checked, not imposed.

Initially all :math:`C^{(0)}_0` clusters hold :math:`C^{(1)}_0/C^{(0)}_0` particles (Eq. 13),
which must be an integer. Each process can be switched off with the model's switches.
For large clusters the model approaches the continuous Eqs. 3-4: :math:`\sum_j p_j(i) = N`
counts empty parts and free particles too, so breakage adds fewer than N − 1 clusters for
small parents, and a cluster of 2 particles that loses one is gone, whereas the continuous
model conserves its cluster number under detachment.

Numerics
--------
``mode="full"`` solves one equation per integer size 2..``max_size``: the reference. The
default ``mode="sectional"`` keeps the integer classes up to ``exact_max`` and uses geometric
sections above it (``sections_per_doubling`` pivots per factor of two, integer pivots, the
initial size a pivot), so that clusters of 10^6 particles take a few hundred classes:

* every event's products are placed on the pivots with the fixed-pivot rule (Kumar &
  Ramkrishna 1996): a product of size v between pivots :math:`x_l \le v \le x_{l+1}` goes to
  both with weights that conserve number and mass. This covers fragments and aggregates;
  aggregates larger than the top pivot are not formed (the pair's rate is zero), so number
  and mass are conserved exactly, and the mass near the top is reported. Pairs whose rate
  is so small that all of them together could move less than 1e-3 of the absolute
  tolerance over the run are skipped whole (both clusters and the aggregate), which keeps
  number and mass exact and saves most of the pair loop in the empty tail;
* the ±1 shifts of detachment and attachment are taken together: per unit θ a cluster at
  pivot x drifts by :math:`m = (S-1)x^\lambda` and spreads by :math:`V = (1+S)x^\lambda`
  (mean and variance of its shifts). It moves to the neighbouring pivots, a distance
  :math:`\Delta_\pm` away, at rates that match m exactly (so number and mass are exact)
  and V where the rates can stay non-negative (:meth:`DiscreteSystem.drift_weights`); on
  the exact classes (:math:`\Delta_\pm = 1`) these are the events themselves. In wide
  sections early on (S small) matching V would need a negative rate: the move is then
  upwind, with a limited anti-diffusive transfer that cannot make a concentration negative
  (:meth:`DiscreteSystem._antidiffusion`). Treating attachment and detachment as two
  separate upwind moves would make each cluster random-walk by a section width per event
  once S ≈ 1, when the two nearly cancel; that spread the sizes over decades and made
  :math:`C^{(1)}` depend on the top of the grid by a factor of five.

The stiff system (rates up to :math:`\beta\,i_{max}^\nu` and :math:`i_{max}^\lambda`) is
integrated by scipy's BDF with the exact dense Jacobian. Tiny negative values of the
integration error (below the absolute tolerance) are set to zero in the output; a larger
negative value is an error, never returned.

Notes
-----
The paper writes only the continuous balance (Eqs. 3, 4, 9); this integer form is the one
its text implies (particles of mass :math:`x_m`, the monomer balance of Eq. 4 kept apart
from the clusters). Two choices follow the continuous equations where the discrete picture
leaves room: free particles only attach to clusters (Eq. 3 has no term pairing two
monomers, Eq. 4 none consuming two), and Eq. 9's aggregation term, written for the
continuous density, is taken with i, j >= 2 only.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.integrate import solve_ivp
from threadpoolctl import threadpool_limits

from ..errors import GranmixError, ParameterError
from ..model import MixingModel, check_int, check_real
from ..result import SUCCESS, MixingResult
from .base import Solver

MODES = ("sectional", "full")
#: Default number of classes of the sectional mode that resolve every integer size.
DEFAULT_EXACT_MAX = 32
#: Default number of section pivots per factor of two in size.
DEFAULT_SECTIONS_PER_DOUBLING = 16
#: Default largest size, as a multiple of the initial cluster size.
DEFAULT_MAX_SIZE_FACTOR = 64
#: Automatic largest size of the sectional mode: this multiple of the initial size, extended
#: by the same factor (at most AUTO_EXTENSIONS times) while the grid's top octave holds more
#: than TAIL_WARNING of the mass.
AUTO_MAX_SIZE_FACTOR = 8
AUTO_EXTENSIONS = 2
#: Default largest size of the full mode, as a multiple of the initial size.
FULL_MAX_SIZE_FACTOR = 4
#: Share of C1_0 in the grid's top octave above which the result carries a warning.
TAIL_WARNING = 1e-6


def initial_cluster_size(model: MixingModel) -> int:
    r"""The initial cluster size :math:`C^{(1)}_0/C^{(0)}_0` (Eq. 13), an integer >= 2.

    Raises
    ------
    ParameterError
        When the ratio is not an integer (to 1e-9 relative) or is below 2.
    """
    n0 = model.c10 / model.c00
    r = round(n0)
    if not math.isfinite(n0) or abs(n0 - r) > 1e-9 * max(1.0, n0):
        raise ParameterError(
            f"the discrete model needs whole initial clusters: C1_0/C0_0 = {n0:.12g} "
            "is not an integer")
    if r < 2:
        raise ParameterError(f"the initial cluster size C1_0/C0_0 = {r} must be >= 2 particles")
    return int(r)


@dataclass(frozen=True)
class SizeGrid:
    """Integer pivot sizes of the discrete solver: exact classes, then geometric sections.

    Attributes
    ----------
    pivots : ndarray of int64
        Increasing cluster sizes, starting at 2.
    n_exact : int
        Number of leading pivots that are the consecutive integers 2, 3, ...
    """

    pivots: np.ndarray
    n_exact: int

    @property
    def size(self) -> int:
        return int(self.pivots.size)

    @property
    def is_exact(self) -> bool:
        """True when every integer size up to the top is a class (no sections)."""
        return self.n_exact == self.size

    @property
    def widths(self) -> np.ndarray:
        """Number of integer sizes each pivot stands for: (x_{k+1} - x_{k-1})/2 (1 if exact)."""
        x = self.pivots.astype(float)
        lo = np.concatenate([[x[0] - 1.0], x[:-1]])
        hi = np.concatenate([x[1:], [x[-1] + 1.0]])
        return (hi - lo) / 2.0

    def index(self, size: int) -> int:
        """Position of ``size`` among the pivots (it must be one)."""
        k = int(np.searchsorted(self.pivots, size))
        if k >= self.size or self.pivots[k] != size:
            raise ParameterError(f"size {size} is not a pivot of the grid")
        return k


def _geometric_integers(lo: int, hi: int, per_doubling: int) -> np.ndarray:
    """Integers from lo to hi (both included), geometric with about ``per_doubling`` per octave."""
    if hi <= lo:
        return np.array([lo], dtype=np.int64)
    steps = max(1, math.ceil(per_doubling * math.log2(hi / lo)))
    vals = np.rint(lo * (hi / lo) ** (np.arange(steps + 1) / steps)).astype(np.int64)
    vals[0], vals[-1] = lo, hi
    return np.unique(vals)


def make_grid(initial_size: int, *, mode: str = "sectional", exact_max: int = DEFAULT_EXACT_MAX,
              sections_per_doubling: int = DEFAULT_SECTIONS_PER_DOUBLING,
              max_size: int | None = None) -> SizeGrid:
    """The pivot grid of the discrete solver.

    Parameters
    ----------
    initial_size : int
        Initial cluster size; always a pivot.
    mode : {"sectional", "full"}
        ``"full"``: every integer 2..max_size. ``"sectional"``: integers 2..exact_max, then
        geometric sections anchored at exact_max, the initial size and max_size.
    exact_max : int
        Largest size resolved exactly in sectional mode (>= 2).
    sections_per_doubling : int
        Section pivots per factor of two above exact_max (>= 1).
    max_size : int, optional
        Largest cluster size represented; default 64 x initial_size. Must be >= initial_size.
    """
    if initial_size > 2**50:  # the grid reaches 32 x the initial size, in int64
        raise ParameterError(f"discrete: initial cluster size {initial_size:.3g} particles is "
                             "beyond the integer grid (2^50); use method moments or qmom")
    if mode not in MODES:
        raise ParameterError(f"invalid mode {mode!r}: choose {' or '.join(MODES)}")
    n0 = check_int("initial cluster size", initial_size, minimum=2)
    top = DEFAULT_MAX_SIZE_FACTOR * n0 if max_size is None else check_int(
        "max_size", max_size, minimum=2)
    if top < n0:
        raise ParameterError(f"max_size ({top}) must be >= the initial cluster size ({n0})")
    if mode == "full":
        pivots = np.arange(2, top + 1, dtype=np.int64)
        return SizeGrid(pivots, pivots.size)
    m = check_int("exact_max", exact_max, minimum=2)
    s = check_int("sections_per_doubling", sections_per_doubling, minimum=1)
    m = min(m, top)
    parts = [np.arange(2, m + 1, dtype=np.int64)]
    if n0 > m:
        parts.append(_geometric_integers(m, n0, s))
    parts.append(_geometric_integers(max(m, n0), top, s))
    pivots = np.unique(np.concatenate(parts))
    n_exact = int(np.argmax(np.diff(pivots) > 1)) + 1 if np.any(np.diff(pivots) > 1) \
        else pivots.size
    return SizeGrid(pivots, n_exact)


def _log_part_pmf(i: int, a: float, b: float, tables) -> np.ndarray:
    """log BetaBinomial(j; i, a, b), j = 0..i, from the separable form C(i, j) B(j+a, i-j+b)
    /B(a, b) = i!/Γ(i+a+b) · Γ(j+a)/j! · Γ(i-j+b)/(i-j)! · Γ(a+b)/(Γ(a)Γ(b))."""
    from scipy.special import gammaln

    la, lb = tables(a), tables(b)
    j = np.arange(i + 1)
    return (gammaln(i + 1.0) - gammaln(i + a + b) + gammaln(a + b) - gammaln(a) - gammaln(b)
            + la[j] + lb[i - j])


def part_counts_numpy(i: int, family: int, N: int, q: float, tables=None) -> np.ndarray:
    """The numpy twin of :func:`granmix.solvers._discrete_numba.part_counts`."""
    from scipy.special import gammaln

    if tables is None:
        cache = {}

        def tables(shape):  # log Γ(j + shape)/j!, j = 0..i
            if shape not in cache:
                j = np.arange(i + 1, dtype=float)
                cache[shape] = gammaln(j + shape) - gammaln(j + 1.0)
            return cache[shape]

    def normalised(logp, weight):
        w = np.exp(logp - logp.max())
        return weight * w / w.sum()

    j = np.arange(i + 1, dtype=float)
    if family == 0 and math.isinf(q):
        p = 1.0 / N
        logp = (gammaln(i + 1.0) - gammaln(j + 1.0) - gammaln(i - j + 1.0)
                + j * math.log(p) + (i - j) * math.log1p(-p))
        out = normalised(logp, float(N))
    elif family == 0:
        out = normalised(_log_part_pmf(i, q, q * (N - 1), tables), float(N))
    else:
        out = (normalised(_log_part_pmf(i, q, N - 1.0, tables), 1.0)
               + normalised(_log_part_pmf(i, 1.0, q + N - 2.0, tables), N - 1.0))
    out[1:] *= i / (out[1:] @ j[1:])
    return out


def fragment_matrix_numpy(pivots: np.ndarray, family: int, N: int, q: float):
    """The numpy twin of :func:`granmix.solvers._discrete_numba.fragment_matrix`."""
    from scipy.special import gammaln

    top = int(pivots[-1])
    jj = np.arange(top + 1, dtype=float)
    cache = {}

    def tables(shape):
        if shape not in cache:
            cache[shape] = gammaln(jj + shape) - gammaln(jj + 1.0)
        return cache[shape]

    K = pivots.size
    x = pivots.astype(float)
    # fixed-pivot placement of every size 2..top
    sizes = np.arange(2, top + 1)
    lo = np.searchsorted(pivots, sizes, side="right") - 1
    hi = np.minimum(lo + 1, K - 1)
    on = pivots[lo] == sizes
    w = np.where(on, 1.0, (x[hi] - sizes) / np.where(on, 1.0, x[hi] - x[lo]))
    F = np.zeros((K, K))
    free = np.zeros(K)
    for k, i in enumerate(pivots):
        i = int(i)
        p = part_counts_numpy(i, family, N, q, tables)
        free[k] = p[1]
        pj = p[2:]
        n = pj.size
        F[:, k] = (np.bincount(lo[:n], pj * w[:n], minlength=K)
                   + np.bincount(hi[:n], pj * (1.0 - w[:n]), minlength=K))
    return F, free


@lru_cache(maxsize=16)
def _fragments_cached(pivots_bytes: bytes, family: int, N: int, q: float, compiled: bool):
    pivots = np.frombuffer(pivots_bytes, dtype=np.int64)
    if compiled:
        from ._discrete_numba import fragment_matrix

        F, free = fragment_matrix(pivots, family, N, q)
    else:
        F, free = fragment_matrix_numpy(pivots, family, N, q)
    F.setflags(write=False)
    free.setflags(write=False)
    return F, free


def fragment_operator(grid: SizeGrid, model: MixingModel, compiled: bool = False):
    """Fragments placed on the grid per break of a cluster at each pivot, and free particles.

    Returns ``(F, free)``: ``F[l, k]`` is the expected number of fragments put on pivot l
    (fixed-pivot rule) when a cluster at pivot k breaks, including the unchanged outcome on
    the diagonal; ``free[k]`` the expected number of single particles. For every k,
    :math:`\\sum_l x_l F_{lk} + free_k = x_k` (mass). Cached per grid and kernel.
    ``compiled`` uses the numba loop instead of numpy (same numbers).
    """
    kern = model.fragmentation_kernel
    family = 0 if kern.family == "product" else 1
    return _fragments_cached(np.ascontiguousarray(grid.pivots, dtype=np.int64).tobytes(),
                             family, int(kern.N), float(kern.q), bool(compiled))


class DiscreteSystem:
    """The discretised population balance of one model on one grid: right side and Jacobian.

    The state is ``y = [C_0, ..., C_{K-1}, S]`` with ``C_k`` the number concentration at
    pivot k (clusters of exactly ``pivots[k]`` particles on exact classes).
    """

    def __init__(self, model: MixingModel, grid: SizeGrid, antidiffusion: bool = True,
                 compiled: bool = False):
        self.model = model
        self.compiled = bool(compiled)
        self.antidiffusion = bool(antidiffusion) and not grid.is_exact
        self.grid = grid
        x = grid.pivots.astype(float)
        self.x = x
        K = x.size
        self.K = K
        lam, nu = model.lam, model.nu
        # --- detachment and attachment: the ±1 shifts (see drift_weights) ---------------
        self.det_on = model.detachment
        self.att_on = model.attachment
        self.G = x ** lam
        self.d_lo = np.concatenate([[1.0], np.diff(x)])   # to the pivot below (or size 1)
        self.d_hi = np.concatenate([np.diff(x), [np.inf]])  # to the pivot above
        self._hi_finite = np.concatenate([np.diff(x), [1.0]])
        # --- breakage -------------------------------------------------------------------
        self.brk_on = model.breakage and model.beta > 0
        if self.brk_on:
            F, free = fragment_operator(grid, model, compiled=self.compiled)
            rate = model.beta * x ** nu
            self.brk = (F - np.eye(K)) * rate[None, :]
            self.brk_free = free * rate
        else:
            self.brk = None
            self.brk_free = np.zeros(K)
        # --- aggregation: constant kernel 2α per unordered pair -------------------------
        self.alpha = model.alpha_eff
        #: aggregation pair rates below this are skipped (set by the solver from its atol)
        self.rate_floor = 0.0
        self.agg_on = self.alpha > 0
        self.fft_agg = grid.is_exact  # direct convolution (np.convolve) on consecutive sizes
        if self.agg_on and not self.fft_agg:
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
        a = 1.0 if self.att_on else 0.0
        d = 1.0 if self.det_on else 0.0
        G, lo = self.G, self.d_lo
        top = np.isinf(self.d_hi)
        hi = np.where(top, 1.0, self.d_hi)  # placeholder at the top, where w+ = 0
        m, V = (a * S - d) * G, (a * S + d) * G
        dm = dV = a * G
        up = np.where(top, 0.0, (V + m * lo) / (hi * (hi + lo)))
        dup = np.where(top, 0.0, (dV + dm * lo) / (hi * (hi + lo)))
        down = np.where(top, -m / lo, (V - m * hi) / (lo * (hi + lo)))
        ddown = np.where(top, -dm / lo, (dV - dm * hi) / (lo * (hi + lo)))
        # where matching V needs a negative weight, move upwind and keep the missing
        # (negative) weight as the coefficient of a limited anti-diffusive transfer
        clip = up < 0
        anti_dn = np.where(clip, -up, 0.0)
        up, dup = np.where(clip, 0.0, up), np.where(clip, 0.0, dup)
        down, ddown = np.where(clip, -m / lo, down), np.where(clip, -dm / lo, ddown)
        clip = down < 0
        anti_up = np.where(clip & ~top, -down, 0.0)
        up = np.where(clip, np.where(top, 0.0, m / hi), up)
        dup = np.where(clip, np.where(top, 0.0, dm / hi), dup)
        down, ddown = np.where(clip, 0.0, down), np.where(clip, 0.0, ddown)
        if not self.antidiffusion:
            anti_dn = anti_up = np.zeros_like(up)
        # the largest limiter weights that keep every concentration non-negative
        with np.errstate(divide="ignore", invalid="ignore"):
            lim_dn = np.where(anti_dn > 0, -m / (hi * anti_dn), 1.0)
            lim_up = np.where(anti_up > 0, m / (lo * anti_up), 1.0)
        return up, down, dup, ddown, (anti_dn, anti_up, lim_dn, lim_up)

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
        hi = np.where(np.isinf(self.d_hi), 0.0, self.d_hi)
        free = down * self.d_lo - up * hi
        free[0] += down[0]  # the remnant single particle of a dissolved pair
        return free

    # --- aggregation ------------------------------------------------------------------------
    def _build_pairs(self):
        x = self.x
        K = self.K
        kk, ll = np.triu_indices(K)
        v = x[kk] + x[ll]
        ok = v <= x[-1]
        kk, ll, v = kk[ok], ll[ok], v[ok]
        t = np.searchsorted(x, v, side="right") - 1
        exact = x[t] == v
        t1 = np.minimum(t + 1, K - 1)
        w = np.where(exact, 1.0, (x[t1] - v) / np.where(exact, 1.0, x[t1] - x[t]))
        coef = np.where(kk == ll, self.alpha, 2.0 * self.alpha)
        self.pk, self.pl, self.pt, self.pt1 = kk, ll, t, t1
        self.pw, self.pcoef = w, coef
        self.row_start = np.searchsorted(kk, np.arange(K + 1)).astype(np.int64)
        # the same as a sparse map from the products C_k C_l (k <= l) to dC/dθ
        from scipy import sparse

        col = kk * K + ll
        self._agg_matrix = sparse.csr_matrix(
            (np.concatenate([coef * w, coef * (1.0 - w), -coef, -coef]),
             (np.concatenate([t, t1, kk, ll]), np.tile(col, 4))), shape=(K, K * K))
        self.pself = kk == ll
        # pairs whose product would pass the top pivot: not formed (reported)
        kx, lx = np.triu_indices(K)
        self.excluded = np.zeros((K, K), dtype=bool)
        bad = ~((x[kx] + x[lx]) <= x[-1])
        self.excluded[kx[bad], lx[bad]] = True
        self.excluded[lx[bad], kx[bad]] = True

    def _allowed_sum(self, C):
        """For each k, the sum of C_j over the partners j whose aggregate fits the grid."""
        if self.fft_agg:
            # sizes x_k = k + 2: partner j allowed when x_k + x_j <= x_top
            top = int(self.x[-1])
            csum = np.concatenate([[0.0], np.cumsum(C)])
            limit = np.clip(top - self.grid.pivots - 1, 0, self.K)  # number of allowed j
            return csum[limit]
        return C.sum() - self.excluded @ C

    def aggregation_rate(self, C):
        """Aggregation part of dC/dθ (number- and mass-conserving fixed-pivot convolution)."""
        K = self.K
        if self.fft_agg:
            conv = np.convolve(C, C)  # index m <-> size m + 4
            gain = np.zeros(K)
            # size v = k + 2 gets conv[v - 4] = conv[k - 2]
            gain[2:] = self.alpha * conv[:K - 2]
            return gain - 2.0 * self.alpha * C * self._allowed_sum(C)
        if not self.compiled:
            return self._agg_matrix @ np.outer(C, C).ravel()
        from ._discrete_numba import aggregation_rate

        out = np.zeros(K)
        aggregation_rate(np.ascontiguousarray(C), self.pk, self.pl, self.pt, self.pt1,
                         self.pw, self.pcoef, self.row_start, self.rate_floor, out)
        return out

    def aggregation_jacobian(self, C):
        K = self.K
        if self.fft_agg:
            idx = np.arange(K)
            diff = idx[:, None] - idx[None, :] - 2  # index of partner size (v - x_i) - 2
            J = np.where(diff >= 0, 2.0 * self.alpha * C[np.clip(diff, 0, K - 1)], 0.0)
            top = int(self.x[-1])
            allowed = (self.x[:, None] + self.x[None, :]) <= top
            J -= 2.0 * self.alpha * C[:, None] * allowed
            J[idx, idx] -= 2.0 * self.alpha * self._allowed_sum(C)
            return J
        a = self.pcoef * C[self.pl]  # d r / d C_k (for k != l)
        b = self.pcoef * C[self.pk]  # d r / d C_l
        a = np.where(self.pself, 2.0 * self.pcoef * C[self.pk], a)
        rows, cols, vals = [], [], []
        for row, sign in ((self.pt, self.pw), (self.pt1, 1.0 - self.pw),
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
        C, S = y[:-1], y[-1]
        dC = np.zeros(self.K)
        up, down, _, _, anti = self.drift_weights(S)
        dC -= (up + down) * C
        dC[1:] += (up * C)[:-1]
        dC[:-1] += (down * C)[1:]
        dS = self._drift_free(up, down) @ C
        if self.antidiffusion:
            dC += self._antidiffusion(C, anti)
        return np.concatenate([dC, [dS]])

    def rhs(self, t, y):
        C, S = y[:-1], y[-1]
        dC = np.zeros(self.K)
        dS = 0.0
        if (self.det_on or self.att_on) and self.compiled:
            from ._discrete_numba import drift_rate

            dS += drift_rate(np.ascontiguousarray(C), float(S), self.G, self.d_lo,
                             self._hi_finite, float(self.att_on), float(self.det_on),
                             self.antidiffusion, dC)
        elif self.det_on or self.att_on:
            drift = self.rhs_numpy(t, y)
            dC += drift[:-1]
            dS += drift[-1]
        if self.brk_on:
            dC += self.brk @ C
            dS += self.brk_free @ C
        if self.agg_on:
            dC += self.aggregation_rate(C)
        return np.concatenate([dC, [dS]])

    def jac(self, t, y):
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
        if self.agg_on:
            J[:K, :K] += self.aggregation_jacobian(C)
        return J

    def top_octave_mass(self, C) -> float:
        """Cluster mass in the top octave of the grid (sizes above max_size/2), over C1_0.

        Aggregates that would pass the top are not formed and attachment is blocked there,
        so this share should stay small: raise ``max_size`` when it does not.
        """
        top = self.x > self.x[-1] / 2.0
        return (C[..., top] @ self.x[top]) / self.model.c10


class DiscreteSolver(Solver):
    """Integer-size population balance, fully discrete or with geometric sections.

    Options
    -------
    mode : {"sectional", "full"}
        ``"full"``: one class per integer size 2..max_size (the reference). ``"sectional"``
        (default): exact classes up to ``exact_max``, geometric sections above.
    exact_max : int
        Largest size resolved exactly in sectional mode (default 32).
    sections_per_doubling : int
        Section pivots per factor of two in size (default 16).
    max_size : int
        Largest cluster size on the grid. Default (None): in sectional mode 8 x the initial
        size, extended 8-fold (at most twice, so up to 512 x) while the top octave of the
        grid holds more than 1e-6 of the mass; in full mode 4 x the initial size (choose it:
        every size up to it is a class).
    rtol, atol : float
        Tolerances of the BDF integration (defaults 1e-7 and 1e-12); atol is relative to
        C0_0 (for C) and C1_0 (for S).
    integrator : str
        A stiff method of :func:`scipy.integrate.solve_ivp` that uses the Jacobian
        ("BDF", "Radau" or "LSODA").
    progress : bool
        Show a tqdm bar on stderr (progress in log θ; hidden when stderr is not a terminal).
    compiled : bool
        Use the numba loops (fragment operator, drift, aggregation pairs) instead of numpy
        (default). Same numbers (tested); about 2x faster, but numba's runtime takes about
        100 MB more memory (BENCHMARKS.md).

    The result carries ``distribution`` (xarray, dims theta × size: C_i at each pivot, with
    its ``width`` in integer sizes), ``extra["S_free"]`` (the integrated free particles,
    equal to ``result.S`` to rounding) and the counters ``classes``, ``mass_defect``
    (max |S + C1 - C1_0|), ``top_octave_mass`` and ``max_size_extensions``.
    """

    name = "discrete"
    options = {"mode": "sectional", "exact_max": DEFAULT_EXACT_MAX,
               "sections_per_doubling": DEFAULT_SECTIONS_PER_DOUBLING, "max_size": None,
               "rtol": 1e-7, "atol": 1e-12, "integrator": "BDF", "progress": False,
               "compiled": False}

    def supports(self, model: MixingModel) -> str | None:
        try:
            initial_cluster_size(model)
        except ParameterError as exc:
            return str(exc)
        return None

    def _integrate(self, model, theta, grid, n0, rtol, atol, integrator, progress, compiled):
        """Integrate on one grid: (system, C rows, integrated S, work counters)."""
        system = DiscreteSystem(model, grid, compiled=compiled)
        if system.agg_on and not system.fft_agg and theta[-1] > 0:
            # all skipped pairs together move less than 1e-3 atol over the whole run
            system.rate_floor = 1e-3 * atol * model.c00 / (system.pk.size * float(theta[-1]))
        y0 = system.initial_state(n0)
        atol_vec = np.full(grid.size + 1, atol * model.c00)
        atol_vec[-1] = atol * model.c10
        t_end = float(theta[-1])
        work = {"nfev": 0, "njev": 0, "nlu": 0}
        if t_end > 0:
            # dense LU and mat-vecs of a few hundred: one BLAS thread is faster than many
            # (a trial step that BDF rejects can overflow inside scipy; the accepted solution
            # is checked below and by MixingResult, which refuses any NaN or inf)
            with threadpool_limits(limits=1, user_api="blas"), \
                    _progress(progress, t_end) as bar, \
                    np.errstate(over="ignore", invalid="ignore"):
                rhs = system.rhs if bar is None else bar.wrap(system.rhs)
                sol = solve_ivp(rhs, (0.0, t_end), y0, method=integrator,
                                jac=system.jac, rtol=rtol, atol=atol_vec, t_eval=theta)
            if sol.status != 0:
                raise GranmixError(f"discrete integration failed: {sol.message}")
            Y = sol.y
            if not np.all(np.isfinite(Y)):
                raise GranmixError("discrete integration produced non-finite values; "
                                   "tighten rtol/atol")
            work = {"nfev": int(sol.nfev), "njev": int(sol.njev), "nlu": int(sol.nlu)}
        else:
            Y = np.repeat(y0[:, None], theta.size, axis=1)
        C = Y[:-1].T.copy()
        S_int = Y[-1].copy()
        neg = C < 0
        if np.any(neg):
            worst = float(-C.min())
            if worst > 1e3 * atol * model.c00:
                raise GranmixError(f"discrete integration went negative ({-worst:.3g}); "
                                   "tighten rtol/atol")
            C[neg] = 0.0
        return system, C, S_int, work

    def _solve(self, model, theta, mode, exact_max, sections_per_doubling, max_size, rtol,
               atol, integrator, progress, compiled):
        rtol = check_real("rtol", rtol, minimum=0.0, strict=True)
        atol = check_real("atol", atol, minimum=0.0, strict=True)
        if not (rtol < 1e-2 and atol < 1e-2):
            raise ParameterError(f"rtol and atol must lie in (0, 0.01), got {rtol}, {atol}")
        if integrator not in ("BDF", "Radau", "LSODA"):
            raise ParameterError(f"integrator must be BDF, Radau or LSODA, got {integrator!r}")
        n0 = initial_cluster_size(model)
        auto = max_size is None
        top = (AUTO_MAX_SIZE_FACTOR if mode == "sectional" else FULL_MAX_SIZE_FACTOR) * n0 \
            if auto else max_size
        extensions = 0
        while True:
            grid = make_grid(n0, mode=mode, exact_max=exact_max,
                             sections_per_doubling=sections_per_doubling, max_size=top)
            system, C, S_int, work = self._integrate(model, theta, grid, n0, rtol, atol,
                                                     integrator, progress, compiled)
            tail = float(np.max(system.top_octave_mass(C))) if grid.size > 1 else 0.0
            if not (auto and mode == "sectional" and tail > TAIL_WARNING
                    and extensions < AUTO_EXTENSIONS):
                break
            top *= AUTO_MAX_SIZE_FACTOR
            extensions += 1
        x = system.x
        C0 = C.sum(axis=1)
        C1 = C @ x
        C2 = C @ (x * x)
        defect = float(np.max(np.abs(S_int + C1 - model.c10)))
        settings = {"mode": mode, "exact_max": int(min(exact_max, grid.pivots[-1])),
                    "sections_per_doubling": int(sections_per_doubling),
                    "max_size": int(grid.pivots[-1]), "rtol": rtol, "atol": atol,
                    "integrator": integrator}
        counters = {"classes": grid.size, "exact_classes": grid.n_exact, **work,
                    "mass_defect": defect, "top_octave_mass": tail,
                    "max_size_extensions": extensions}
        message = (f"{mode}: {grid.size} classes ({grid.n_exact} exact) up to size "
                   f"{int(grid.pivots[-1])}; {integrator} rtol={rtol:g}")
        if extensions:
            message += f" (top extended {extensions} time(s): mass had reached it)"
        if tail > TAIL_WARNING:
            message += (f"; warning: up to {tail:.2g} of the mass sat in the top octave of "
                        "the grid (sizes above max_size/2): raise max_size")
        return MixingResult(theta=theta, C0=C0, C1=C1, C2=C2, model=model, method=self.name,
                            status=SUCCESS, message=message, settings=settings,
                            counters=counters, distribution=_distribution(theta, grid, C),
                            extra={"S_free": S_int})


class _LogThetaBar:
    """A tqdm bar advanced by the integrator's θ, on a log scale from 1e-3 to θ_end."""

    def __init__(self, t_end):
        from tqdm import tqdm

        self.lo = math.log(min(1e-3, t_end))
        self.span = (math.log(t_end) - self.lo) or 1.0  # t_end <= 1e-3: one log step
        self.bar = tqdm(total=1000, desc="discrete", unit="‰", disable=None, leave=False)
        self.done = 0

    def wrap(self, rhs):
        def wrapped(t, y):
            if t > 0:
                pos = int(1000 * min(max((math.log(t) - self.lo) / self.span, 0.0), 1.0))
                if pos > self.done:
                    self.bar.update(pos - self.done)
                    self.done = pos
            return rhs(t, y)

        return wrapped


@contextmanager
def _progress(enabled, t_end):
    if not enabled:
        yield None
        return
    bar = _LogThetaBar(t_end)
    try:
        yield bar
    finally:
        bar.bar.close()


def _distribution(theta, grid: SizeGrid, C):
    """The size distribution as an xarray DataArray (dims theta, size)."""
    import xarray as xr

    return xr.DataArray(
        C, dims=("theta", "size"),
        coords={"theta": theta, "size": grid.pivots.astype(np.int32),
                "width": ("size", grid.widths)},
        name="C", attrs={
            "long_name": "scaled number concentration of clusters of each size",
            "description": "C_i = c_i/m_f: clusters of exactly `size` particles on exact "
                           "classes; on sections, the clusters represented by the pivot "
                           "(about `width` integer sizes). Free particles are S.",
            "exact_classes": int(grid.n_exact)})
