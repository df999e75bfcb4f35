r"""The model of McCoy & Madras (2005): its dimensionless parameters, validated.

The population balance of Eqs. 3, 4 and 9, made dimensionless with Eq. 22, depends only on

* :math:`\alpha`, the aggregation rate, and :math:`\beta`, the fragmentation rate
  (both relative to particle detachment),
* :math:`N`, the number of daughters of a breakage event,
* :math:`\nu` and :math:`\lambda`, the mass exponents of breakage
  (:math:`k_b = \kappa_b x^\nu`) and of attachment/detachment
  (:math:`k_{g,d} = \kappa_{g,d} x^\lambda`, Eq. 8),
* the fragmentation kernel (Eq. 5a or 5b) and its shape :math:`q`,
* the initial state :math:`C^{(0)}_0` and :math:`C^{(1)}_0` (Eqs. 13, 25).

:class:`MixingModel` holds them. :class:`DimensionalModel` holds the physical rate
coefficients and converts them with Eq. 22 (and back with Eqs. 37-39).

Notes
-----
Eq. 22 is printed with typos (see ``shared/paper/NOTES.md``). Dividing Eqs. 17 and 18 by
:math:`\kappa_d x_m^\lambda m_f^{(0)}` gives

.. math::

   m_f^{(0)} = \kappa_d/\kappa_g,\quad
   \theta = t\,\kappa_d x_m^\lambda,\quad
   \alpha = k_a/(\kappa_g x_m^\lambda),\quad
   \beta = \kappa_b x_m^{\nu-\lambda}/\kappa_d,\quad
   C^{(n)} = c^{(n)}/(m_f^{(0)} x_m^n),

which is what this module implements.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

from .errors import ParameterError
from .kernels import KERNELS, FragmentationKernel, make_kernel

PROCESSES = ("detachment", "attachment", "aggregation", "breakage")


def check_real(name: str, value, *, minimum: float | None = None, strict: bool = False,
               allow_inf: bool = False, maximum: float | None = None) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` naming ``name``.

    Parameters
    ----------
    name : str
        The parameter's name, used in the message.
    value : object
        The value to check.
    minimum : float, optional
        Lower bound: ``value >= minimum`` (``> minimum`` with ``strict``).
    allow_inf : bool
        Accept ``+inf``.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(x):
        raise ParameterError(f"{name} must be a number, got NaN")
    if math.isinf(x) and not (allow_inf and x > 0):
        raise ParameterError(f"{name} must be finite, got {x}")
    if maximum is not None and not x <= maximum:
        raise ParameterError(f"{name} must be <= {maximum:g}, got {x:g}")
    if minimum is not None:
        if strict and not x > minimum:
            raise ParameterError(f"{name} must be > {minimum:g}, got {x:g}")
        if not strict and not x >= minimum:
            raise ParameterError(f"{name} must be >= {minimum:g}, got {x:g}")
    return x


def check_int(name: str, value, *, minimum: int) -> int:
    """Return ``value`` as an int ``>= minimum``, or raise :class:`ParameterError`."""
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be an integer, got {value!r}") from None
    if not math.isfinite(x) or x != int(x):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    if int(x) < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {int(x)}")
    return int(x)


#: Largest values the model accepts: beyond them the moments leave the float range within
#: the first step (rates, exponents) or at θ = 0 (C2_0 = C1_0 x the initial size).
MAX_RATE, MAX_EXPONENT, MAX_INITIAL_SIZE, MAX_DAUGHTERS = 1e100, 10.0, 1e150, 10**6
#: Smallest C1_0: below it the dispersal comes within θ ~ 1e-70 and the ODEs stall there.
MIN_C10 = 1e-30


@dataclass(frozen=True)
class MixingModel:
    r"""Dimensionless parameters of the cluster-kinetics mixing model (Eq. 22).

    Parameters
    ----------
    alpha : float
        :math:`\alpha = k_a/(\kappa_g x_m^\lambda)`, dimensionless aggregation rate, >= 0.
    beta : float
        :math:`\beta = \kappa_b x_m^{\nu-\lambda}/\kappa_d`, dimensionless breakage rate, >= 0.
    daughters : int
        :math:`N`, fragments per breakage event, an integer >= 2.
    nu : float
        :math:`\nu`, mass exponent of the breakage rate, >= 0.
    lam : float
        :math:`\lambda`, mass exponent of attachment and detachment, >= 0
        (2/3 for detachment at the cluster surface).
    kernel : {"product", "sum", "random-binary", "equal"}
        Fragmentation kernel: power-law product (Eq. 5a, default) or power-law sum (Eq. 5b).
        ``"random-binary"`` is the product kernel with N = 2, q = 1 (:math:`\Omega = 2/x'`);
        ``"equal"`` is the product kernel with q = inf (N equal fragments).
    q : float
        Kernel shape, > 0 (``inf`` allowed for the product kernel).
    c00 : float
        :math:`C^{(0)}_0`, initial scaled cluster number, > 0 (Eq. 25; the paper uses 1e-4).
    c10 : float
        :math:`C^{(1)}_0`, initial scaled cluster mass, > 0 (the paper's case is 1).
    detachment, attachment, aggregation, breakage : bool
        Switch each process off to run classic benchmarks. All on by default.
    """

    alpha: float = 10.0
    beta: float = 0.05
    daughters: int = 2
    nu: float = 0.0
    lam: float = 0.0
    kernel: str = "product"
    q: float = 1.0
    c00: float = 1e-4
    c10: float = 1.0
    detachment: bool = True
    attachment: bool = True
    aggregation: bool = True
    breakage: bool = True
    _kernel: FragmentationKernel = field(init=False, repr=False, compare=False)
    #: the :meth:`rates` record and the kernel moments :meth:`g`, built once per model: the
    #: model is frozen, so they cannot go stale (a changed model is a new model)
    _rates: object = field(init=False, repr=False, compare=False, default=None)
    _g_cache: dict = field(init=False, repr=False, compare=False, default_factory=dict)

    def __post_init__(self):
        setf = object.__setattr__
        setf(self, "alpha", check_real("alpha", self.alpha, minimum=0.0, maximum=MAX_RATE))
        setf(self, "beta", check_real("beta", self.beta, minimum=0.0, maximum=MAX_RATE))
        setf(self, "daughters", check_int("daughters (N)", self.daughters, minimum=2))
        if self.daughters > MAX_DAUGHTERS:
            raise ParameterError(f"daughters (N) must be <= {MAX_DAUGHTERS}, "
                                 f"got {self.daughters}")
        setf(self, "nu", check_real("nu", self.nu, minimum=0.0, maximum=MAX_EXPONENT))
        setf(self, "lam", check_real("lam (lambda)", self.lam, minimum=0.0,
                                     maximum=MAX_EXPONENT))
        setf(self, "c00", check_real("c00 (C0_0)", self.c00, minimum=0.0, strict=True))
        setf(self, "c10", check_real("c10 (C1_0)", self.c10, minimum=0.0, strict=True,
                                     maximum=MAX_RATE))
        if not self.c10 >= MIN_C10:
            raise ParameterError(f"c10 (C1_0) must be >= {MIN_C10:g}, got {self.c10:g}")
        if not self.c10 / self.c00 <= MAX_INITIAL_SIZE:
            raise ParameterError(f"initial cluster size C1_0/C0_0 must be <= "
                                 f"{MAX_INITIAL_SIZE:g} particles, got {self.c10 / self.c00:g}")
        if not isinstance(self.kernel, str) or self.kernel not in KERNELS:
            raise ParameterError(
                f"kernel must be one of {', '.join(KERNELS)}, got {self.kernel!r}")
        for p in PROCESSES:
            if not isinstance(getattr(self, p), bool):
                raise ParameterError(f"{p} must be True or False, got {getattr(self, p)!r}")
        if self.c10 < self.c00:
            raise ParameterError(
                f"the initial cluster size C1_0/C0_0 = {self.c10 / self.c00:.6g} is below one "
                "particle: a cluster holds at least one particle (raise c10 or lower c00)")
        kern = make_kernel(self.kernel, self.daughters, self.q)
        setf(self, "kernel", kern.family)
        setf(self, "q", kern.q)
        setf(self, "_kernel", kern)

    # --- derived quantities -------------------------------------------------------------
    @property
    def fragmentation_kernel(self) -> FragmentationKernel:
        """The kernel object: :math:`\\Omega(x, x')`, :math:`g(n)` and Dirichlet splits."""
        return self._kernel

    @property
    def N(self) -> int:  # noqa: N802 - the paper's symbol
        """Number of daughters :math:`N`."""
        return self.daughters

    @property
    def alpha_eff(self) -> float:
        """:math:`\\alpha`, or 0 when aggregation is switched off.

        Kept for existing callers; new code reads ``model.rates().alpha``
        (:mod:`granmix.rates`), where every rate law is defined once.
        """
        return self.alpha if self.aggregation else 0.0

    @property
    def beta_eff(self) -> float:
        """:math:`(N-1)\\beta`, the only combination of N and β in Eqs. 23-24 (0 if off).

        Despite the name, not "β or 0" (compare :attr:`alpha_eff`): it is
        :func:`granmix.rates.breakage_cluster_gain` of :meth:`rates`, kept under this name
        for existing callers (``fit`` reports the fitted value as ``beta_eff``).
        """
        return (self.daughters - 1) * self.beta if self.breakage else 0.0

    @property
    def cavg0(self) -> float:
        """Initial scale of segregation :math:`C^{avg}_0 = C^{(1)}_0/C^{(0)}_0` (Eq. 7, 13)."""
        return self.c10 / self.c00

    def rates(self):
        """The numba-ready record of the four processes' rates (:mod:`granmix.rates`).

        Built on the first call and kept: every solver's right side may call this on each
        evaluation at no cost.
        """
        if self._rates is None:
            from .rates import rates_of

            object.__setattr__(self, "_rates", rates_of(self))
        return self._rates

    def g(self, n):
        """Kernel moment :math:`g(n)` with :math:`\\int x^n\\Omega\\,dx = g(n) x'^n` (Eq. 12).

        A scalar n's value is kept (the moment ODEs ask for the same few on every call).
        """
        if not isinstance(n, (int, float)):  # arrays, and numpy scalars: not kept
            return self._kernel.g(n)
        key = float(n)
        if key not in self._g_cache:
            self._g_cache[key] = self._kernel.g(n)
        return self._g_cache[key]

    def is_integer_case(self) -> bool:
        """True when ν and λ are both 0 or 1, the cases where Eqs. 23-27 close."""
        return self.nu in (0.0, 1.0) and self.lam in (0.0, 1.0)

    def with_(self, **changes) -> MixingModel:
        """A copy with some parameters changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain parameters, for JSON and reports."""
        d = asdict(self)
        for private in ("_kernel", "_rates", "_g_cache"):
            d.pop(private, None)
        return d

    def describe(self) -> str:
        """One line: the parameters in the paper's notation."""
        return (f"nu={self.nu:g} lam={self.lam:g} alpha={self.alpha:g} beta={self.beta:g} "
                f"N={self.daughters} kernel={self.kernel} q={self.q:g} "
                f"C0_0={self.c00:g} C1_0={self.c10:g}")


@dataclass(frozen=True)
class DimensionalModel:
    r"""Physical rate coefficients, converted to :class:`MixingModel` with Eq. 22.

    Parameters
    ----------
    kappa_d : float
        Detachment coefficient :math:`\kappa_d` in :math:`k_d = \kappa_d x^\lambda`
        [1/(s kg^λ)].
    kappa_g : float
        Attachment coefficient :math:`\kappa_g` in :math:`k_g = \kappa_g x^\lambda`
        [m³/(s kg^λ)], per free-particle number concentration.
    kappa_b : float
        Breakage coefficient :math:`\kappa_b` in :math:`k_b = \kappa_b x^\nu` [1/(s kg^ν)].
    k_a : float
        Aggregation coefficient [m³/s], per cluster number concentration.
    x_m : float
        Mass of one particle [kg].
    cluster_number : float
        Initial number concentration of tracer clusters :math:`c^{(0)}_0` [1/m³].
    cluster_mass : float
        Mass of each initial cluster :math:`c^{avg}_0` [kg] (Eq. 13).
    nu, lam, daughters, kernel, q
        As in :class:`MixingModel`.
    """

    kappa_d: float
    kappa_g: float
    kappa_b: float
    k_a: float
    x_m: float
    cluster_number: float
    cluster_mass: float
    nu: float = 0.0
    lam: float = 0.0
    daughters: int = 2
    kernel: str = "product"
    q: float = 1.0

    def __post_init__(self):
        for name in ("kappa_d", "kappa_g", "x_m", "cluster_number", "cluster_mass"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), minimum=0.0,
                                                      strict=True))
        for name in ("kappa_b", "k_a"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), minimum=0.0))
        object.__setattr__(self, "nu", check_real("nu", self.nu, minimum=0.0))
        object.__setattr__(self, "lam", check_real("lam (lambda)", self.lam, minimum=0.0))

    @property
    def free_particles_final(self) -> float:
        """:math:`m_f^{(0)} = \\kappa_d/\\kappa_g` [1/m³] (Eq. 20; Eq. 21 corrected)."""
        return self.kappa_d / self.kappa_g

    @property
    def rate_scale(self) -> float:
        """:math:`\\kappa_d x_m^\\lambda` [1/s]: θ = t κ_d x_m^λ (Eq. 22)."""
        return self.kappa_d * self.x_m ** self.lam

    def to_dimensionless(self) -> MixingModel:
        """The :class:`MixingModel` of these coefficients (Eq. 22, corrected as in Notes)."""
        mf = self.free_particles_final
        return MixingModel(
            alpha=self.k_a / (self.kappa_g * self.x_m ** self.lam),
            beta=self.kappa_b * self.x_m ** (self.nu - self.lam) / self.kappa_d,
            daughters=self.daughters, nu=self.nu, lam=self.lam, kernel=self.kernel, q=self.q,
            c00=self.cluster_number / mf,
            c10=self.cluster_number * self.cluster_mass / (mf * self.x_m),
        )

    def time(self, theta):
        """Physical time [s] of θ: :math:`t = \\theta/(\\kappa_d x_m^\\lambda)` (Eq. 39)."""
        return theta / self.rate_scale

    def theta(self, t):
        """Dimensionless θ of physical time t [s] (Eq. 22)."""
        return t * self.rate_scale

    def cluster_number_concentration(self, C0):
        """Clusters per volume [1/m³]: :math:`c^{(0)} = C^{(0)} m_f^{(0)}
        = C^{(0)}\\kappa_d/\\kappa_g` (Eq. 38, corrected)."""
        return C0 * self.free_particles_final

    def cluster_mass_concentration(self, C1):
        """Cluster mass per volume [kg/m³]: :math:`c^{(1)} = C^{(1)} m_f^{(0)} x_m` (Eq. 22)."""
        return C1 * self.free_particles_final * self.x_m

    def final_cluster_number(self) -> float:
        """:math:`c^{(0)}_f = (N-1)\\kappa_b/k_a` [1/m³] for ν = 0 (Eq. 20, Eq. 37)."""
        if self.nu != 0:
            raise ParameterError("the final cluster number of Eq. 37 holds for nu = 0 only")
        if self.k_a == 0:
            return math.inf
        return (self.daughters - 1) * self.kappa_b / self.k_a
