"""Figures 2-6 of McCoy & Madras (2005), and the λ = 2/3 extension, from a :class:`PaperRun`.

Each panel draws the curves of one family (:data:`.settings.FAMILIES`) with the axes of its
:class:`~.settings.Panel` record; nothing here holds a parameter value. A dot on each curve
marks its validity horizon, where the mean cluster size :math:`C^{avg}` falls below one
particle; a cross marks where a solver stopped early. matplotlib is imported inside the
functions only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...plotting import LABELS, pyplot, save_figure, style
from ...plotting.palette import TEX, colors, format_value, scaled_axis
from . import settings as S

#: Short axis labels of the plotted quantities.
QUANTITY_LABELS = {"C0": LABELS["C0"], "C1": LABELS["C1"],
                   "Cavg_norm": r"normalized scale of segregation $C^{avg}/C^{avg}_0$"}


def panel_caption(panel: S.Panel) -> str:
    """What a panel shows, in words: quantity, family, axes."""
    fam = S.FAMILIES[panel.family]
    names = {"C0": "scaled cluster number C^(0)", "C1": "intensity of segregation C^(1)",
             "Cavg_norm": "normalized scale of segregation C^avg/C^avg_0"}
    varied = ", ".join(S.SYMBOLS[k] for k in fam.varied)
    return (f"({panel.letter}) {names[panel.quantity]} for {fam.describe_fixed()}, varying "
            f"{varied}; {panel.axes_text}, θ up to {panel.theta_max:g}")


def _colors(n: int):
    """Neighbouring curves in colours distinct in print (Okabe-Ito, not viridis)."""
    return colors(n)


def fixed_text(fam: S.Family) -> str:
    """The parameters a panel holds fixed, in the paper's symbols (ν, λ, N, α, β)."""
    p = {**S.BASE, "nu": fam.nu, "lam": fam.lam, **fam.fixed}
    order = ("nu", "lam", "daughters", "alpha", "beta")
    return ", ".join(f"${TEX[k]} = {format_value(k, p[k])}$" for k in order
                     if k in p and k not in fam.varied)


def draw_panel(ax, panel: S.Panel, family_run) -> bool:
    """Draw one panel's curves on ``ax``, with horizon dots and stop crosses.

    Returns True when a cross (a solver's early stop) was drawn.
    """
    crossed = False
    fam = S.FAMILIES[panel.family]
    several = len(fam.varied) > 1  # curves that coincide: tell them apart by dashes
    dashes = ["-", "--", "-.", ":", (0, (5, 1)), (0, (1, 2))]
    lo = panel.theta_min if panel.xscale == "log" else 0.0
    ymax, ymin = 0.0, np.inf
    for i, (curve, color) in enumerate(zip(family_run.curves, _colors(len(family_run.curves)),
                                           strict=True)):
        t, y = curve.theta, curve.y(panel.quantity)
        keep = (t >= lo) & (t <= panel.theta_max)
        if panel.yscale == "log":
            keep &= y > 0
        if panel.xscale == "log":
            keep &= t > 0
        if not np.any(keep):
            continue
        ls = dashes[i % len(dashes)] if several else "-"
        ax.plot(t[keep], y[keep], color=color, ls=ls, label=curve.label)
        ymax, ymin = max(ymax, float(y[keep].max())), min(ymin, float(y[keep].min()))
        h = curve.horizon
        if h is not None and lo < h <= panel.theta_max:
            if h <= t[keep][-1]:
                yh = curve.value_at(panel.quantity, h)
            elif curve.stopped_at is not None and h <= curve.stopped_at:
                yh = float(y[keep][-1])  # stopped at the horizon: mark the last row
            else:
                yh = None
            if yh is not None:
                ax.plot([h], [yh], "o", color=color, ms=4.5, mec="black", mew=0.5, zorder=5)
        if curve.stopped_at is not None and lo < curve.stopped_at <= panel.theta_max:
            ax.plot([t[keep][-1]], [y[keep][-1]], "x", color=color, ms=6, mew=1.5, zorder=5)
            crossed = True
    ax.set_xscale(panel.xscale)
    ax.set_yscale(panel.yscale)
    ax.set_xlim(lo if panel.xscale == "log" else 0.0, panel.theta_max)
    if panel.ylim is not None:
        ax.set_ylim(*panel.ylim)
    elif panel.yscale == "log" and ymax > 0:
        ax.set_ylim(max(ymin, ymax * 1e-12) / 2, ymax * 2)
    if panel.xscale == "linear":
        scaled_axis(ax, "x", panel.theta_max, LABELS["theta"])  # no detached "1e6" offset
    else:
        ax.set_xlabel(LABELS["theta"])
    ax.set_ylabel(QUANTITY_LABELS[panel.quantity])
    ax.set_title(f"({panel.letter})", loc="left", fontweight="bold")
    ax.set_title(fixed_text(fam), loc="right", fontsize=7.5)
    ax.legend(loc="best", ncol=1 if len(family_run.curves) <= 4 else 2)
    return crossed


def row_labels(spec: S.Figure) -> list[str] | None:
    """Labels of a figure's rows when each row is one family and the rows differ by fixed
    parameters (the λ = 2/3 extension: ν = 0 above, ν = 1 below); None otherwise."""
    cols = min(spec.columns, len(spec.panels))
    rows = [spec.panels[i:i + cols] for i in range(0, len(spec.panels), cols)]
    if len(rows) < 2 or any(len({p.family for p in r}) != 1 for r in rows):
        return None
    fams = [S.FAMILIES[r[0].family] for r in rows]
    params = [{**S.BASE, "nu": f.nu, "lam": f.lam, **f.fixed} for f in fams]
    differ = [k for k in ("nu", "lam", "daughters", "alpha", "beta")
              if len({p.get(k) for p in params}) > 1 and not any(k in f.varied for f in fams)]
    if not differ:
        return None
    return [", ".join(f"${TEX[k]} = {format_value(k, p[k])}$" for k in differ) for p in params]


def draw_figure(run, key: str):
    """The matplotlib figure of ``key`` in :data:`.settings.FIGURES`, from ``run``."""
    plt = pyplot()
    spec = S.FIGURES[key]
    n = len(spec.panels)
    cols = min(spec.columns, n)
    rows = -(-n // cols)
    labels = row_labels(spec)
    left = 0.75 + (0.3 if labels else 0.0)  # inches; room for the row labels
    with style():
        # fixed margins: a constrained layout would redraw every tick of the log axes
        fig, axes = plt.subplots(rows, cols, figsize=(4.1 * cols, 3.5 * rows), squeeze=False,
                                 gridspec_kw={"left": left / (4.1 * cols),
                                              "right": 1 - 0.3 / (4.1 * cols),
                                              "bottom": 0.5 / (3.5 * rows),
                                              "top": 1 - 0.8 / (3.5 * rows),
                                              "wspace": 0.32, "hspace": 0.3})
        crossed = False
        for ax, panel in zip(axes.flat, spec.panels, strict=False):
            crossed |= draw_panel(ax, panel, run.families[panel.family])
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        for r, text in enumerate(labels or ()):
            box = axes[r, 0].get_position()
            fig.text(0.12 / (4.1 * cols), (box.y0 + box.y1) / 2, text, rotation=90,
                     ha="left", va="center", fontsize=10, fontweight="bold")
        title = ("Figure " + spec.number if not spec.extension else
                 f"Extension {spec.number}") + " — McCoy & Madras (2005), recomputed by granmix"
        key_text = "●: the mean cluster size falls below one particle (validity horizon)"
        if crossed:
            key_text += ";  ×: the solver stopped (QMOM's horizon, see the report)"
        fig.suptitle(f"{title}\n{key_text}", fontsize=9.5)
    return fig


def save_figures(run, out_dir, dpi: int = 110, formats=("png", "svg"), tick=None) -> dict:
    """Draw and save every figure of ``run`` that can be drawn.

    Returns ``{key: {fmt: path}}``; a figure whose family was skipped is left out.
    ``tick(key)`` is called after each figure.
    """
    plt = pyplot()
    out = {}
    for key in run.figures:
        if run.figure_skipped(key):
            if tick:
                tick(key)
            continue
        with style():
            fig = draw_figure(run, key)
            try:
                out[key] = save_figure(fig, Path(out_dir) / key, formats=formats, dpi=dpi)
            finally:
                plt.close(fig)
        if tick:
            tick(key)
    return out
