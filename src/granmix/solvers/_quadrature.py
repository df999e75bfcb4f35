"""Former home of :mod:`granmix.numerics.quadrature` (Gauss quadrature from moments).

Kept so that code importing ``granmix.solvers._quadrature`` still works.
"""

from ..numerics.quadrature import (  # noqa: F401
    LOG_LIMIT,
    NEGATIVE_B,
    NEGATIVE_NODE,
    NOT_FINITE,
    REALIZABLE,
    ZERO_SIZE,
    gauss_from_moments,
    gauss_quadrature,
    golub_welsch,
    moment_noise,
    qmom_inversion,
    qmom_rates,
    wheeler,
)
