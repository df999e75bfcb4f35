"""The solver contract.

Every method of granmix (closed forms, moment ODEs, quadrature method of moments, discrete
size distribution, stochastic simulation) is a subclass of :class:`Solver`, one module each,
listed in the registry :data:`granmix.solvers.METHODS`. Adding a method touches its module
and one line of the registry.

A solver must

* set the class attribute ``name`` (its registry key) and ``options``, a dict of the keyword
  options it accepts with their defaults (unknown options are rejected before it runs);
* implement ``supports(self, model) -> str | None``: ``None`` if it can solve ``model``,
  otherwise a one-line reason (used by ``method="auto"`` and in the error message);
* implement ``_solve(self, model, theta, **options) -> MixingResult``, where ``theta`` is a
  validated, non-decreasing 1-D float array of θ >= 0 and ``options`` holds every declared
  option. It returns one :class:`~granmix.result.MixingResult` with the rows it could
  compute: all of them, or those before an early stop, with ``status`` saying why.

It must never return NaN or a negative concentration, and it raises
:class:`~granmix.errors.ParameterError` (one line naming the problem) on input it refuses.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..errors import ParameterError
from ..model import MixingModel
from ..result import MixingResult


def check_theta(theta) -> np.ndarray:
    """Validate a θ grid: 1-D, finite, >= 0, non-decreasing, not empty."""
    try:
        t = np.atleast_1d(np.asarray(theta, dtype=float))
    except (TypeError, ValueError):
        raise ParameterError("theta must be a sequence of numbers") from None
    if t.ndim != 1 or t.size == 0:
        raise ParameterError("theta must be a non-empty 1-D sequence")
    if not np.all(np.isfinite(t)):
        raise ParameterError("theta must be finite (no NaN or inf)")
    if np.any(t < 0):
        raise ParameterError(f"theta must be >= 0, got {t.min():g}")
    if np.any(np.diff(t) < 0):
        raise ParameterError("theta must be sorted in increasing order")
    return t


def theta_grid(theta_max: float, points: int, *, log: bool = False,
               theta_min: float | None = None) -> np.ndarray:
    """A θ grid of ``points`` values up to ``theta_max``.

    Linear from 0, or with ``log`` geometric from ``theta_min`` (default 1e-3 θ_max) with
    θ = 0 as an extra first row.
    """
    from ..model import check_int, check_real

    tmax = check_real("theta-max", theta_max, minimum=0.0, strict=True)
    n = check_int("points", points, minimum=2)
    if not log:
        if theta_min is not None:
            raise ParameterError("--theta-min goes with --log")
        return np.linspace(0.0, tmax, n)
    tmin = 1e-3 * tmax if theta_min is None else check_real("theta-min", theta_min,
                                                            minimum=0.0, strict=True)
    if not tmin < tmax:
        raise ParameterError(f"theta-min ({tmin:g}) must be below theta-max ({tmax:g})")
    return np.concatenate([[0.0], np.geomspace(tmin, tmax, n)])


def overflow_rows(*columns) -> int:
    """Number of leading rows in which every column is finite (columns may be None)."""
    n = None
    for col in columns:
        if col is None:
            continue
        bad = np.nonzero(~np.isfinite(col) | (np.abs(col) > 1e300))[0]
        k = int(bad[0]) if bad.size else len(col)
        n = k if n is None else min(n, k)
    return 0 if n is None else n


def truncate_overflow(fields: dict) -> dict:
    """Cut a result's fields before the first row where C0, C1 or C2 overflows.

    ``fields`` are MixingResult keyword arguments (theta, C0, C1, C2, ...). Returns them with
    the rows past the overflow removed and the status set to STOPPED_OVERFLOW.
    """
    from ..result import STOPPED_OVERFLOW

    theta = fields["theta"]
    n = overflow_rows(fields["C0"], fields["C1"], fields.get("C2"))
    if n == len(theta):
        return fields
    if n == 0:
        raise ParameterError("the moments overflow the floating-point range at the first theta")
    out = dict(fields)
    for key in ("theta", "C0", "C1", "C2"):
        if out.get(key) is not None:
            out[key] = np.asarray(out[key])[:n]
    out.update(status=STOPPED_OVERFLOW, stopped_at=float(theta[n]), theta_requested=theta,
               message=f"C0 exceeds 1e300 by theta = {theta[n]:.6g} (no aggregation to "
                       "balance breakage)")
    return out


class Solver:
    """Base class of the solvers; see the module docstring for the contract."""

    name: ClassVar[str] = ""
    options: ClassVar[dict[str, Any]] = {}

    def supports(self, model: MixingModel) -> str | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _solve(self, model: MixingModel, theta: np.ndarray, **options) -> MixingResult:
        raise NotImplementedError  # pragma: no cover - abstract

    def solve(self, model: MixingModel, theta, **options) -> MixingResult:
        """Validate, then solve ``model`` on ``theta``: the public entry of every solver."""
        if not isinstance(model, MixingModel):
            raise ParameterError(f"model must be a MixingModel, got {type(model).__name__}")
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            known = ", ".join(sorted(self.options)) or "none"
            raise ParameterError(f"method {self.name!r} does not take option(s) "
                                 f"{', '.join(unknown)} (it takes: {known})")
        reason = self.supports(model)
        if reason is not None:
            raise ParameterError(f"method {self.name!r} cannot solve this model: {reason}")
        opts = {**self.options, **{k: v for k, v in options.items() if v is not None}}
        return self._solve(model, check_theta(theta), **opts)
