"""Numerics that several solvers share, apart from the methods that use them.

* :mod:`.quadrature` — Gauss quadrature from moments (Wheeler, Golub-Welsch) with a
  noise-aware node count, and the compiled QMOM right side that uses it;
* :mod:`.log_moments` — the moment variables in log space (and the integral of C0) of the
  closed forms and the moment ODEs;
* :mod:`.pivots` — the fixed-pivot rule of the discrete size grid.
"""
