r"""Mixing measures of McCoy & Madras (2005), Table 1 as data, and slope/rate estimators.

Measures (Eqs. 7, 15, 16, 26):

* mixing effectiveness :math:`S = m^{(0)}/m_f^{(0)} = C^{(1)}_0 - C^{(1)}`;
* intensity of segregation :math:`C^{(1)}` (:math:`= 1 - S` for :math:`C^{(1)}_0 = 1`);
* scale of segregation :math:`C^{avg} = C^{(1)}/C^{(0)}`, normalised by :math:`C^{avg}_0`;
* polydispersity :math:`C^{(2)}C^{(0)}/(C^{(1)})^2`.

Table 1 gives the long-time laws of :math:`C^{(0)}`, :math:`C^{(1)}` and
:math:`C^{avg}/C^{avg}_0` for ν, λ ∈ {0, 1}; :data:`TABLE1` holds them as data, and
:func:`local_slope` and :func:`exponential_rate` measure a solution against them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .model import MixingModel
from .rates import dispersal_integral, final_intensity

QUANTITIES = ("C0", "C1", "Cavg_norm")


def mixing_effectiveness(C1, c10: float = 1.0):
    r""":math:`S = C^{(1)}_0 - C^{(1)}` (Eq. 16 with the mass balance, Eq. 26).

    :math:`C^{(1)} \le C^{(1)}_0` in the model, so S >= 0; a difference below zero by
    rounding only (at most 1e-12 C1_0, at θ = 0) is returned as 0.
    """
    S = c10 - np.asarray(C1, dtype=float)
    return np.where((S < 0) & (S > -1e-12 * c10), 0.0, S)


def intensity_of_segregation(C1):
    """Intensity of segregation :math:`C^{(1)}` (Eq. 16; equal to 1 − S for C1_0 = 1)."""
    return np.asarray(C1, dtype=float)


def scale_of_segregation(C0, C1):
    """Mean cluster size :math:`C^{avg} = C^{(1)}/C^{(0)}` in particles (Eq. 7).

    Zero where there are no clusters left (C0 = 0), never NaN.
    """
    C0 = np.asarray(C0, dtype=float)
    C1 = np.asarray(C1, dtype=float)
    out = np.zeros(np.broadcast(C0, C1).shape)
    np.divide(C1, C0, out=out, where=C0 > 0)
    return out


def normalized_scale_of_segregation(C0, C1, cavg0: float):
    """:math:`C^{avg}/C^{avg}_0`, decreasing from 1 towards 0."""
    return scale_of_segregation(C0, C1) / cavg0


def polydispersity(C0, C1, C2):
    """:math:`C^{(2)}C^{(0)}/(C^{(1)})^2` (1 for a single size), computed in log space.

    ``log C2 + log C0 - 2 log C1`` never overflows or underflows in between, so every value
    that a float can hold is found, however small C1 is (the plain quotient is used where
    its steps stay in range, exact to rounding). Where it cannot be
    represented it is reported **missing (NaN)**, never a bare inf or a spurious 0:

    * C1 = 0 while C0 or C2 is not (C1 underflowed far past the validity horizon): the
      ratio is beyond the float range;
    * the ratio itself exceeds the float range (about 1.8e308).

    :func:`polydispersity_note` words the note that goes with missing values. Where no
    cluster is left (C0 = C1 = C2 = 0, after dispersal) it is 0, like :math:`C^{avg}`.
    """
    C0, C1, C2 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (C0, C1, C2)))
    out = np.zeros(C1.shape)
    pos = (C0 > 0) & (C1 > 0) & (C2 > 0)
    with np.errstate(over="ignore", under="ignore"):
        direct = (C2[pos] / C1[pos]) * (C0[pos] / C1[pos])
        logs = np.exp(np.log(C2[pos]) + np.log(C0[pos]) - 2.0 * np.log(C1[pos]))
    # the direct quotient is exact to rounding where no step left the normal float range
    out[pos] = np.where(np.isfinite(direct) & (direct >= np.finfo(float).tiny), direct, logs)
    out[~(C1 > 0) | ~np.isfinite(out)] = np.nan
    out[(C0 == 0) & (C1 == 0) & (C2 == 0)] = 0.0  # no clusters at all (dispersed), as Cavg
    return out


def polydispersity_note(values, theta=None) -> str | None:
    """The note for missing polydispersity values (see :func:`polydispersity`), or None."""
    values = np.asarray(values, dtype=float)
    missing = np.isnan(values)
    if not missing.any():
        return None
    where = ""
    if theta is not None:
        where = f" from theta = {float(np.asarray(theta, dtype=float)[missing][0]):.6g}"
    return (f"polydispersity missing (NaN) in {int(missing.sum())} row(s){where}: C1 is 0 "
            "or so small that C2 C0 / C1^2 exceeds the float range")


def validity_horizon(theta, C0, C1) -> float | None:
    r"""First θ on the grid where :math:`C^{avg}` falls below one particle, interpolated.

    Past it the continuous moment model describes clusters lighter than one particle
    (NOTES.md). Returns None if :math:`C^{avg} \ge 1` on the whole grid.
    """
    cavg = scale_of_segregation(C0, C1)
    below = np.nonzero(cavg < 1.0)[0]
    if below.size == 0:
        return None
    k = int(below[0])
    if k == 0:
        return float(np.asarray(theta)[0])
    t0, t1 = float(theta[k - 1]), float(theta[k])
    c0, c1 = float(cavg[k - 1]), float(cavg[k])
    if c1 <= 0:
        return t1
    # interpolate log Cavg linearly in theta
    w = math.log(c0) / (math.log(c0) - math.log(c1)) if c0 != c1 else 1.0
    return t0 + w * (t1 - t0)


def final_state(model: MixingModel) -> dict[str, float]:
    r"""The θ → ∞ state of the moment model (Eqs. 20, 21, 31, 37).

    * :math:`C^{(1)}_f` from :func:`granmix.rates.final_intensity` and S_f =
      :math:`C^{(1)}_0 - C^{(1)}_f`: min(C1_0, 1) with both attachment and detachment (all
      mass dispersed for :math:`C^{(1)}_0 \le 1`; otherwise the free particles saturate at
      S = 1 and :math:`C^{(1)}_0 - 1` stays in clusters), C1_0 without attachment, 0
      without detachment.
    * ν = 0: :math:`C^{(0)}_f = (N-1)\beta/\alpha` (Eq. 31, Eq. 37).
    * ν = 1: :math:`C^{(0)}_f = [(N-1)\beta C^{(1)}_f/\alpha]^{1/2}` (Eq. 21).
    * :math:`C^{(0)}_f = 0` where the mass runs out at a finite θ (λ = 0 and
      :func:`granmix.rates.dispersal_integral`), as the solvers report after it.

    Infinite where α = 0 and clusters keep breaking.
    """
    r = model.rates()
    c1f = final_intensity(r)
    sf = model.c10 - c1f
    b, a = model.beta_eff, model.alpha_eff
    if model.nu not in (0.0, 1.0):
        raise ParameterError("final_state is known in closed form for nu in {0, 1} only")
    if model.lam == 0 and dispersal_integral(r) is not None:  # no mass left, no clusters
        return {"S": sf, "C1": 0.0, "C0": 0.0}
    # breakage source of Eq. 23 at the final state: b C^(nu)_f
    source = b if model.nu == 0 else b * c1f
    if a > 0:
        c0f = source / a if model.nu == 0 else math.sqrt(source / a)
    elif source > 0:
        c0f = math.inf  # clusters keep breaking and never aggregate
    else:
        c0f = model.c00 if b == 0 else 0.0
    return {"S": sf, "C1": c1f, "C0": c0f}


def mixing_time(result, *, S: float | None = None, intensity: float | None = None):
    """First θ at which S reaches ``S`` (or C1 falls to ``intensity``), or None.

    Interpolated linearly in θ (in log C1 for an intensity target) between grid points.
    """
    if (S is None) == (intensity is None):
        raise ParameterError("give exactly one of S= or intensity=")
    theta = np.asarray(result.theta, dtype=float)
    if S is not None:
        y, target = np.asarray(result.S, dtype=float), float(S)
        hit = np.nonzero(y >= target)[0]
    else:
        y, target = np.asarray(result.C1, dtype=float), float(intensity)
        if not target > 0:
            raise ParameterError("intensity target must be > 0")
        hit = np.nonzero(y <= target)[0]
    if hit.size == 0:
        return None
    k = int(hit[0])
    if k == 0:
        return float(theta[0])
    y0, y1 = y[k - 1], y[k]
    if intensity is not None and y1 > 0:
        y0, y1, target = math.log(y0), math.log(y1), math.log(target)
    w = (target - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(theta[k - 1] + w * (theta[k] - theta[k - 1]))


# --- Table 1 --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Law:
    """A long-time law: ``kind`` is "power" (y ~ θ^value), "exp_rate" (y ~ e^{-value θ}) or
    "limit" (y → value)."""

    kind: str
    value: float
    text: str

    def __post_init__(self):
        if self.kind not in ("power", "exp_rate", "limit"):
            raise ParameterError(f"invalid law kind {self.kind!r}")


def table1(nu: float, lam: float, model: MixingModel | None = None) -> dict[str, Law]:
    r"""Table 1: the long-time laws of C0, C1 and Cavg/Cavg_0 for ν, λ ∈ {0, 1}.

    The rates and limits of the ν = 0 column depend on :math:`(N-1)\beta/\alpha`, taken from
    ``model`` (the paper's base case N = 2, α = 10, β = 0.05 when None).
    """
    model = model or MixingModel(alpha=10.0, beta=0.05, daughters=2, nu=nu, lam=lam)
    b_over_a = model.beta_eff / model.alpha_eff if model.alpha_eff > 0 else math.inf
    key = (float(nu), float(lam))
    if key == (0.0, 0.0):
        return {"C0": Law("limit", b_over_a, "(N-1)β/α"),
                "C1": Law("exp_rate", b_over_a, "exp[-θ(N-1)β/α]"),
                "Cavg_norm": Law("exp_rate", b_over_a, "exp[-θ(N-1)β/α]")}
    if key == (0.0, 1.0):
        return {"C0": Law("limit", b_over_a, "(N-1)β/α"),
                "C1": Law("power", -1.0, "θ^-1"),
                "Cavg_norm": Law("power", -1.0, "θ^-1")}
    if key == (1.0, 1.0):
        return {"C0": Law("power", -0.5, "θ^-1/2"),
                "C1": Law("power", -1.0, "θ^-1"),
                "Cavg_norm": Law("power", -0.5, "θ^-1/2")}
    if key == (1.0, 0.0):
        return {"C0": Law("power", -1.0, "θ^-1"),
                "C1": Law("power", -2.0, "θ^-2"),
                "Cavg_norm": Law("power", -1.0, "θ^-1")}
    raise ParameterError(f"Table 1 covers nu, lam in {{0, 1}}; got nu={nu}, lam={lam}")


#: Table 1 of the paper, at its base parameters (N = 2, α = 10, β = 0.05).
TABLE1 = {(nu, lam): table1(nu, lam) for nu in (0.0, 1.0) for lam in (0.0, 1.0)}


def _fit_window(theta, y, theta_min, theta_max):
    theta = np.asarray(theta, dtype=float)
    y = np.asarray(y, dtype=float)
    m = (theta >= theta_min) & (theta <= theta_max) & (y > 0) & np.isfinite(y) \
        & np.isfinite(theta)
    if np.count_nonzero(m) < 3:
        raise ParameterError(
            f"need at least 3 positive points in theta in [{theta_min:g}, {theta_max:g}]")
    return theta[m], y[m]


def _slope(x, y, what: str) -> float:
    """Least-squares slope of y on x, refusing a window where x does not vary.

    Closed form (centred sums), so a degenerate window is refused with its reason instead
    of failing inside LAPACK.
    """
    dx = x - x.mean()
    sxx = float(np.dot(dx, dx))
    if not (sxx > 0 and np.isfinite(sxx)):
        raise ParameterError(f"cannot fit a {what}: the window's {len(x)} points do not "
                             "spread in time")
    return float(np.dot(dx, y - y.mean()) / sxx)


def local_slope(theta, y, theta_min: float, theta_max: float) -> float:
    """Log-log slope d ln y / d ln θ, by least squares over θ in [theta_min, theta_max]."""
    t, v = _fit_window(theta, y, theta_min, theta_max)
    if not (t > 0).all():
        t, v = t[t > 0], v[t > 0]
        if t.size < 3:
            raise ParameterError("need at least 3 points with theta > 0 for a log-log slope")
    return _slope(np.log(t), np.log(v), "log-log slope")


def exponential_rate(theta, y, theta_min: float, theta_max: float) -> float:
    """Decay rate k of y ~ e^{-kθ}, by least squares of ln y on θ over the window."""
    t, v = _fit_window(theta, y, theta_min, theta_max)
    return -_slope(t, np.log(v), "decay rate")


def measure_law(law: Law, theta, y, theta_min: float, theta_max: float) -> float:
    """Measure the quantity that ``law`` predicts (exponent, rate or limit) on the window."""
    if law.kind == "power":
        return local_slope(theta, y, theta_min, theta_max)
    if law.kind == "exp_rate":
        return exponential_rate(theta, y, theta_min, theta_max)
    t, v = _fit_window(theta, y, theta_min, theta_max)
    return float(v[-1])
