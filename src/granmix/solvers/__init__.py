"""Solver registry and the one entry point :func:`solve`.

``METHODS`` maps each method name to ``"module:Class"``; modules are imported on first use.
``method="auto"`` takes the first of :data:`AUTO_ORDER` that supports the model: the closed
forms where they exist (ν = 0, λ ∈ {0, 1}), then the moment ODEs (ν, λ ∈ {0, 1}), then the
quadrature method of moments (any real ν, λ).
"""

from __future__ import annotations

import importlib

from ..errors import ParameterError
from ..model import DimensionalModel, MixingModel
from ..result import MixingResult
from .base import Solver, check_theta, declared_options, theta_grid, validate_options

METHODS: dict[str, str] = {
    "analytic": "granmix.solvers.analytic:AnalyticSolver",
    "moments": "granmix.solvers.moments:MomentSolver",
    "qmom": "granmix.solvers.qmom:QMOMSolver",
    "discrete": "granmix.solvers.discrete:DiscreteSolver",
    "kmc": "granmix.solvers.kmc:KMCSolver",
    "reference": "granmix.solvers.reference:ReferenceSolver",
}
AUTO_ORDER = ("analytic", "moments", "qmom")

_instances: dict[str, Solver] = {}


def get_solver(method: str | type[Solver] | Solver) -> Solver:
    """The solver of a registry name, a Solver subclass or instance."""
    if isinstance(method, Solver):
        return method
    if isinstance(method, type) and issubclass(method, Solver):
        return method()
    if method not in METHODS:
        raise ParameterError(f"invalid method {method!r}: choose auto or one of "
                             f"{', '.join(METHODS)}")
    if method not in _instances:
        module, cls = METHODS[method].split(":")
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:
                raise ParameterError(f"method {method!r} is not available in this build") from None
            raise
        _instances[method] = getattr(mod, cls)()
    return _instances[method]


def choose_method(model: MixingModel) -> str:
    """The method that ``method="auto"`` uses for ``model``: the first of :data:`AUTO_ORDER`
    that supports it. The one place where a method is chosen (``fit`` and the paper call it).
    """
    reasons = []
    for name in AUTO_ORDER:
        try:
            solver = get_solver(name)
        except ParameterError as exc:
            reasons.append(str(exc))
            continue
        why = solver.supports(model)
        if why is None:
            return name
        reasons.append(f"{name}: {why}")
    raise ParameterError("no method solves this model: " + "; ".join(reasons))


def solve(model: MixingModel | dict, theta=None, method: str = "auto", *, t=None,
          **options) -> MixingResult:
    """Solve the mixing model on the θ grid ``theta``.

    Parameters
    ----------
    model : MixingModel, DimensionalModel or dict
        The dimensionless parameters (a dict is passed to :class:`MixingModel`), or the
        physical ones (the result then also carries t [s], c0 and c1).
    theta : array_like
        Non-decreasing dimensionless times θ >= 0 (Eq. 22).
    t : array_like, optional
        Times in seconds instead of θ, for a :class:`~granmix.model.DimensionalModel`
        (see :func:`granmix.physical.solve_dimensional`).
    method : str or Solver
        ``"auto"`` (:func:`choose_method`), ``"analytic"`` (Eqs. 28-33),
        ``"moments"`` (Eqs. 23-27, 34-36), ``"qmom"``, ``"discrete"``, ``"kmc"`` or
        ``"reference"`` (the raw Eqs. 23-24 by solve_ivp), or a Solver class or instance.
    **options
        Options of the chosen method, as each solver declares them (``Solver.options``:
        default, kind, range and help); unknown options are refused.

    Returns
    -------
    MixingResult
    """
    if isinstance(model, DimensionalModel) or t is not None:
        from ..physical import solve_dimensional

        return solve_dimensional(model, theta, method, t=t, **options)
    if theta is None:
        raise ParameterError("give theta (dimensionless times), or t= in seconds with a "
                             "DimensionalModel")
    if isinstance(model, dict):
        model = MixingModel(**model)
    name = choose_method(model) if isinstance(method, str) and method == "auto" else method
    return get_solver(name).solve(model, theta, **options)


__all__ = ["METHODS", "AUTO_ORDER", "Solver", "solve", "get_solver", "choose_method",
           "check_theta", "theta_grid", "validate_options", "declared_options"]
