"""Helpers shared by :mod:`.simulation` and :mod:`.claims`."""

from __future__ import annotations

from ...model import MixingModel
from ...solvers import choose_method, solve
from .settings import SOLVER_OPTIONS


def solve_quick(model: MixingModel, theta, method: str = "auto"):
    """:func:`granmix.solve` with the options of :data:`.settings.SOLVER_OPTIONS`.

    The figures and checks need only C0 and C1, to plotting accuracy.
    """
    name = choose_method(model) if method == "auto" else method
    return solve(model, theta, method=name, **SOLVER_OPTIONS.get(name, {}))
