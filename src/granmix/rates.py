r"""The one definition of the four processes of McCoy & Madras (2005), dimensionless.

Every discretisation of the model reads its rate laws from here: the closed forms
(:mod:`granmix.solvers.analytic`), the moment ODEs (:mod:`~granmix.solvers.moments`), the
quadrature method of moments (:mod:`~granmix.solvers.qmom`), the discrete size distribution
(:mod:`~granmix.solvers.discrete`) and the stochastic simulation (:mod:`~granmix.solvers.kmc`).

With sizes in particles (:math:`i = x/x_m`) and θ of Eq. 22, a cluster of size i

* **detaches** a particle at rate :math:`i^\lambda`
  (:math:`k_d = \kappa_d x^\lambda`, Eq. 8, over :math:`\kappa_d x_m^\lambda`);
* **takes up** a free particle at rate :math:`S\,i^\lambda`
  (:math:`k_g m^{(0)} = \kappa_g x^\lambda m^{(0)}`, Eq. 8; S is the free-particle
  concentration of Eq. 26);
* **aggregates** with any other cluster at rate :math:`2\alpha` per unordered pair (the
  constant kernel of Eq. 9, so that aggregation alone gives
  :math:`dC^{(0)}/d\theta = -\alpha (C^{(0)})^2`, Eq. 23);
* **breaks** at rate :math:`\beta\,i^\nu` (:math:`k_b = \kappa_b x^\nu`, Eq. 8) into N parts
  whose mass fractions are Dirichlet-distributed (Eqs. 5a, 5b; :mod:`granmix.kernels`).
  Each part's share is Beta(a, b): :func:`part_marginals` gives the (weight, a, b) of the
  part families, from which the continuous kernel :math:`\Omega` and its moments g(n) (Eq. 12)
  and the integer part counts (beta-binomial) both follow. A break adds
  :math:`(N-1)` clusters on average in the continuous model, hence the coefficient
  :math:`(N-1)\beta` of Eq. 23 (:func:`breakage_cluster_gain`).

The record
----------
:class:`Rates` holds these parameters as a :class:`typing.NamedTuple` of floats, with every
switched-off process already at zero. It is immutable and numba-ready: a compiled kernel
takes it as one argument (numba types it as a homogeneous tuple of float64), and the rate
functions below are plain arithmetic that numba compiles as they are (after
:func:`enable_numba`, njit code calls them directly), while in Python they accept scalars or
numpy arrays.
Build it with :func:`rates_of` or :meth:`granmix.model.MixingModel.rates`.

This module imports nothing of granmix but its errors, so that every layer may use it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .errors import ParameterError

#: Kernel family codes of :attr:`Rates.family` (float, so that the record is all floats).
PRODUCT = 0.0  #: power-law product kernel, Eq. 5a: Dirichlet(q, ..., q)
SUM = 1.0      #: power-law sum kernel, Eq. 5b: Dirichlet(q, 1, ..., 1)
EQUAL = 2.0    #: N equal fragments, the q → ∞ limit of Eq. 5a


class Rates(NamedTuple):
    r"""The dimensionless rate parameters of one model, switches applied (numba-ready).

    Attributes
    ----------
    lam : float
        :math:`\lambda`, mass exponent of detachment and attachment (Eq. 8).
    nu : float
        :math:`\nu`, mass exponent of breakage (Eq. 8).
    detachment : float
        1.0 when detachment is on, else 0.0 (the factor of :math:`i^\lambda`).
    attachment : float
        1.0 when attachment is on, else 0.0 (the factor of :math:`S\,i^\lambda`).
    alpha : float
        :math:`\alpha` (Eq. 22), 0 when aggregation is off.
    beta : float
        :math:`\beta` (Eq. 22), 0 when breakage is off.
    daughters : float
        N, parts per breakage (a whole number stored as float).
    family : float
        :data:`PRODUCT`, :data:`SUM` or :data:`EQUAL`.
    q : float
        Kernel shape q (``inf`` for :data:`EQUAL`).
    c00, c10 : float
        :math:`C^{(0)}_0` and :math:`C^{(1)}_0` (Eqs. 13, 25): :math:`S = C^{(1)}_0 - C^{(1)}`.
    """

    lam: float
    nu: float
    detachment: float
    attachment: float
    alpha: float
    beta: float
    daughters: float
    family: float
    q: float
    c00: float
    c10: float


def rates_of(model) -> Rates:
    """The :class:`Rates` record of a :class:`~granmix.model.MixingModel`."""
    kern = model.fragmentation_kernel
    if kern.family == "sum":
        family = SUM
    elif math.isinf(kern.q):
        family = EQUAL
    else:
        family = PRODUCT
    return Rates(lam=float(model.lam), nu=float(model.nu),
                 detachment=1.0 if model.detachment else 0.0,
                 attachment=1.0 if model.attachment else 0.0,
                 alpha=float(model.alpha) if model.aggregation else 0.0,
                 beta=float(model.beta) if model.breakage else 0.0,
                 daughters=float(kern.N), family=family, q=float(kern.q),
                 c00=float(model.c00), c10=float(model.c10))


# --- the four processes (Eqs. 3, 4, 8, 9 in the dimensionless form of Eq. 22) -------------
def detachment_rate(r: Rates, i):
    r"""Rate :math:`i^\lambda` at which a cluster of i particles loses one (Eq. 8)."""
    return r.detachment * i ** r.lam


def attachment_rate(r: Rates, i, S):
    r"""Rate :math:`S\,i^\lambda` at which a cluster of i takes up a free particle (Eq. 8).

    ``S`` is the free-particle concentration :math:`C^{(1)}_0 - C^{(1)}` (Eq. 26).
    """
    return r.attachment * S * i ** r.lam


def aggregation_rate(r: Rates):
    r"""Rate :math:`2\alpha` of aggregation per unordered pair of clusters (Eq. 9).

    Summed over the :math:`\tfrac12 (C^{(0)})^2` pairs it removes
    :math:`\alpha (C^{(0)})^2` clusters per unit θ (Eq. 23). In a finite system of size Ω
    the rate per pair is :math:`2\alpha/\Omega`.
    """
    return 2.0 * r.alpha


def breakage_rate(r: Rates, i):
    r"""Rate :math:`\beta\,i^\nu` at which a cluster of i particles breaks (Eq. 8)."""
    return r.beta * i ** r.nu


def breakage_cluster_gain(r: Rates) -> float:
    r""":math:`(N-1)\beta`: clusters gained per unit :math:`C^{(\nu)}` by breakage (Eq. 23).

    The only combination of N and β in the equations of :math:`C^{(0)}` and :math:`C^{(1)}`
    (Eqs. 23, 24); 0 when breakage is off.
    """
    return (r.daughters - 1.0) * r.beta


def final_intensity(r: Rates) -> float:
    r""":math:`C^{(1)}` as θ → ∞, from Eq. 24 with the mass balance :math:`S = C^{(1)}_0 -
    C^{(1)}` (Eq. 26): :math:`dC^{(1)}/d\theta = (a_t S - d_t)\,C^{(\lambda)}`.

    * detachment off: nothing leaves the clusters, :math:`C^{(1)}_0`;
    * attachment off: every detached particle stays free, so all the mass disperses: 0;
    * both on: the free particles saturate at S = 1, leaving
      :math:`\max(C^{(1)}_0 - 1, 0)` in clusters (Eqs. 20, 21).
    """
    if not r.detachment:
        return r.c10
    if not r.attachment:
        return 0.0
    return max(r.c10 - 1.0, 0.0)


def dispersal_integral(r: Rates) -> float | None:
    r"""For λ = 0, the value of :math:`I = \int_0^\theta C^{(0)}` at which :math:`C^{(1)}`
    reaches 0 in finite θ, or None where the mass never runs out (Eq. 24).

    :math:`C^{(1)}_0` without attachment (:math:`C^{(1)} = C^{(1)}_0 - I`),
    :math:`-\ln(1 - C^{(1)}_0)` with it (:math:`C^{(1)} = C^{(1)}_0 - 1 + e^{-I}`) for
    :math:`C^{(1)}_0 < 1`; None for :math:`C^{(1)}_0 \ge 1` or without detachment.
    """
    if not r.detachment:
        return None
    if not r.attachment:
        return r.c10
    return -math.log1p(-r.c10) if r.c10 < 1.0 else None


def fastest_initial_rate(r: Rates) -> float:
    r"""The fastest relative rate of change of the initial state (Eq. 13), per unit θ.

    With :math:`n_0 = C^{(1)}_0/C^{(0)}_0` particles per cluster: detachment changes the
    cluster mass at the relative rate :math:`n_0^{\lambda-1}`, breakage the cluster number
    at :math:`(N-1)\beta\,n_0^\nu` and aggregation at :math:`\alpha C^{(0)}_0` (Eqs. 23,
    24). Its inverse is the time scale on which the mixing measures start to move.
    """
    n0 = r.c10 / r.c00
    return max(r.detachment * n0 ** (r.lam - 1.0), breakage_cluster_gain(r) * n0 ** r.nu,
               r.alpha * r.c00)


# --- the kernel's part distribution (Eqs. 5a, 5b) -----------------------------------------
def part_marginals(r: Rates):
    r"""The Beta marginals of the parts of one break: ``(w1, a1, b1, w2, a2, b2)``.

    Of the N parts, ``w1`` have a mass fraction distributed as Beta(a1, b1) and ``w2`` as
    Beta(a2, b2) (``w2 = 0`` for the product kernel):

    * product (Eq. 5a, Dirichlet(q, ..., q)): N parts Beta(q, q(N-1));
    * sum (Eq. 5b, Dirichlet(q, 1, ..., 1)): one part Beta(q, N-1), N-1 parts
      Beta(1, q+N-2);
    * equal fragments: N parts of fraction exactly 1/N, returned as ``a1 = inf``,
      ``b1 = inf`` (for integer sizes each part's count is then Binomial(i, 1/N)).

    Then :math:`\Omega(x, x') = \sum w\,\mathrm{Beta}(x/x'; a, b)/x'`,
    :math:`g(n) = \sum w\,B(a+n, b)/B(a, b)` (Eq. 12), and the expected number of parts
    holding j of the i particles of an integer cluster is
    :math:`\sum w\,\mathrm{BetaBinomial}(j; i, a, b)`.
    """
    N = r.daughters
    if r.family == EQUAL:
        return N, math.inf, math.inf, 0.0, 1.0, 1.0
    if r.family == SUM:
        return 1.0, r.q, N - 1.0, N - 1.0, 1.0, r.q + N - 2.0
    return N, r.q, r.q * (N - 1.0), 0.0, 1.0, 1.0


def dirichlet_shape(r: Rates):
    """Dirichlet concentrations ``(first part, each other part)`` of a break's mass fractions.

    Product: (q, q); sum: (q, 1); equal fragments: (inf, inf).
    """
    if r.family == EQUAL:
        return math.inf, math.inf
    if r.family == SUM:
        return r.q, 1.0
    return r.q, r.q


# --- numba -----------------------------------------------------------------------------------
def as_array(r: Rates):
    """The record as a float64 array in field order (cheap to pass into compiled code).

    Passing a :class:`Rates` from Python into a compiled function costs about 5 µs per call
    (numba unboxes the named tuple field by field); an array costs about 1 µs. A right-hand
    side called thousands of times per solve takes the array and rebuilds the record inside
    with :func:`from_array`.
    """
    import numpy as np

    return np.array(r, dtype=np.float64)


def from_array(a) -> Rates:
    """The :class:`Rates` record of :func:`as_array`'s array (also inside numba code)."""
    return Rates(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10])


_NUMBA_READY = False


def enable_numba() -> None:
    """Make the rate functions of this module callable from numba-compiled code.

    Registers each with :func:`numba.extending.register_jitable` (once; numba is imported
    only here, so that ``import granmix`` stays light). A compiled kernel's module calls it
    at import and then calls ``rates.detachment_rate(r, i)`` and the others from ``njit``
    code, with ``r`` a :class:`Rates`.
    """
    global _NUMBA_READY
    if _NUMBA_READY:
        return
    from numba.extending import register_jitable

    for fn in (detachment_rate, attachment_rate, aggregation_rate, breakage_rate,
               breakage_cluster_gain, part_marginals, dirichlet_shape, from_array):
        register_jitable(fn)
    _NUMBA_READY = True


# --- whole clusters -------------------------------------------------------------------------
def initial_cluster_size(model, method: str) -> int:
    r"""The initial cluster size :math:`C^{(1)}_0/C^{(0)}_0` (Eq. 13) as a whole number >= 2.

    The discrete size distribution and the stochastic simulation hold whole particles, and a
    single particle is a free particle, not a cluster; ``method`` names the caller in the
    message.

    Raises
    ------
    ParameterError
        When the ratio is not a whole number (to 1e-9 relative) or is below 2.
    """
    n0 = model.c10 / model.c00
    r = round(n0) if math.isfinite(n0) else 0
    if not math.isfinite(n0) or abs(n0 - r) > 1e-9 * max(1.0, n0):
        raise ParameterError(
            f"{method}: the initial cluster size C1_0/C0_0 = {n0:.12g} is not a whole number "
            "of particles; choose C0_0 and C1_0 so that each initial cluster holds a whole "
            "number of particles")
    if r < 2:
        raise ParameterError(
            f"{method}: the initial cluster size C1_0/C0_0 = {r} must be >= 2 particles "
            "(a single particle is a free particle, not a cluster)")
    return int(r)


__all__ = ["Rates", "rates_of", "PRODUCT", "SUM", "EQUAL", "detachment_rate",
           "attachment_rate", "aggregation_rate", "breakage_rate", "breakage_cluster_gain",
           "fastest_initial_rate", "final_intensity", "dispersal_integral", "part_marginals",
           "dirichlet_shape", "initial_cluster_size", "enable_numba", "as_array", "from_array"]
