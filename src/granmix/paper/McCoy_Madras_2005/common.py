"""Helpers shared by :mod:`.simulation` and :mod:`.claims`."""

from __future__ import annotations

from ...model import MixingModel
from ...solvers import choose_method, solve


def solve_quick(model: MixingModel, theta, method: str = "auto"):
    """:func:`granmix.solve` without the second moment where that is optional (closed forms).

    The figures and checks need only C0 and C1.
    """
    name = choose_method(model) if method == "auto" else method
    options = {"second_moment": False} if name == "analytic" else {}
    return solve(model, theta, method=name, **options)
