"""Figures. matplotlib is imported only in this package and in :mod:`granmix.paper`.

The shared style and result plot live here; each feature keeps its figures in a module of
its own (``plotting.distribution``, ``plotting.fit``, ``plotting.particles``).
"""

from __future__ import annotations

LABELS = {
    "theta": r"dimensionless time $\theta$",
    "C0": r"scaled cluster number $C^{(0)}$",
    "C1": r"intensity of segregation $C^{(1)}$",
    "S": r"mixing effectiveness $S$",
    "Cavg": r"scale of segregation $C^{avg}$",
    "Cavg_norm": r"normalized scale of segregation $C^{avg}/C^{avg}_0$",
}


#: Shared rc settings of granmix's figures (sizes in points).
STYLE = {
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "legend.fontsize": 7.5,
    "legend.frameon": False,
    "lines.linewidth": 1.4,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "svg.hashsalt": "granmix",  # stable SVG ids: two runs give the same file
    "svg.fonttype": "none",  # text as text: smaller, faster SVG files
}


def style():
    """A context manager applying :data:`STYLE` (``with style(): ...``)."""
    import matplotlib

    return matplotlib.rc_context(STYLE)


def save_figure(fig, stem, formats=("png", "svg"), dpi: int = 110) -> dict:
    """Save ``fig`` as ``stem.<fmt>`` for each format, atomically and reproducibly.

    Dates are left out of the files' metadata, so two runs write identical files.
    Returns ``{fmt: path}``.
    """
    from pathlib import Path

    from ..io import atomic_path

    out = {}
    for fmt in formats:
        path = Path(f"{stem}.{fmt}")
        meta = {"Date": None} if fmt in ("svg", "pdf") else {"Software": None}
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, metadata=meta)
        out[fmt] = path
    return out


def pyplot():
    """matplotlib.pyplot with a non-interactive backend (in a Jupyter kernel: its own, so
    that figures show in the notebook)."""
    import sys

    import matplotlib

    if "ipykernel" not in sys.modules:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_result(result, axes=None, label=None, quantities=("C0", "Cavg_norm", "C1")):
    """Plot quantities of a :class:`~granmix.result.MixingResult` against θ on log axes.

    A dot marks the validity horizon (mean cluster size below one particle). A figure made
    here states the model's parameters and the method in its title, and what the dot means.
    Returns the matplotlib Figure (its panels are ``fig.axes``).
    """
    plt = pyplot()
    if axes is None:
        fig, axes = plt.subplots(1, len(quantities), figsize=(4.2 * len(quantities), 3.6),
                                 constrained_layout=True)
        fig.suptitle(result_title(result), fontsize=9)
    axes = list(axes) if hasattr(axes, "__len__") else [axes]
    theta = result.theta
    pos = theta > 0
    cols = result.columns()
    for ax, q in zip(axes, quantities, strict=False):
        y = cols[q]
        keep = pos & (y > 0)
        (line,) = ax.loglog(theta[keep], y[keep], label=label)
        if result.horizon is not None and result.horizon > 0:
            import numpy as np

            yh = np.interp(np.log(result.horizon), np.log(theta[keep]), np.log(y[keep]))
            ax.plot([result.horizon], [np.exp(yh)], "o", color=line.get_color(), ms=4)
        ax.set_xlabel(LABELS["theta"])
        ax.set_ylabel(LABELS.get(q, q))
    if label is not None:
        axes[0].legend(fontsize="small")
    return axes[0].figure


def result_title(result) -> str:
    """The title of a result's own figure: method, parameters in the paper's symbols, C^avg_0,
    and what the dot marks (where the result has a validity horizon)."""
    from .palette import model_title

    text = (f"{result.method}: {model_title(result.model)}, "
            f"$C^{{avg}}_0 = {result.model.cavg0:g}$")
    if result.horizon is not None and result.horizon > 0:
        text += (f"\n●: the validity horizon, θ = {result.horizon:.4g} (later, "
                 "$C^{avg}$ is below one particle)")
    return text
