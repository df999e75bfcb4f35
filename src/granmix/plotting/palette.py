"""Colours and labels shared by granmix's figures.

:data:`PALETTE` is the Okabe-Ito palette (Okabe & Ito 2008, "Color Universal Design"): eight
colours that stay distinct for the common colour-vision deficiencies and in greyscale print,
unlike neighbouring samples of a sequential map such as viridis. Families of more than eight
curves cycle through it with a different line style per cycle.
"""

from __future__ import annotations

import math

#: Okabe-Ito, ordered so that neighbours differ most in lightness (black first).
PALETTE = ("#000000", "#E69F00", "#0072B2", "#009E73", "#CC79A7", "#56B4E9", "#D55E00",
           "#F0E442")

#: Line styles for the cycles of :data:`PALETTE` beyond its eight colours.
CYCLE_STYLES = ("-", "--", "-.", ":")

#: The paper's symbols of the model's fields, as matplotlib mathtext.
TEX = {"nu": r"\nu", "lam": r"\lambda", "alpha": r"\alpha", "beta": r"\beta",
       "daughters": "N", "q": "q", "c00": "C^{(0)}_0", "c10": "C^{(1)}_0"}


def colors(n: int) -> list[str]:
    """``n`` colours of :data:`PALETTE`, neighbours distinct (cycling past eight)."""
    return [PALETTE[i % len(PALETTE)] for i in range(max(n, 1))]


def line_style(i: int) -> str:
    """The line style of curve ``i`` (solid for the first eight, then dashed, ...)."""
    return CYCLE_STYLES[(i // len(PALETTE)) % len(CYCLE_STYLES)]


def format_value(name: str, value) -> str:
    """A parameter as printed in titles: 2/3 for ν or λ = 0.6667, else ``%g``."""
    if name in ("nu", "lam") and abs(float(value) - 2.0 / 3.0) < 1e-3:
        return "2/3"
    return f"{value:g}"


def model_title(model, names=("nu", "lam", "alpha", "beta", "daughters")) -> str:
    r"""The model's parameters in the paper's symbols, e.g. ``$\nu = 0$, $\lambda = 0$, ...``."""
    return parameters_title({name: getattr(model, name) for name in names}, names=names)


def parameters_title(values: dict, skip=(),
                     names=("nu", "lam", "alpha", "beta", "daughters", "c00")) -> str:
    r"""Parameters by field name (``values``, those of ``names`` not in ``skip``) in the
    paper's symbols, e.g. the fixed ones of a map: ``$\nu = 0$, ..., $C^{(0)}_0 = 0.0001$``."""
    return ", ".join(f"${TEX.get(name, name)} = {format_value(name, values[name])}$"
                     for name in names if name in values and name not in skip)


def scaled_axis(ax, axis: str, vmax: float, label: str) -> None:
    """Label a linear axis reaching ``vmax`` >= 1e4 in units of a power of ten.

    Replaces matplotlib's detached offset text ("1e6" at the axis end) by a scale in the
    label itself: "θ (×10⁶)" with ticks 0, 0.2, ...
    """
    from matplotlib.ticker import FuncFormatter

    target = ax.xaxis if axis == "x" else ax.yaxis
    setter = ax.set_xlabel if axis == "x" else ax.set_ylabel
    if not (vmax >= 1e4 and math.isfinite(vmax)):
        setter(label)
        return
    k = int(math.floor(math.log10(vmax)))
    target.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v / 10 ** k:g}"))
    setter(rf"{label} ($\times 10^{{{k}}}$)")
