"""The size grid of the discrete solver: exact integer classes, then geometric sections."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ... import rates
from ...errors import ParameterError
from ...model import MixingModel, check_int

MODES = ("sectional", "full")
#: Default number of classes of the sectional mode that resolve every integer size.
DEFAULT_EXACT_MAX = 32
#: Default number of section pivots per factor of two in size.
DEFAULT_SECTIONS_PER_DOUBLING = 16
#: Default largest size when none is given to :func:`make_grid`, times the initial size.
DEFAULT_MAX_SIZE_FACTOR = 64
#: First top of the automatic grid, times the initial size (sectional, full mode). The solver
#: raises the top during the integration while mass approaches it (GROWTH times each time).
AUTO_MAX_SIZE_FACTOR = {"sectional": 8, "full": 4}
GROWTH = {"sectional": 8, "full": 2}


def initial_cluster_size(model: MixingModel) -> int:
    r"""The initial cluster size :math:`C^{(1)}_0/C^{(0)}_0` (Eq. 13), a whole number >= 2.

    The check shared with the stochastic solver (:func:`granmix.rates.initial_cluster_size`),
    plus the discrete grid's limit of 2^53 particles (integer pivots in float64).

    Raises
    ------
    ParameterError
        When the ratio is not a whole number (to 1e-9 relative), is below 2 or above 2^53.
    """
    n0 = model.c10 / model.c00
    if math.isfinite(n0) and n0 > 2**53:
        raise ParameterError(f"discrete: the initial cluster size C1_0/C0_0 = {n0:.6g} is "
                             "too large (at most 2^53 particles)")
    return rates.initial_cluster_size(model, "discrete")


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


def _lattice(anchor: int, top: int, per_doubling: int) -> np.ndarray:
    """The integers round(anchor 2^(k/per_doubling)) below ``top``, then ``top`` itself.

    The lattice does not depend on ``top``, so a grid with a higher top holds every pivot of
    a lower one (the solver raises the top during the integration).
    """
    if top <= anchor:
        return np.array([anchor], dtype=np.int64)
    n = math.ceil(per_doubling * math.log2(top / anchor)) + 1
    vals = np.rint(anchor * 2.0 ** (np.arange(n) / per_doubling)).astype(np.int64)
    return np.unique(np.append(vals[vals < top], top))


def auto_top(initial_size: int, at_least: int, *, mode: str = "sectional",
             exact_max: int = DEFAULT_EXACT_MAX,
             sections_per_doubling: int = DEFAULT_SECTIONS_PER_DOUBLING) -> int:
    """The smallest top >= ``at_least`` on the grid's size lattice (every size in full mode).

    Above ``a = max(exact_max, initial_size)`` that is ``a 2^j``: a lattice pivot, so the
    grids with successive tops nest.
    """
    anchor = max(exact_max, initial_size)
    if mode == "full" or at_least <= anchor:
        return int(at_least)
    j = math.ceil(math.log2(at_least / anchor) - 1e-12)
    return int(anchor * 2 ** j)


@functools.lru_cache(maxsize=128)
def make_grid(initial_size: int, *, mode: str = "sectional", exact_max: int = DEFAULT_EXACT_MAX,
              sections_per_doubling: int = DEFAULT_SECTIONS_PER_DOUBLING,
              max_size: int | None = None) -> SizeGrid:
    """The pivot grid of the discrete solver (kept for the same arguments: its pivots are
    read-only).

    Parameters
    ----------
    initial_size : int
        Initial cluster size; always a pivot.
    mode : {"sectional", "full"}
        ``"full"``: every integer 2..max_size. ``"sectional"``: integers 2..exact_max, then
        geometric sections up to the initial size, then the lattice round(a 2^(k/s)) from
        a = max(exact_max, initial size) (s = sections_per_doubling), ending at max_size.
    exact_max : int
        Largest size resolved exactly in sectional mode (>= 2).
    sections_per_doubling : int
        Section pivots per factor of two above exact_max (>= 1).
    max_size : int, optional
        Largest cluster size represented; default 64 x initial_size. Must be >= initial_size.
    """
    if mode not in MODES:
        raise ParameterError(f"invalid mode {mode!r}: choose {' or '.join(MODES)}")
    n0 = check_int("initial cluster size", initial_size, minimum=2)
    top = DEFAULT_MAX_SIZE_FACTOR * n0 if max_size is None else check_int(
        "max_size", max_size, minimum=2)
    if top < n0:
        raise ParameterError(f"max_size ({top}) must be >= the initial cluster size ({n0})")
    if mode == "full":
        pivots = np.arange(2, top + 1, dtype=np.int64)
        pivots.flags.writeable = False
        return SizeGrid(pivots, pivots.size)
    m = check_int("exact_max", exact_max, minimum=2)
    s = check_int("sections_per_doubling", sections_per_doubling, minimum=1)
    parts = [np.arange(2, min(m, top) + 1, dtype=np.int64)]
    if n0 > m:
        parts.append(_geometric_integers(m, n0, s))
    if top > max(m, n0):
        parts.append(_lattice(max(m, n0), top, s))
    pivots = np.unique(np.concatenate(parts))
    n_exact = int(np.argmax(np.diff(pivots) > 1)) + 1 if np.any(np.diff(pivots) > 1) \
        else pivots.size
    pivots.flags.writeable = False
    return SizeGrid(pivots, n_exact)
