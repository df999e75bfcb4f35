r"""Fragmentation kernels of McCoy & Madras (2005): Eqs. 5a, 5b and their moments (Eq. 12).

A breakage kernel :math:`\Omega(x, x')` gives the number density of fragments of mass x made
when a cluster of mass x' breaks into N pieces, with

.. math::

   \int_0^{x'} \Omega\,dx = N, \qquad \int_0^{x'} x\,\Omega\,dx = x', \qquad
   \int_0^{x'} x^n\,\Omega\,dx = g(n)\,x'^n .

Both families are the one-fragment marginals of a Dirichlet split of the parent mass into N
parts:

* power-law product (Eq. 5a): Dirichlet(q, ..., q); each part's mass fraction is
  Beta(q, q(N-1)), so :math:`\Omega = N\,\mathrm{Beta}(x/x'; q, q(N-1))/x'` and
  :math:`g(n) = N\Gamma(n+q)\Gamma(Nq)/[\Gamma(q)\Gamma(n+Nq)]` (Eq. 12);
* power-law sum (Eq. 5b): Dirichlet(q, 1, ..., 1); the first part is Beta(q, N-1) and the
  others Beta(1, q+N-2), so

  .. math::

     g(n) = \frac{B(q+n, N-1)}{B(q, N-1)} + (N-1)\frac{B(1+n, q+N-2)}{B(1, q+N-2)} .

Special cases: random binary breakage (product, N = 2, q = 1: :math:`\Omega = 2/x'`) and N
equal fragments (product, q → ∞: :math:`\Omega = N\delta(x - x'/N)`, :math:`g(n) = N^{1-n}`).

For integer cluster sizes the same Dirichlet split gives the discrete analogue: the i
particles of a cluster go to the parts multinomially with Dirichlet probabilities, so each
part's count is beta-binomial.

Notes
-----
Eq. 5a as printed ends in ``/x`` and has ``Γ(q)/Γ(qN-q)`` in its denominator; the
normalisation conditions require ``/x'`` and the product ``Γ(q)Γ(qN-q)`` (NOTES.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError

#: Kernel names accepted by :class:`~granmix.model.MixingModel`.
KERNELS = ("product", "sum", "random-binary", "equal")


@dataclass(frozen=True)
class FragmentationKernel:
    """A fragmentation kernel: family ("product" or "sum"), daughters N and shape q."""

    family: str
    N: int
    q: float

    @property
    def equal_fragments(self) -> bool:
        """True for the q → ∞ limit of the product kernel."""
        return self.family == "product" and math.isinf(self.q)

    # --- continuous kernel ------------------------------------------------------------
    def omega(self, x, x_parent):
        r"""Fragment density :math:`\Omega(x, x')` of Eq. 5a or 5b [1/mass].

        Zero outside :math:`0 < x < x'`. Not defined for the equal-fragment limit (a delta).
        """
        if self.equal_fragments:
            raise ParameterError("the equal-fragment kernel is a delta function; "
                                 "use g(n) or split() instead")
        x = np.asarray(x, dtype=float)
        xp = np.asarray(x_parent, dtype=float)
        u = x / xp
        inside = (u > 0) & (u < 1)
        u = np.where(inside, u, 0.5)
        from scipy import stats

        N, q = self.N, self.q
        if self.family == "product":
            dens = stats.beta.pdf(u, q, q * (N - 1)) * N
        else:
            dens = stats.beta.pdf(u, q, N - 1) + (N - 1) * stats.beta.pdf(u, 1.0, q + N - 2)
        return np.where(inside, dens / xp, 0.0)

    def g(self, n):
        r"""Moment :math:`g(n)` of the kernel, for real n >= 0 (Eq. 12 for 5a; 5b derived).

        :math:`g(0) = N` and :math:`g(1) = 1` (Eq. 12a). For a whole n (the moments' g(2),
        g(3)) the gamma-function ratios are finite products, exact and without scipy.
        """
        if np.ndim(n) == 0 and float(n) == int(n) and 0 <= n <= 64:
            return self._g_whole(int(n))
        from scipy import special  # on first use: reading a model needs no scipy

        n = np.asarray(n, dtype=float)
        N, q = self.N, self.q
        if self.family == "product":
            if math.isinf(q):
                out = N * np.power(float(N), -n)
            else:
                out = N * np.exp(special.gammaln(n + q) + special.gammaln(N * q)
                                 - special.gammaln(q) - special.gammaln(n + N * q))
        else:
            first = np.exp(special.betaln(q + n, N - 1) - special.betaln(q, N - 1))
            rest = np.exp(special.betaln(1 + n, q + N - 2) - special.betaln(1, q + N - 2))
            out = first + (N - 1) * rest
        return out if out.ndim else float(out)

    def _g_whole(self, n: int) -> float:
        r""":math:`g(n)` for a whole n: :math:`\Gamma(a + n)/\Gamma(a) = \prod_{j<n}(a + j)`."""
        N, q = self.N, self.q
        if self.family == "product":
            if math.isinf(q):
                return N * float(N) ** -n
            return float(N * math.prod((q + j) / (N * q + j) for j in range(n)))
        # B(q + n, N - 1)/B(q, N - 1) and B(1 + n, q + N - 2)/B(1, q + N - 2)
        first = math.prod((q + j) / (q + N - 1 + j) for j in range(n))
        rest = math.prod((1 + j) / (q + N - 1 + j) for j in range(n))
        return float(first + (N - 1) * rest)

    # --- Dirichlet splits -------------------------------------------------------------
    def dirichlet_shape(self) -> np.ndarray:
        """Dirichlet concentration parameters of the N parts."""
        if self.family == "product":
            return np.full(self.N, self.q)
        return np.concatenate([[self.q], np.ones(self.N - 1)])

    def split_fractions(self, rng: np.random.Generator, size=None) -> np.ndarray:
        """Mass fractions of the N fragments of one breakage (a Dirichlet draw)."""
        if self.equal_fragments:
            shape = (self.N,) if size is None else (*np.atleast_1d(size), self.N)
            return np.full(shape, 1.0 / self.N)
        return rng.dirichlet(self.dirichlet_shape(), size=size)

    def split(self, rng: np.random.Generator, i: int) -> np.ndarray:
        """Particle counts of the N parts when a cluster of i particles breaks.

        The counts are multinomial with Dirichlet-distributed probabilities; empty parts
        and single particles are returned as they are (the caller decides what they become).
        """
        return rng.multinomial(int(i), self.split_fractions(rng))

    def part_marginals(self) -> tuple:
        """The Beta marginals ``(w1, a1, b1, w2, a2, b2)`` of the parts of one break
        (:func:`granmix.rates.part_marginals`)."""
        from . import rates

        code = rates.EQUAL if self.equal_fragments else (
            rates.SUM if self.family == "sum" else rates.PRODUCT)
        record = rates.Rates(lam=0.0, nu=0.0, detachment=0.0, attachment=0.0, alpha=0.0,
                             beta=0.0, daughters=float(self.N), family=code, q=float(self.q),
                             c00=1.0, c10=1.0)
        return tuple(float(v) for v in rates.part_marginals(record))

    def expected_part_counts(self, i: int) -> np.ndarray:
        r"""Expected number of parts holding exactly j particles, j = 0..i, for a parent of i.

        Not a probability: the sum over j is N (empty parts included) and
        :math:`\sum_j j\,p_j = i`, the discrete counterparts of Eq. 12a. See
        :func:`part_counts`.
        """
        return part_counts(int(i), *self.part_marginals())

    def unchanged_probability(self, i: int) -> float:
        """Probability that a split of i particles leaves all of them in one part.

        The parts' events "holds all i" are disjoint, so this is the j = i term of
        :meth:`expected_part_counts`.
        """
        if i <= 1:
            return 1.0
        return float(self.expected_part_counts(i)[-1])


def part_counts(i, w1, a1, b1, w2, a2, b2):
    r"""Expected number of parts holding j particles, j = 0..i, when a cluster of i breaks.

    The i particles go to the N parts multinomially with Dirichlet probabilities, so each
    part's count is beta-binomial. ``(w1, a1, b1, w2, a2, b2)`` are the kernel's part
    marginals (:func:`granmix.rates.part_marginals`): ``w1`` parts BetaBinomial(i, a1, b1)
    and ``w2`` parts BetaBinomial(i, a2, b2). Product kernel (Eq. 5a): N parts
    BetaBinomial(i, q, q(N-1)); sum kernel (Eq. 5b): one part BetaBinomial(i, q, N-1) and
    N-1 parts BetaBinomial(i, 1, q+N-2); equal fragments (``a1 = inf``): ``w1`` = N parts
    Binomial(i, 1/N). The sum over j is N; the j >= 1 entries are rescaled so that
    :math:`\sum_j j\,p_j = i` to rounding.

    Each pmf comes from the ratio recurrence p(j+1)/p(j) = (i-j)(j+a)/((j+1)(i-j-1+b)),
    summed in logs (no factorial can under- or overflow), then normalised. This is the one
    definition of the part counts: the discrete solver compiles this same function with
    numba, so it uses plain numpy operations only.
    """
    out = np.zeros(i + 1)
    if i == 0:
        out[0] = w1 + w2
        return out
    j = np.arange(i).astype(np.float64)
    for part in range(2):
        a, b, weight = (a1, b1, w1) if part == 0 else (a2, b2, w2)
        if weight == 0.0:
            continue
        if math.isinf(a):  # equal parts: binomial with p = 1/N, p/(1 - p) = 1/(N - 1)
            logr = np.log(i - j) - np.log(j + 1.0) - math.log(weight - 1.0)
        else:
            logr = np.log(i - j) + np.log(j + a) - np.log(j + 1.0) - np.log(i - j - 1.0 + b)
        logp = np.zeros(i + 1)
        logp[1:] = np.cumsum(logr)
        w = np.exp(logp - logp.max())
        out += w * (weight / w.sum())
    mass = (np.arange(1, i + 1).astype(np.float64) * out[1:]).sum()
    out[1:] *= i / mass
    return out


def make_kernel(name: str, daughters: int, q: float) -> FragmentationKernel:
    """Build a kernel by name, validating N and q; unknown names are rejected."""
    if name == "random-binary":
        if daughters != 2 or float(q) != 1.0:
            raise ParameterError("kernel 'random-binary' means N = 2 and q = 1; "
                                 f"got N = {daughters}, q = {q}")
        return FragmentationKernel("product", 2, 1.0)
    if name == "equal":
        return FragmentationKernel("product", int(daughters), math.inf)
    if name not in ("product", "sum"):
        raise ParameterError(f"kernel must be one of {', '.join(KERNELS)}, got {name!r}")
    try:
        qf = float(q)
    except (TypeError, ValueError):
        raise ParameterError(f"q must be a number, got {q!r}") from None
    if math.isnan(qf) or not qf > 0:
        raise ParameterError(f"q must be > 0, got {q}")
    if math.isinf(qf) and name == "sum":
        raise ParameterError("q = inf is defined for the product kernel only")
    return FragmentationKernel(name, int(daughters), qf)
