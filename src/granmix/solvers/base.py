"""The solver contract, in the manner of scipy's ``OdeSolver``.

Every method of granmix (closed forms, moment ODEs, quadrature method of moments, discrete
size distribution, stochastic simulation, the reference integrator) is a subclass of
:class:`Solver`, one module each, listed in the registry :data:`granmix.solvers.METHODS`.
Adding a method is one new module and one registry line: the command line (``granmix
solve``'s flags, the ``--option NAME=VALUE`` of ``granmix map`` and ``granmix fit``), ``fit``,
``map`` and the paper read everything else from the class, and check the options they pass
with :func:`validate_options` before any work starts.

A solver must

* set the class attribute ``name`` (its registry key) and ``options``: a dict from each
  keyword option it accepts to its :class:`Option` declaration (default, kind, range, help).
  A plain default value is accepted too and declared as an :class:`Option` of its type
  without range or help. Options are validated against their declaration, and unknown
  options rejected, before the solver runs;
* implement ``supports(self, model) -> str | None``: ``None`` if it can solve ``model``,
  otherwise a one-line reason (used by :func:`~granmix.solvers.choose_method` and in the
  error message);
* count its work with :func:`count` or :func:`counted` (the base class puts the counts in
  ``result.counters``), or put counters in the result itself;
* implement ``_solve(self, model, theta, **options)``, where ``theta`` is a validated,
  non-decreasing 1-D float array of θ >= 0 and ``options`` holds every declared option,
  validated. It returns either the keyword arguments of a
  :class:`~granmix.result.MixingResult` without ``model`` and ``method`` (a dict: the base
  class builds the result, with ``settings`` defaulting to the options used), or the result
  itself. It holds the rows it could compute: all of them, or those before an early stop,
  with ``status`` saying why.

It must never return NaN or a negative concentration, and it raises
:class:`~granmix.errors.ParameterError` (one line naming the problem) on input it refuses.
Any other failure inside ``_solve`` — a numerical error, an integrator that gives up — is
turned by the base class into a result with status
:data:`~granmix.result.Status.FAILED`, no rows, and the failure as its message: one way to
fail, for every method.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import GranmixError, ParameterError
from ..model import MixingModel
from ..result import FAILED, MixingResult

#: Kinds of option value and what they accept.
KINDS = {
    "float": "a number",
    "int": "an integer",
    "bool": "True or False",
    "choice": "one of the choices",
    "output": "True, False or a file path",
    "seed": "an integer >= 0 or None",
    "any": "any value",
}


@dataclass(frozen=True)
class Option:
    """The declaration of one solver option: default, kind, range and help.

    Parameters
    ----------
    default : object
        The value used when the option is not given. ``None`` means "decided by the solver"
        (always accepted).
    help : str
        One or two sentences for ``--help`` and the docs (without the default).
    kind : str
        One of :data:`KINDS`.
    low, high : float, optional
        Range of a ``float`` or ``int`` option.
    low_open, high_open : bool
        Whether ``low`` and ``high`` are excluded (default: ``low`` included, ``high``
        excluded, as in [low, high)).
    choices : tuple, optional
        The accepted values of a ``choice`` option.
    cli : bool
        Whether ``granmix solve`` offers it as a flag (``--name-with-dashes``).
    """

    default: Any
    help: str = ""
    kind: str = "any"
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = True
    choices: tuple = ()
    cli: bool = True

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown option kind {self.kind!r}")

    @classmethod
    def of_default(cls, default) -> Option:
        """The declaration of an option given only by its default value (kind inferred)."""
        if isinstance(default, bool):
            kind = "bool"
        elif isinstance(default, int):
            kind = "int"
        elif isinstance(default, float):
            kind = "float"
        else:
            kind = "any"
        return cls(default=default, kind=kind, cli=False)

    @property
    def offered(self) -> bool:
        """Whether a command line may set it: declared for the CLI, and not an output file
        (each command names its own outputs)."""
        return self.cli and self.kind != "output"

    @property
    def range_text(self) -> str:
        """The range in interval notation, e.g. ``[1e-13, 0.01)``, or ``""``."""
        if self.low is None and self.high is None:
            return ""
        lo = "(" if self.low_open or self.low is None else "["
        hi = "]" if not self.high_open and self.high is not None else ")"
        a = "-inf" if self.low is None else f"{self.low:g}"
        b = "inf" if self.high is None else f"{self.high:g}"
        return f"{lo}{a}, {b}{hi}"

    def validate(self, name: str, value):
        """``value`` checked against the declaration (converted to its kind), or
        :class:`ParameterError` naming the option."""
        if value is None and (self.default is None or self.kind == "seed"):
            return None
        check = getattr(self, f"_check_{self.kind}", None)
        return value if check is None else check(name, value)

    def _check_float(self, name, value):
        from ..model import check_real

        if isinstance(value, (bool, np.bool_)):  # True is an int to Python, not a number here
            raise ParameterError(f"{name} must be a number, got {value!r}")
        x = check_real(name, value, allow_inf=self.high is None)
        self._check_range(name, x)
        return x

    def _check_int(self, name, value):
        from ..model import check_int

        lo = -(2 ** 62) if self.low is None else int(math.ceil(self.low))
        x = check_int(name, value, minimum=lo)
        if self.high is not None and (x >= self.high if self.high_open else x > self.high):
            bound = f"< {self.high:g}" if self.high_open else f"<= {self.high:g}"
            raise ParameterError(f"{name} must be {bound}, got {x}")
        return x

    def _check_range(self, name, x):
        bad_low = self.low is not None and (x <= self.low if self.low_open else x < self.low)
        bad_high = self.high is not None and (x >= self.high if self.high_open
                                              else x > self.high)
        if bad_low or bad_high:
            raise ParameterError(f"{name} must lie in {self.range_text}, got {x:g}")

    def _check_bool(self, name, value):
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{name} must be True or False, got {value!r}")
        return bool(value)

    def _check_choice(self, name, value):
        if value not in self.choices:
            raise ParameterError(f"{name} must be one of {', '.join(map(str, self.choices))}, "
                                 f"got {value!r}")
        return value

    def _check_output(self, name, value):
        if not isinstance(value, (bool, str, os.PathLike)):
            raise ParameterError(f"{name} must be True, False or a file path, got {value!r}")
        return value

    def _check_seed(self, name, value):
        from ..model import check_int

        if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            if value < 0:  # exact for entropies beyond 2^53 (check_int goes through float)
                raise ParameterError(f"{name} must be an integer >= 0, got {value}")
            return int(value)
        return check_int(name, value, minimum=0)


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


#: First θ of a ``log`` grid without a model, relative to θ_max.
LOG_GRID_START = 1e-4
#: With a model, the ``log`` grid starts at this fraction of the shortest initial time scale
#: 1/r of :func:`granmix.rates.fastest_initial_rate` (or at LOG_GRID_START θ_max if earlier).
LOG_GRID_LEAD = 0.01


def default_theta_min(theta_max: float, model: MixingModel | None = None) -> float:
    """First positive θ of a geometric grid: early enough to show the first dynamics.

    Without a model, :data:`LOG_GRID_START` × θ_max. With one, the earlier of that and
    :data:`LOG_GRID_LEAD` over the fastest relative rate of change of the initial state
    (:func:`granmix.rates.fastest_initial_rate`): for ν = 1 and clusters of 10^4 particles
    breakage acts from θ ≈ 1/((N−1)β C^avg_0) = 2e-3 on.
    """
    tmin = LOG_GRID_START * theta_max
    if model is not None:
        from ..rates import fastest_initial_rate

        rate = fastest_initial_rate(model.rates())
        if rate > 0 and math.isfinite(rate):
            tmin = min(tmin, LOG_GRID_LEAD / rate)
    if not tmin > 0.0:  # a θ_max near the bottom of the float range: the smallest float
        tmin = math.ulp(0.0)
    return tmin


def theta_grid(theta_max: float, points: int, *, log: bool = False,
               theta_min: float | None = None, model: MixingModel | None = None) -> np.ndarray:
    """A θ grid of ``points`` values up to ``theta_max``.

    Linear from 0, or with ``log`` geometric from ``theta_min`` (default
    :func:`default_theta_min`, from the ``model``'s fastest initial rate where it is given)
    with θ = 0 as an extra first row.
    """
    from ..model import check_int, check_real

    tmax = check_real("theta-max", theta_max, minimum=0.0, strict=True)
    n = check_int("points", points, minimum=2)
    if not log:
        if theta_min is not None:
            raise ParameterError("--theta-min goes with --log")
        return np.linspace(0.0, tmax, n)
    tmin = (default_theta_min(tmax, model) if theta_min is None
            else check_real("theta-min", theta_min, minimum=0.0, strict=True))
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


_WORK: ContextVar[dict | None] = ContextVar("granmix_solver_work", default=None)


def count(name: str, n: int = 1) -> None:
    """Add ``n`` to the work counter ``name`` of the solve in progress (no-op outside one).

    The base class collects these counts into ``result.counters`` (beside the solver's own),
    also for a solve that fails.
    """
    work = _WORK.get()
    if work is not None:
        work[name] = work.get(name, 0) + n


def counted(fun, name: str = "nfev"):
    """``fun``, each call counted as work ``name`` of the solve in progress (``count``)."""
    def wrapped(*args, **kwargs):
        count(name)
        return fun(*args, **kwargs)

    return wrapped


#: Exceptions of a numerical method that become a result with status FAILED.
NUMERICAL_FAILURES = (RuntimeError, ArithmeticError, np.linalg.LinAlgError, GranmixError,
                      ValueError)


class Solver:
    """Base class of the solvers; see the module docstring for the contract."""

    name: ClassVar[str] = ""
    options: ClassVar[dict[str, Option]] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls.options = {k: (v if isinstance(v, Option) else Option.of_default(v))
                       for k, v in cls.__dict__.get("options", cls.options).items()}

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """Each option's default value."""
        return {k: opt.default for k, opt in cls.options.items()}

    def supports(self, model: MixingModel) -> str | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _solve(self, model: MixingModel, theta: np.ndarray, **options):
        raise NotImplementedError  # pragma: no cover - abstract

    def check_option(self, name: str, value):
        """``value`` of the declared option ``name`` validated (:meth:`Option.validate`), or
        :class:`ParameterError` saying whose option it is (``rtol`` is shared)."""
        try:
            return self.options[name].validate(name, value)
        except ParameterError as exc:
            raise ParameterError(f"method {self.name!r}: {exc}") from None

    def resolve_options(self, options: dict) -> dict[str, Any]:
        """Every declared option: the given ones validated, the others at their default.

        ``None`` stands for "not given" (the default is used).
        """
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            raise ParameterError(f"method {self.name!r} does not take option(s) "
                                 f"{', '.join(unknown)} (it takes: {self.option_names()})")
        return {key: opt.default if options.get(key) is None
                else self.check_option(key, options[key]) for key, opt in self.options.items()}

    def option_names(self, command_line: bool = False) -> str:
        """The declared option names, comma-separated (``"none"`` if there are none); with
        ``command_line``, those :func:`validate_options` accepts from a command line."""
        names = [k for k, o in self.options.items() if not command_line or o.offered]
        return ", ".join(sorted(names)) or "none"

    def solve(self, model: MixingModel, theta, **options) -> MixingResult:
        """Validate, then solve ``model`` on ``theta``: the public entry of every solver."""
        if not isinstance(model, MixingModel):
            raise ParameterError(f"model must be a MixingModel, got {type(model).__name__}")
        opts = self.resolve_options(options)
        reason = self.supports(model)
        if reason is not None:
            raise ParameterError(f"method {self.name!r} cannot solve this model: {reason}")
        theta = check_theta(theta)
        work: dict[str, int] = {}
        token = _WORK.set(work)
        try:
            out = self._solve(model, theta, **opts)
        except ParameterError:
            raise
        except NUMERICAL_FAILURES as exc:
            res = self.failed(model, theta, opts, exc)
            return res.replace(counters={**work, **res.counters}) if work else res
        finally:
            _WORK.reset(token)
        if isinstance(out, MixingResult):
            return out.replace(counters={**work, **out.counters}) if work else out
        out.setdefault("settings", opts)
        out["counters"] = {**work, **out.get("counters", {})}
        return MixingResult(**out, model=model, method=self.name)

    def failed(self, model: MixingModel, theta: np.ndarray, options: dict,
               exc: BaseException) -> MixingResult:
        """The result of a failed solve: no rows, status FAILED and the failure's first line.

        No row is kept, not even θ = 0, so that code which reads the values without looking
        at the status fails loudly instead of reading the initial state as a solution.
        """
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        message = f"{self.name} failed: {text}"
        empty = np.zeros(0)
        return MixingResult(theta=empty, C0=empty, C1=empty, model=model, method=self.name,
                            status=FAILED, message=message, stopped_at=float(theta[0]),
                            stop_reason=message, theta_requested=theta, validity_horizon=None,
                            settings={k: v for k, v in options.items()
                                      if v is None or isinstance(v, (str, int, float, bool))})


def solvers_of(method) -> list[Solver]:
    """The solvers that ``method`` stands for: one name, class or instance, ``"auto"`` (the
    available methods of :data:`~granmix.solvers.AUTO_ORDER`) or a sequence of these."""
    from . import AUTO_ORDER, get_solver

    if isinstance(method, (str, Solver, type)):
        if not (isinstance(method, str) and method == "auto"):
            return [get_solver(method)]
        out = []
        for name in AUTO_ORDER:  # a method missing from this build is simply not a candidate
            try:
                out.append(get_solver(name))
            except ParameterError:
                continue
        return out
    return [s for m in method for s in solvers_of(m)]


def validate_options(method, options: Mapping[str, Any] | None = None, *,
                     command_line: bool = False) -> dict[str, Any]:
    """Solver ``options`` checked against the declarations of ``method``, before any work.

    The one validation path of the options that ``granmix map``, ``granmix fit``, the
    paper's settings and :meth:`Solver.solve` pass to a solver.

    Parameters
    ----------
    method : str, Solver, or a sequence of them
        A registry name (or Solver class or instance); ``"auto"`` for the methods
        :func:`~granmix.solvers.choose_method` may take; a sequence for a command that uses
        several methods (``fit``: one per rate law). An option must be declared by at least
        one of them, and its value must be valid for each that declares it.
    options : mapping
        Option name -> value. ``None`` means "not given" and is dropped.
    command_line : bool
        Accept only the options a command line may set (:attr:`Option.offered`).

    Returns
    -------
    dict
        The given options, validated and converted to their kinds.

    Raises
    ------
    ParameterError
        One line naming the option and the method, with the names it accepts.
    """
    solvers = solvers_of(method)
    out = {}
    for name, value in (options or {}).items():
        owners = [s for s in solvers if name in s.options
                  and (not command_line or s.options[name].offered)]
        if not owners:
            takes = "; ".join(f"{s.name}: {s.option_names(command_line)}" for s in solvers)
            whose = (f"method {solvers[0].name!r} does not take" if len(solvers) == 1
                     else f"none of the methods {', '.join(s.name for s in solvers)} takes")
            raise ParameterError(f"{whose} option {name!r} (options: {takes})")
        if value is not None:
            for s in owners:
                out[name] = s.check_option(name, value)
    return out


def declared_options(method, options: Mapping[str, Any]) -> dict[str, Any]:
    """The ``options`` that ``method`` declares: for a command whose options serve several
    methods (after :func:`validate_options` over all of them), the part one method takes."""
    from . import get_solver

    declared = get_solver(method).options
    return {k: v for k, v in options.items() if k in declared}
