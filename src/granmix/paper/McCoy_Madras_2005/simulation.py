r"""A pure :func:`run`: every number of the reproduction of McCoy & Madras (2005).

:func:`run` reads the records of :mod:`.settings`, solves each curve with
:func:`granmix.solve`, measures Table 1 and checks the claims of the text
(:mod:`.claims`). It writes no file and draws nothing: :mod:`.figures` and :mod:`.report`
turn its :class:`PaperRun` into PNG/SVG figures, tables and the HTML report.

The validity horizon of every curve (the θ where the mean cluster size :math:`C^{avg}` falls
below one particle) is kept with it: past that point the continuous moment model describes
clusters lighter than one particle (NOTES.md), and the Table 1 laws are reached only there.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from ... import metrics
from ...errors import GranmixError, ParameterError
from ...result import MixingResult
from ...solvers import get_solver, solve
from . import claims as claims_mod
from . import settings as S
from .common import solve_quick


@dataclass(frozen=True)
class Curve:
    """One solved curve of a family: its legend label, its parameters and its
    :class:`~granmix.result.MixingResult` (the one result type; its fields and measures —
    ``theta``, ``C0``, ``C1``, ``Cavg_norm``, ``horizon``, ``stopped_at``, ``status``,
    ``message``, ``method`` — are read through the curve)."""

    label: str
    parameters: dict
    result: MixingResult

    def __getattr__(self, name):
        if name == "result":  # not yet set (unpickling)
            raise AttributeError(name)
        return getattr(self.result, name)

    def y(self, quantity: str) -> np.ndarray:
        """The values of ``quantity`` ("C0", "C1" or "Cavg_norm")."""
        return getattr(self, quantity)

    def value_at(self, quantity: str, theta: float) -> float:
        """``quantity`` at θ, interpolated linearly in (θ, ln y)."""
        y = self.y(quantity)
        keep = y > 0
        return float(np.exp(np.interp(theta, self.theta[keep], np.log(y[keep]))))


@dataclass
class FamilyRun:
    """The curves of one :class:`~.settings.Family`, or why it was skipped."""

    name: str
    curves: list[Curve] = field(default_factory=list)
    skipped: str | None = None


@dataclass
class Table1Row:
    """One cell of Table 1: the law and its measurement at the base parameters."""

    nu: float
    lam: float
    quantity: str
    kind: str
    theory: float
    measured: float
    law: str
    window: tuple[float, float]
    tolerance: float

    @property
    def error(self) -> float:
        """Absolute error for exponents, relative error for rates and limits."""
        if self.kind == "power":
            return abs(self.measured - self.theory)
        return abs(self.measured - self.theory) / abs(self.theory)

    @property
    def passed(self) -> bool:
        return self.error <= self.tolerance


@dataclass
class PaperRun:
    """Everything :func:`run` computed."""

    families: dict[str, FamilyRun]
    figures: tuple[str, ...]
    table1: list[Table1Row]
    claims: list[claims_mod.Claim]
    horizons: dict[str, float | None]

    def figure_skipped(self, key: str) -> str | None:
        """Why a figure cannot be drawn (one of its families was skipped), or None."""
        for fam in S.FIGURES[key].families:
            if self.families[fam].skipped:
                return self.families[fam].skipped
        return None

    def numbers(self) -> dict:
        """All computed numbers, JSON-ready (no timings): identical between two runs."""
        fams = {}
        for name, fr in self.families.items():
            fams[name] = {"skipped": fr.skipped, "curves": [
                {"label": c.label, "parameters": c.parameters, "method": c.method,
                 "horizon": c.horizon, "stopped_at": c.stopped_at, "status": c.status,
                 "points": int(c.theta.size),
                 "final": {q: float(c.y(q)[-1]) for q in ("C0", "C1", "Cavg_norm")}}
                for c in fr.curves]}
        return {
            "table1": [{"nu": r.nu, "lam": r.lam, "quantity": r.quantity, "kind": r.kind,
                        "theory": r.theory, "measured": r.measured, "law": r.law,
                        "window": list(r.window), "tolerance": r.tolerance,
                        "passed": r.passed} for r in self.table1],
            "claims": [c.to_dict() for c in self.claims],
            "horizons": self.horizons,
            "families": fams,
        }


def check_figures(figures: Iterable[str] | None) -> tuple[str, ...]:
    """The figure keys (all when None), or :class:`GranmixError` naming an unknown one."""
    keys = tuple(S.FIGURES) if figures is None else tuple(figures)
    for key in keys:
        if key not in S.FIGURES:
            raise GranmixError(f"invalid figure {key!r}: choose from {', '.join(S.FIGURES)}")
    if not keys:
        raise GranmixError("no figure selected")
    return keys


def family_grid(name: str, figures: Iterable[str]) -> np.ndarray:
    """Union of the θ grids of every panel that draws family ``name``."""
    grids = [p.grid() for key in figures for p in S.FIGURES[key].panels if p.family == name]
    return np.unique(np.concatenate(grids))


def solve_family(family: S.Family, theta: np.ndarray) -> FamilyRun:
    """Solve every curve of ``family`` on ``theta``.

    Curves that need the quadrature method of moments (non-integer ν or λ) are attempted;
    if that method is missing or fails, the family is returned ``skipped`` with the reason
    instead of stopping the whole reproduction.
    """
    out = FamilyRun(family.name)
    for curve in family.curves:
        method = family.method_for(curve)
        model = family.model(curve)
        if method != family.method:  # the extension: skipped only where it is not installed
            try:
                get_solver(method)
            except ParameterError as exc:
                out.skipped = f"method {method!r} unavailable: {exc}"
                out.curves = []
                return out
        res = solve_quick(model, theta, method=method)
        out.curves.append(Curve(label=family.label(curve), parameters=family.parameters(curve),
                                result=res))
    return out


def table1_grid() -> np.ndarray:
    """θ = 0, then geometric from ``theta_min`` to ``theta_max`` (:data:`.TABLE1_GRID`)."""
    g = S.TABLE1_GRID
    return np.concatenate([[0.0], np.geomspace(g["theta_min"], g["theta_max"], g["points"])])


def measure_table1(nu: float, lam: float):
    """Table 1's column (ν, λ), measured from the moment ODE solution at the base case.

    Returns the rows and the solution's validity horizon.
    """
    model = S.Family("table1", nu, lam).model({})
    res = solve(model, table1_grid(), method="moments")
    laws = metrics.table1(nu, lam, model)
    rows = []
    for quantity, law in laws.items():
        lo, hi = S.TABLE1_WINDOWS[law.kind]
        measured = metrics.measure_law(law, res.theta, getattr(res, quantity), lo, hi)
        rows.append(Table1Row(nu, lam, quantity, law.kind, float(law.value), measured,
                              law.text, (lo, hi), S.TABLE1_TOLERANCE[law.kind]))
    return rows, res.horizon


def run(figures: Iterable[str] | None = None, *, claims: bool = True,
        progress: Callable[[str], None] | None = None) -> PaperRun:
    """Compute every figure's curves, Table 1 and the checks of the paper's claims.

    Parameters
    ----------
    figures : iterable of str, optional
        Keys of :data:`.settings.FIGURES` (default: all, the λ = 2/3 extension included).
    claims : bool
        Also check the claims of the text (:mod:`.claims`).
    progress : callable, optional
        Called with a short step name after each step (``len(steps(...))`` calls).

    Returns
    -------
    PaperRun
        Pure data; nothing is written or drawn.
    """
    figures = check_figures(figures)
    S.check_solver_settings()
    tick = progress or (lambda step: None)
    fam_names = [f for key in figures for f in S.FIGURES[key].families]
    families = {}
    for name in dict.fromkeys(fam_names):
        families[name] = solve_family(S.FAMILIES[name], family_grid(name, figures))
        tick(name)
    rows: list[Table1Row] = []
    horizons: dict[str, float | None] = {}
    for nu, lam in S.TABLE1_CASES:
        r, h = measure_table1(nu, lam)
        rows.extend(r)
        horizons[f"nu={nu:g},lam={lam:g}"] = h
        tick(f"table1 nu={nu:g} lam={lam:g}")
    checked = []
    if claims:
        for check in claims_mod.CHECKS:
            checked.append(check())
            tick(check.__name__)
    return PaperRun(families, figures, rows, checked, horizons)


def steps(figures: Iterable[str] | None = None, *, claims: bool = True) -> int:
    """Number of progress steps of :func:`run` with the same arguments."""
    figures = check_figures(figures)
    n_fam = len(dict.fromkeys(f for key in figures for f in S.FIGURES[key].families))
    return n_fam + len(S.TABLE1_CASES) + (len(claims_mod.CHECKS) if claims else 0)
