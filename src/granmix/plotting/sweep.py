"""Figures of parameter maps (:func:`granmix.sweep.parameter_map`)."""

from __future__ import annotations

import numpy as np

from . import pyplot

TITLES = {
    "mixing_time": "mixing time θ (S reaches target)",
    "horizon": "validity horizon θ (C^avg = 1)",
    "intensity_end": "intensity of segregation at θ_max",
    "scale_end": "C^avg/C^avg_0 at θ_max",
    "clusters_max": "max C^(0)",
    "theta_clusters_max": "θ of max C^(0)",
    "tail_slope": "tail slope d ln C^(1)/d ln θ",
    "theta_end": "last θ solved",
}


def _is_log(v) -> bool:
    return bool(v.size > 1 and np.all(v > 0) and v.max() / v.min() > 20)


def _edges(v):
    """Cell edges around grid values: midpoints, geometric on log-spaced axes."""
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if v[0] else np.array([-0.5, 0.5])
    w = np.log(v) if _is_log(v) else v
    mid = (w[1:] + w[:-1]) / 2
    e = np.concatenate([[2 * w[0] - mid[0]], mid, [2 * w[-1] - mid[-1]]])
    return np.exp(e) if _is_log(v) else e


def plot_map(ds, measures=("mixing_time", "horizon", "tail_slope"), path=None):
    """One panel per measure: a heat map over two swept parameters, or a curve over one.

    Log colour scales for times; blank cells where a measure is undefined (NaN), e.g. a
    mixing time not reached within θ_max.
    """
    plt = pyplot()
    dims = list(ds.dims)
    if len(dims) > 2:
        raise ValueError("plot_map draws maps over one or two parameters")
    fig, axes = plt.subplots(1, len(measures), figsize=(4.3 * len(measures), 3.6),
                             constrained_layout=True, squeeze=False)
    for ax, name in zip(axes[0], measures, strict=True):
        da = ds[name]
        if len(dims) == 1:
            x = ds[dims[0]].values
            ax.plot(x, da.values, "o-")
            ax.set_xlabel(dims[0])
            ax.set_ylabel(TITLES.get(name, name))
            if _is_log(x):
                ax.set_xscale("log")
        else:
            y, x = ds[dims[0]].values, ds[dims[1]].values
            z = da.values
            from matplotlib.colors import LogNorm

            positive = np.isfinite(z) & (z > 0)
            norm = LogNorm() if name.startswith(("mixing", "horizon", "theta", "intensity",
                                                  "scale")) and positive.any() else None
            mesh = ax.pcolormesh(_edges(x), _edges(y), np.ma.masked_invalid(z), norm=norm)
            fig.colorbar(mesh, ax=ax)
            for vals, setter in ((x, ax.set_xscale), (y, ax.set_yscale)):
                if _is_log(vals):
                    setter("log")
            ax.set_xlabel(dims[1])
            ax.set_ylabel(dims[0])
        ax.set_title(TITLES.get(name, name))
    if path is not None:
        from . import save_figure

        stem = str(path).rsplit(".", 1)[0]
        fmt = str(path).rsplit(".", 1)[-1] if "." in str(path) else "png"
        save_figure(fig, stem, formats=(fmt,))
    return fig
