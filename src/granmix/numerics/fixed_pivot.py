r"""The fixed-pivot rule (Kumar & Ramkrishna 1996): placing a size between two pivots.

A particle (fragment or aggregate) of size v that falls between two pivots
:math:`x_l \le v \le x_{l+1}` of a size grid is shared between them, a fraction
:math:`w = (x_{l+1} - v)/(x_{l+1} - x_l)` to :math:`x_l` and :math:`1 - w` to
:math:`x_{l+1}`, so that both the number (:math:`w + (1 - w) = 1`) and the mass
(:math:`w x_l + (1 - w) x_{l+1} = v`) are conserved. A size on a pivot goes to it whole.
"""

from __future__ import annotations

import numpy as np


def fixed_pivot_split(pivots, sizes):
    """Where sizes go on the pivots: ``(lo, hi, w)``, index arrays and the weight to ``lo``.

    ``pivots`` increase; every size must lie within ``[pivots[0], pivots[-1]]``. A size on a
    pivot gets ``lo = hi`` (at the top) or ``w = 1``.
    """
    x = np.asarray(pivots, dtype=float)
    v = np.asarray(sizes, dtype=float)
    lo = np.searchsorted(x, v, side="right") - 1
    hi = np.minimum(lo + 1, x.size - 1)
    on = x[lo] == v
    w = np.where(on, 1.0, (x[hi] - v) / np.where(on, 1.0, x[hi] - x[lo]))
    return lo, hi, w
