"""Figure of a fit: data, each candidate's fitted curve and the baseline, and residuals."""

from __future__ import annotations

import numpy as np

from . import pyplot

#: Panel titles: what is plotted, which for S is the intensity 1 - S.
TITLES = {"S": "1 - S (intensity, from S)", "intensity": "intensity C1",
          "scale": "scale of segregation", "clusters": "cluster number C0"}

YLABELS = {
    "S": r"intensity of segregation $1 - S$",
    "intensity": r"intensity of segregation $C^{(1)}$",
    "scale": r"scale of segregation $C^{avg}/C^{avg}_0$",
    "clusters": r"scaled cluster number $C^{(0)}$",
}


def write_figure(fig, path):
    """Write ``fig`` to ``path`` atomically (format from the extension) and return it; with
    ``path`` None, only return it. A written figure is closed in pyplot, so pyplot keeps no
    reference; the caller still gets the Figure."""
    if path is None:
        return fig
    from ..io import atomic_path

    suffix = check_plot_path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=suffix, dpi=150)
    pyplot().close(fig)
    return fig


def check_plot_path(path) -> str:
    """The figure format of ``path`` from its extension, or GranmixError if unsupported."""
    from matplotlib.backend_bases import FigureCanvasBase

    from ..errors import GranmixError

    text = str(path)
    suffix = text.rsplit(".", 1)[-1].lower() if "." in text.rsplit("/", 1)[-1] else ""
    formats = FigureCanvasBase.get_supported_filetypes()
    if suffix not in formats:
        raise GranmixError(f"cannot write the figure {text}: give an extension among "
                           f"{', '.join(sorted(formats))}")
    return suffix


def time_label(series) -> str:
    """The time axis' label with its unit: the metadata's ``time_unit`` where the series has
    one (``granmix particles`` writes it), else the column's name alone, said to be as given."""
    unit = (getattr(series, "metadata", None) or {}).get("time_unit")
    unit = f"[{unit}]" if unit else "(units of the data)"
    return f"time {series.time_column} {unit}"


def series_and_fits(ax, t, y, curves=(), *, sigma=None, color="0.25", label="data",
                    ms: float = 3.0, alpha: float = 1.0):
    """Draw one measured series and its fitted curves on the axis ``ax``: the panel that
    :func:`plot_fit` draws per quantity and ``granmix compare``'s figure per series.

    ``t``, ``y``: the measured points (± ``sigma`` as error bars where given), in ``color``
    with the legend entry ``label`` (None: none); ``curves``: ``(t, y, style)`` per fitted
    curve, ``style`` the keyword arguments of ``ax.plot`` (colour, line style, width, label).
    """
    if sigma is not None:
        ax.errorbar(t, y, yerr=sigma, fmt="o", ms=ms, color=color, elinewidth=0.6,
                    alpha=alpha, label=label, zorder=5)
    else:
        ax.plot(t, y, "o", ms=ms, color=color, alpha=alpha, label=label, zorder=5)
    for tt, yy, style in curves:
        ax.plot(tt, yy, **style)


def plot_fit(report, path=None, *, figsize=None):
    """Plot a :class:`~granmix.fit.FitReport`: one column per quantity, fits above, residuals
    below.

    Data are drawn as the fitted variable z (1 − S for S) against log time: on a linear axis
    for the default (linear) objective, with ±σ bars where σ is given; on a log axis for the
    log objective, censored points as open down-triangles at their upper limit. Each
    candidate's curve is labelled with its ΔQAIC, the best one drawn thickest; the exponential
    baselines are dashed. Residuals are the weighted residuals the fit minimised.

    Parameters
    ----------
    report : FitReport
    path : path-like, optional
        Save the figure there (atomically) and close it; otherwise return it.
    """
    plt = pyplot()
    from matplotlib.ticker import NullFormatter

    series = report.series
    q_n = len(series.channels)
    fig, axes = plt.subplots(2, q_n, figsize=figsize or (4.8 * q_n, 5.6), sharex="col",
                             squeeze=False, gridspec_kw={"height_ratios": [3, 1.3]},
                             constrained_layout=True)
    t = series.t
    pos = t > 0
    order = sorted(report.cases, key=lambda c: c.criteria.aic)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    grid, curves = report.curves()
    for j, ch in enumerate(series.channels):
        ax, axr = axes[0, j], axes[1, j]
        linear = series.objective == "linear"
        ok = pos & ~series.censored_mask(ch)
        lines = []
        for i, c in enumerate(order):
            col = colors[i % len(colors)]
            best = c is report.best
            if c.label in curves:
                tt, z = grid, curves[c.label][ch.quantity]
            else:  # the solver failed on the dense grid: the data times will do
                tt, z = t, c.z[ch.quantity]
            keep = (tt > 0) & ((z > 0) | linear)
            lines.append((tt[keep], z[keep], {
                "ls": "-", "lw": 2.2 if best else 1.2, "color": col,
                "label": f"{c.label} (dQAIC {report.delta_aic(c):.3g})" + (" best" if best
                                                                        else "")}))
            axr.plot(t[pos], c.residuals[ch.quantity][pos], "-" if best else ":", lw=1.0,
                     color=col, marker=".", ms=2.5 if best else 0)
        for b, style in zip(report.baselines, ("--", ":"), strict=False):
            if b.label not in curves:
                continue
            zb = curves[b.label][ch.quantity]
            keep = (zb > 0) | linear
            best = " best" if b is report.best else ""
            lines.append((grid[keep], zb[keep], {
                "ls": style, "lw": 1.2, "color": "0.5",
                "label": f"{b.label} (dQAIC {report.delta_aic(b):.3g}){best}"}))
        sigma = ch.sigma[ok] if linear and ch.sigma is not None else None
        series_and_fits(ax, t[ok], ch.z[ok], lines, sigma=sigma,
                        label="data ± sigma" if sigma is not None else "data",
                        ms=3.0 if sigma is not None else 3.5)
        cen = pos & series.censored_mask(ch)
        if np.any(cen):
            ax.plot(t[cen], ch.limit[cen], "v", ms=4.5, mfc="none", color="0.25",
                    label="censored (upper limit)", zorder=5)
        ax.set_xscale("log")
        ax.set_yscale("linear" if linear else "log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel(YLABELS[ch.quantity])
        title = TITLES.get(ch.quantity, ch.quantity)
        if ch.column != ch.quantity:
            title += f" (column {ch.column})"
        ax.set_title(title, fontsize="medium")
        axr.axhline(0.0, color="0.6", lw=0.8)
        axr.set_xscale("log")
        axr.xaxis.set_minor_formatter(NullFormatter())
        axr.set_xlabel(time_label(series))
        axr.set_ylabel(("(model - data)" if linear else "residual of ln z")
                       + (" / sigma" if series.has_sigma else " / s"))
        if j == 0:
            ax.legend(fontsize="x-small", loc="lower left")
    fig.suptitle(f"{series.source}: best {report.best.label}", fontsize="medium")
    return write_figure(fig, path)
