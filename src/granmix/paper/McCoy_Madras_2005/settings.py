r"""The parameter data of McCoy & Madras (2005): figure families, Table 1 windows, typos.

Everything the reproduction computes is named here, as data, and nothing else in
:mod:`granmix.paper.McCoy_Madras_2005` holds a parameter value: :func:`.simulation.run`
solves what these records describe, :mod:`.figures` draws it and the tests reuse it.

* :data:`BASE` — the paper's base case (N = 2, α = 10, β = 0.05, :math:`C^{(0)}_0 = 10^{-4}`,
  :math:`C^{(1)}_0 = 1`; Eq. 25 and the text below it).
* :data:`FAMILIES` — one :class:`Family` per set of curves in a caption (Figs. 2-6), plus the
  λ = 2/3 families the paper could not solve (quadrature method of moments).
* :data:`FIGURES` — one :class:`Figure` per printed figure, its :class:`Panel` records
  naming the family, the plotted quantity, the axes and the θ range that shows the whole
  transition of every curve.
* :data:`TABLE1_WINDOWS` and :data:`TABLE1_TOLERANCE` — where and how closely the long-time
  laws of Table 1 are measured.
* :data:`TYPOS` — where the printed paper (as extracted) has typos, restated from the reading
  notes so that the report never reads files outside the package.

Notes
-----
Figs. 3c and 3d: the text says "α is small (=0.01)" for both, the captions say α = 0.001
(3c) and α = 0.01 (3d); the captions' values are used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ...model import MixingModel

#: Short name of the source, used in file names and the report title.
SOURCE = "McCoy_Madras_2005"
CITATION = ('B. J. McCoy and G. Madras, "Cluster Kinetics of Granular Mixing", '
            "AIChE J. 51:406-414 (2005)")

#: The base parameters of the paper's computations (Eq. 25, Figs. 2-6, Table 1).
BASE = MappingProxyType({"alpha": 10.0, "beta": 0.05, "daughters": 2, "c00": 1e-4,
                         "c10": 1.0})

#: The β values of Figs. 2, 3a, 5 and 6.
BETAS = (0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25)

#: Parameter symbols for legends and tables.
SYMBOLS = MappingProxyType({"alpha": "α", "beta": "β", "daughters": "N", "nu": "ν",
                            "lam": "λ", "c00": "C0_0", "c10": "C1_0"})
TEX_SYMBOLS = MappingProxyType({"alpha": r"\alpha", "beta": r"\beta", "daughters": "N",
                                "nu": r"\nu", "lam": r"\lambda"})


def format_value(name: str, value) -> str:
    """A parameter value as printed in the legends: 2/3 for λ = 0.6667, else ``%g``."""
    if name in ("lam", "nu") and abs(value - 2.0 / 3.0) < 1e-12:
        return "2/3"
    return f"{value:g}"


@dataclass(frozen=True)
class Family:
    """A set of curves: fixed parameters plus one override dict per curve.

    Parameters
    ----------
    name : str
        Key in :data:`FAMILIES`.
    nu, lam : float
        Mass exponents ν and λ shared by the curves (a curve may override them).
    fixed : dict
        Parameters shared by every curve (on top of :data:`BASE`).
    curves : tuple of dict
        One dict of parameter overrides per curve, in legend order.
    method : str
        Solver method of :func:`granmix.solve` for the integer cases.
    fractional_method : str
        Method for curves with a non-integer exponent (the quadrature method of moments).
    note : str
        What the family shows, for the report.
    """

    name: str
    nu: float
    lam: float
    fixed: dict = field(default_factory=dict)
    curves: tuple = ()
    method: str = "auto"
    fractional_method: str = "qmom"
    note: str = ""

    def parameters(self, curve: dict) -> dict:
        """All model parameters of one curve."""
        return {**BASE, "nu": self.nu, "lam": self.lam, **self.fixed, **curve}

    def model(self, curve: dict) -> MixingModel:
        """The :class:`~granmix.model.MixingModel` of one curve."""
        return MixingModel(**self.parameters(curve))

    def method_for(self, curve: dict) -> str:
        """The solver method of one curve."""
        return self.method if self.model(curve).is_integer_case() else self.fractional_method

    @property
    def varied(self) -> tuple[str, ...]:
        """Names of the parameters that differ between curves, in first-seen order."""
        names: list[str] = []
        for c in self.curves:
            for k in c:
                if k not in names:
                    names.append(k)
        return tuple(names)

    def label(self, curve: dict, tex: bool = True) -> str:
        """Legend text of one curve, e.g. ``β = 0.05`` (or ``N = 4, α = 1000``)."""
        sym = TEX_SYMBOLS if tex else SYMBOLS
        parts = []
        for k, v in curve.items():
            s = sym.get(k, k)
            parts.append(f"${s} = {format_value(k, v)}$" if tex else f"{s} = {format_value(k, v)}")
        return ", ".join(parts) if parts else "base case"

    def describe_fixed(self) -> str:
        """The fixed parameters in the paper's notation, for captions and the report."""
        p = {**BASE, "nu": self.nu, "lam": self.lam, **self.fixed}
        for k in self.varied:
            p.pop(k, None)
        order = ("nu", "lam", "daughters", "alpha", "beta", "c00", "c10")
        return ", ".join(f"{SYMBOLS[k]} = {format_value(k, p[k])}" for k in order if k in p)


@dataclass(frozen=True)
class Panel:
    """One panel: a family's curves of one quantity against θ.

    Parameters
    ----------
    letter : str
        Panel letter in the paper ("a", "b", ...).
    family : str
        Key of the :class:`Family` in :data:`FAMILIES`.
    quantity : {"C0", "C1", "Cavg_norm"}
        :math:`C^{(0)}`, :math:`C^{(1)}` or :math:`C^{avg}/C^{avg}_0`.
    xscale, yscale : {"linear", "log"}
        Axis scales.
    theta_max : float
        Last θ shown. ``theta_min`` is the first positive θ of a log axis (a linear axis
        starts at 0).
    ylim : tuple or None
        y-axis limits (None: automatic).
    points : int
        Grid points of the panel's θ range.
    """

    letter: str
    family: str
    quantity: str
    xscale: str
    yscale: str
    theta_max: float
    theta_min: float = 0.0
    ylim: tuple | None = None
    points: int = 400

    def grid(self) -> np.ndarray:
        """The θ values at which the panel's curves are drawn (θ = 0 included)."""
        if self.xscale == "log":
            return np.concatenate([[0.0], np.geomspace(self.theta_min, self.theta_max,
                                                       self.points)])
        return np.linspace(0.0, self.theta_max, self.points + 1)

    @property
    def axes_text(self) -> str:
        """'log-log', 'semilogarithmic (log y)' or 'linear', for captions."""
        if self.xscale == "log" and self.yscale == "log":
            return "log-log axes"
        if self.yscale == "log":
            return "semilogarithmic axes (linear θ, log y)"
        if self.xscale == "log":
            return "log θ, linear y"
        return "linear axes"


@dataclass(frozen=True)
class Figure:
    """A printed figure: its number, the paper's caption and its panels."""

    key: str
    number: str
    caption: str
    panels: tuple[Panel, ...]
    columns: int = 3
    extension: bool = False  # True for figures beyond the paper (λ = 2/3)

    @property
    def families(self) -> tuple[str, ...]:
        out: list[str] = []
        for p in self.panels:
            if p.family not in out:
                out.append(p.family)
        return tuple(out)


def _vary(name: str, values) -> tuple:
    return tuple({name: v} for v in values)


#: The curve families of the captions of Figs. 2-6, and the λ = 2/3 extension.
FAMILIES: MappingProxyType = MappingProxyType({f.name: f for f in (
    Family("fig2", 0.0, 0.0, {"alpha": 10.0, "daughters": 2}, _vary("beta", BETAS),
           note="ν = λ = 0, Eqs. 30 and 32"),
    Family("fig3a", 0.0, 0.0, {"alpha": 1000.0, "daughters": 2}, _vary("beta", BETAS),
           note="ν = λ = 0, large α"),
    Family("fig3b", 0.0, 0.0, {"alpha": 10.0, "beta": 0.05},
           _vary("daughters", (2, 3, 4, 6, 8, 10)), note="ν = λ = 0, varying N"),
    Family("fig3c", 0.0, 0.0, {"alpha": 0.001, "beta": 1.0},
           _vary("daughters", (5, 10, 15, 20, 25, 30)),
           note="ν = λ = 0, dry particles: small α (caption's 0.001), varying N"),
    Family("fig3d", 0.0, 0.0, {"alpha": 0.01, "daughters": 20},
           _vary("beta", (10.0, 20.0, 30.0, 40.0, 50.0)),
           note="ν = λ = 0, dry particles: small α (0.01), large β"),
    Family("fig4a", 0.0, 1.0, {"alpha": 10.0, "daughters": 2},
           _vary("beta", (0.01, 0.05, 0.1, 0.15, 0.2, 0.25)), note="ν = 0, λ = 1"),
    Family("fig4b", 0.0, 1.0, {},
           ({"beta": 0.01}, {"beta": 0.25}, {"alpha": 1000.0}, {"alpha": 0.01},
            {"daughters": 10}, {"nu": 1.0, "beta": 0.25}),
           note="λ = 1: C1 = 1/(1+θ) (Eq. 28) whatever α, β, N and ν"),
    Family("fig5", 1.0, 0.0, {"alpha": 10.0, "daughters": 2}, _vary("beta", BETAS),
           note="ν = 1, λ = 0, Eqs. 35-36"),
    Family("fig6", 1.0, 1.0, {"alpha": 10.0, "daughters": 2}, _vary("beta", BETAS),
           note="ν = λ = 1, Eq. 34"),
    Family("lam23_nu0", 0.0, 0.0, {}, _vary("lam", (0.0, 2.0 / 3.0, 1.0)),
           note="ν = 0, λ = 0, 2/3, 1 at the base parameters (λ = 2/3 by QMOM)"),
    Family("lam23_nu1", 1.0, 0.0, {}, _vary("lam", (0.0, 2.0 / 3.0, 1.0)),
           note="ν = 1, λ = 0, 2/3, 1 at the base parameters (λ = 2/3 by QMOM)"),
)})

_LOGLOG = {"xscale": "log", "yscale": "log"}
_SEMILOG = {"xscale": "linear", "yscale": "log"}

#: The figures, panel by panel; θ ranges chosen to show each family's whole transition.
FIGURES: MappingProxyType = MappingProxyType({f.key: f for f in (
    Figure("fig2", "2",
           "For ν = λ = 0, the time evolution of (a) scaled cluster number concentration; "
           "(b) normalized scale of segregation; (c) intensity of segregation for β = 0.01, "
           "0.02, 0.05, 0.1, 0.15, 0.2 and 0.25. The other parameters are N = 2 and α = 10.",
           (Panel("a", "fig2", "C0", **_SEMILOG, theta_max=1000.0),
            Panel("b", "fig2", "Cavg_norm", **_SEMILOG, theta_max=2000.0, ylim=(1e-6, 1.5)),
            Panel("c", "fig2", "C1", **_SEMILOG, theta_max=5000.0, ylim=(1e-6, 1.5)))),
    Figure("fig3", "3",
           "For ν = λ = 0, the time dependency of the intensity of segregation for "
           "(a) α = 1000 and β = 0.01-0.25 with N = 2; (b) α = 10, β = 0.05 and N = 2, 3, "
           "4, 6, 8, 10; (c) α = 0.001, β = 1 and N = 5-30; (d) α = 0.01, N = 20 and "
           "β = 10-50.",
           (Panel("a", "fig3a", "C1", **_SEMILOG, theta_max=1.5e6, ylim=(1e-6, 1.5)),
            Panel("b", "fig3b", "C1", **_SEMILOG, theta_max=3000.0, ylim=(1e-6, 1.5)),
            Panel("c", "fig3c", "C1", **_SEMILOG, theta_max=3.5, ylim=(1e-6, 1.5)),
            Panel("d", "fig3d", "C1", **_SEMILOG, theta_max=0.1, ylim=(1e-6, 1.5))),
           columns=2),
    Figure("fig4", "4",
           "For ν = 0 and λ = 1, the time dependency of (a) normalized scale of segregation "
           "for β = 0.01-0.25; (b) intensity of segregation (independent of α, β and N). "
           "The other parameters are N = 2 and α = 10.",
           (Panel("a", "fig4a", "Cavg_norm", **_LOGLOG, theta_min=1e-2, theta_max=1e5),
            Panel("b", "fig4b", "C1", **_LOGLOG, theta_min=1e-2, theta_max=1e5)),
           columns=2),
    Figure("fig5", "5",
           "For ν = 1 and λ = 0, the evolution of (a) scaled cluster number concentration; "
           "(b) normalized scale of segregation; (c) intensity of segregation for "
           "β = 0.01-0.25, N = 2 and α = 10.",
           (Panel("a", "fig5", "C0", **_LOGLOG, theta_min=1e-4, theta_max=1e5),
            Panel("b", "fig5", "Cavg_norm", **_LOGLOG, theta_min=1e-4, theta_max=1e5),
            Panel("c", "fig5", "C1", **_LOGLOG, theta_min=1e-1, theta_max=1e5))),
    Figure("fig6", "6",
           "For ν = λ = 1, the time evolution of (a) scaled cluster number concentration and "
           "(b) normalized scale of segregation for β = 0.01-0.25. The other parameters are "
           "N = 2 and α = 10.",
           (Panel("a", "fig6", "C0", **_LOGLOG, theta_min=1e-4, theta_max=1e5),
            Panel("b", "fig6", "Cavg_norm", **_LOGLOG, theta_min=1e-4, theta_max=1e5)),
           columns=2),
    Figure("fig_lam23", "E1",
           "Beyond the paper: λ = 2/3 (detachment at the cluster surface), which the paper "
           "names but cannot solve, beside λ = 0 and λ = 1, for ν = 0 (top) and ν = 1 "
           "(bottom), at N = 2, α = 10, β = 0.05. λ = 2/3 by the quadrature method of moments.",
           (Panel("a", "lam23_nu0", "C0", **_LOGLOG, theta_min=1e-4, theta_max=1e4),
            Panel("b", "lam23_nu0", "Cavg_norm", **_LOGLOG, theta_min=1e-4, theta_max=1e4),
            Panel("c", "lam23_nu0", "C1", **_LOGLOG, theta_min=1e-4, theta_max=1e4),
            Panel("d", "lam23_nu1", "C0", **_LOGLOG, theta_min=1e-4, theta_max=1e4),
            Panel("e", "lam23_nu1", "Cavg_norm", **_LOGLOG, theta_min=1e-4, theta_max=1e4),
            Panel("f", "lam23_nu1", "C1", **_LOGLOG, theta_min=1e-4, theta_max=1e4)),
           extension=True),
)})

#: Solver options of the figures and the claim checks, by method: plots and slopes need
#: rtol 1e-10, not the moment solver's default 3e-14 (4x fewer steps), and only C0 and C1
#: (no C2 from the closed forms). Table 1 uses each solver's defaults.
SOLVER_OPTIONS = MappingProxyType({"moments": {"rtol": 1e-10, "atol": 1e-10},
                                   "analytic": {"second_moment": False}})


def check_solver_settings() -> None:
    """Check every family's methods and :data:`SOLVER_OPTIONS` against the solvers'
    declarations (:func:`granmix.solvers.validate_options`): a bad name or value is a
    :class:`~granmix.errors.ParameterError` before any curve is solved."""
    from ...solvers import validate_options

    for family in FAMILIES.values():
        validate_options((family.method, family.fractional_method))
    for method, options in SOLVER_OPTIONS.items():
        validate_options(method, options)

# --- Table 1 ----------------------------------------------------------------------------
#: The (ν, λ) cases of Table 1, in the paper's column order.
TABLE1_CASES = ((0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0))

#: θ windows of the measurement, per law kind. The laws hold only far past the validity
#: horizon: the local slope of C1 for ν = 1, λ = 0 is still -1.95 at θ = 1e3.
#: Exponentials underflow past 1e5 (C1 ~ e^{-0.005 θ}).
TABLE1_WINDOWS = MappingProxyType({"power": (1e4, 1e6), "exp_rate": (1e4, 1e5),
                                   "limit": (1e4, 1e6)})

#: Agreement required: absolute for exponents, relative for rates and limits.
#: What the moment ODEs show over the windows: power-law exponents to 8.7e-4 (absolute; the
#: laws are approached algebraically), rates and limits to rounding (4e-16 relative).
TABLE1_TOLERANCE = MappingProxyType({"power": 1e-3, "exp_rate": 1e-12, "limit": 1e-12})

#: Grid of the Table 1 solutions: θ = 0, then geometric from 1e-3 to 1e6.
TABLE1_GRID = MappingProxyType({"theta_min": 1e-3, "theta_max": 1e6, "points": 1201})

# --- claims of the text -----------------------------------------------------------------
#: Parameter sets of the checks of the paper's text (see :mod:`.claims`).
CLAIMS = MappingProxyType({
    # Fig. 5a: maximum of C0 with power laws on both sides; slopes measured one to two
    # decades before the maximum and in the Table 1 window after it.
    "fig5a_maximum": {"family": "fig5", "before": (1e-2, 1e-1), "after": (1e4, 1e6),
                      "rise_tolerance": 0.1, "tolerance": 0.02},
    # Fig. 5c: slope -2 over the last decade of the panel.
    "fig5c_slope": {"family": "fig5", "window": (1e4, 1e5), "tolerance": 0.02,
                    "also_at": 1e3},
    # lambda = 1: C1 = 1/(1+theta) whatever alpha, beta, N (and nu).
    "lambda1_independent": {"alpha": (0.01, 1000.0), "beta": (0.01, 10.0),
                            "daughters": (2, 10), "nu": (0.0, 1.0), "theta_max": 1e5,
                            "tolerance": 1e-8},
    # Transition from exponential to power law: theta_t = the time after which the local
    # log-log slope stays within `band` of the Table 1 exponent; its motion with beta, N and
    # alpha (paper: decreasing beta or N, or increasing alpha, increases it).
    "transition": {"cases": ((1.0, 0.0, "C1"), (0.0, 1.0, "Cavg_norm"),
                             (1.0, 1.0, "Cavg_norm")),
                   "beta": (0.01, 0.05, 0.25), "daughters": (2, 4, 10),
                   "alpha": (1.0, 10.0, 100.0), "band": 0.05,
                   "chi_exponential": 0.5, "chi_power": 0.1,
                   "theta_min": 1e-3, "theta_max": 1e6, "points": 1001},
    # Eq. 37: C0_f = (N-1) beta / alpha for nu = 0.
    "final_cluster_number": {"family": "fig2", "extra": ({"daughters": 10, "beta": 0.2},
                                                         {"alpha": 1000.0, "beta": 0.25}),
                             "theta": 1e5, "tolerance": 1e-9},
    # Michaels and Puzinauskas: powers between -0.7 and -1.2, against C1 ~ theta^-1 (lam = 1).
    "michaels_puzinauskas": {"range": (-1.2, -0.7), "windows": ((10.0, 1e3), (1e4, 1e6)),
                             "nu": (0.0, 1.0)},
})

# --- typos of the printed paper ---------------------------------------------------------
#: (where, printed, corrected, reason). Restated from the reading notes and checked here.
TYPOS = (
    ("Eq. 5a", "… / x at the end; Γ(q)/Γ(qN−q) in the denominator",
     "/ x′, and the product Γ(q)·Γ(qN−q)",
     "only then ∫Ω dx = N and ∫xΩ dx = x′ (granmix.kernels, tested)"),
    ("Eq. 9 (text below)", "last term N κ_b (xN)^ν c(x, t) for N equal fragments",
     "N² κ_b (Nx)^ν c(Nx, t)",
     "∫ κ_b x′^ν c(x′) N δ(x − x′/N) dx′ = N² κ_b (Nx)^ν c(Nx); conserves mass"),
    ("Eq. 10", "κ_ρ", "κ_g", "attachment coefficient"),
    ("Eq. 11", "d/dθ on the left", "d/dt", "the equation is dimensional"),
    ("Eq. 17", "k_c", "k_a", "aggregation coefficient"),
    ("Eq. 21", "m_f = κ_a/κ_g", "m_f = κ_d/κ_g", "Eq. 20, detachment balances attachment"),
    ("Eq. 22", "α = k_d m_f/κ_d x_m^λ = k_d/κ_o x_m^λ", "α = k_a m_f/(κ_d x_m^λ) = k_a/(κ_g x_m^λ)",
     "dividing Eq. 17 by κ_d x_m^λ m_f"),
    ("Eq. 22", "β = κ_b/κ_d x_m^{λ+ν}", "β = κ_b x_m^{ν−λ}/κ_d",
     "units: κ_b is 1/(time·mass^ν), κ_d is 1/(time·mass^λ)"),
    ("Eq. 24", "d[S + C_0^(1)]/dθ = 0", "d[S + C^(1)]/dθ = 0", "the mass balance, Eq. 26"),
    ("Eq. 38", "c^(0)(t) = C^(0)(θ) κ_d/κ_a", "c^(0)(t) = C^(0)(θ) m_f = C^(0)(θ) κ_d/κ_g",
     "C^(0) = c^(0)/m_f (Eq. 22)"),
    ("Table 1 title", "“scaled number concentration or intensity of segregation C^(1)”",
     "C^(1) is the scaled mass concentration", "Eq. 22"),
    ("Figs. 3c, 3d", "text: “α is small (=0.01)” for both", "captions: α = 0.001 (3c), 0.01 (3d)",
     "the captions' values are used"),
    ("after Eq. 30", "C^avg(θ) = 1/[(1+θ)C^(0)(θ)] in the ν = 0 paragraph",
     "holds for λ = 1 only (C^(1) = 1/(1+θ), Eq. 28)", "for λ = 0, C^(1) is Eq. 32"),
)
