"""Figures of parameter maps (:func:`granmix.sweep.parameter_map`)."""

from __future__ import annotations

import numpy as np

from . import pyplot
from .palette import TEX, parameters_title

TITLES = {
    "mixing_time": "mixing time θ (S reaches target)",
    "horizon": "validity horizon θ (C^avg = 1)",
    "clusters_max": "max C^(0)",
    "theta_clusters_max": "θ of max C^(0)",
    "intensity_end": "intensity of segregation C^(1) at θ_end",
    "scale_end": "C^avg/C^avg_0 at θ_end",
    "tail_exponent": "tail exponent p, C^(1) ~ θ^p (power law)",
    "tail_rate": "tail rate k, C^(1) ~ e^(-kθ) (exponential)",
    "theta_end": "last θ solved",
    "dispersal_time": "dispersal θ (C^(1) = 0)",
}
#: Hatching of the cells whose mixing time is missing or doubtful, by ``mixing_status`` code.
MARKS = {1: ("//", "reached past the validity horizon"),
         2: ("..", "not reached by θ_max"),
         3: ("xx", "never: target above the final S"),
         4: ("\\\\", "solver stopped before the target")}
#: Why another measure is blank.
BLANK = {"tail_exponent": "blank: exponential tail (see tail rate), or no decay",
         "tail_rate": "blank: power-law tail (see tail exponent), or no decay",
         "horizon": "blank: C^avg stays above 1 up to θ_end",
         "dispersal_time": "blank: the cluster mass never reaches 0",
         "mixing_time": "blank: see the hatching"}
_LOG_SCALE = ("mixing", "horizon", "theta", "intensity", "scale", "clusters", "tail_rate",
              "dispersal")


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


def plot_map(ds, measures=None, path=None):
    """One panel per measure (default: every measure in ``ds``), heat maps over two swept
    parameters or curves over one.

    Log colour scales for times and positive sizes. Cells whose mixing time is missing or
    doubtful carry the hatching of :data:`MARKS` in the mixing-time panel (markers on a
    curve), with the reason in its legend; each panel's note says why its blank cells are
    blank.
    """
    plt = pyplot()
    if measures is None:
        from ..sweep import MEASURES

        measures = [m for m in MEASURES if m in ds]
    dims = [d for d in ds["mixing_time"].dims] if "mixing_time" in ds else list(ds.dims)
    if len(dims) > 2:
        raise ValueError("plot_map draws maps over one or two parameters")
    ncol = min(4, len(measures))
    nrow = -(-len(measures) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.9 * nrow),
                             constrained_layout=True, squeeze=False)
    status = ds["mixing_status"].values if "mixing_status" in ds else None
    for ax, name in zip(axes.ravel(), measures, strict=False):
        z = np.asarray(ds[name].values, dtype=float)
        marks = status if name == "mixing_time" else None
        if len(dims) == 1:
            _curve_panel(ax, ds[dims[0]].values, z, name, marks, dims[0])
        else:
            _map_panel(fig, ax, ds[dims[1]].values, ds[dims[0]].values, z, name, marks, dims)
        ax.set_title(TITLES.get(name, name), fontsize=9)
        _blank_note(ax, name, z)
    for ax in axes.ravel()[len(measures):]:
        ax.set_visible(False)
    base = {k[len("base_"):]: v for k, v in ds.attrs.items() if k.startswith("base_")}
    if base:  # what the map holds fixed, as the paper's figures state it
        fig.suptitle(f"map over {', '.join(f'${TEX.get(d, d)}$' for d in dims)}; fixed: "
                     f"{parameters_title(base, skip=dims)}")
    if path is not None:
        from . import save_figure

        stem = str(path).rsplit(".", 1)[0]
        fmt = str(path).rsplit(".", 1)[-1] if "." in str(path) else "png"
        save_figure(fig, stem, formats=(fmt,))
    return fig


def _curve_panel(ax, x, z, name, status, label):
    """A measure over one swept parameter; markers where the mixing time is missing."""
    ax.plot(x, z, "o-")
    ax.set_xlabel(label)
    if _is_log(x):
        ax.set_xscale("log")
    edges = _edges(x)
    ax.set_xlim(edges[0], edges[-1])
    if name.startswith(_LOG_SCALE) and (np.isfinite(z) & (z > 0)).any():
        ax.set_yscale("log")
    if status is None:
        return
    for code, (_, why) in MARKS.items():
        hit = status == code
        if hit.any():
            top = np.nanmax(z) if np.isfinite(z).any() else 1
            ax.plot(x[hit], np.where(np.isfinite(z[hit]), z[hit], top), "x", ms=9, label=why)
    if (status > 0).any():
        ax.legend(fontsize=7)


def _map_panel(fig, ax, x, y, z, name, status, dims):
    """A heat map over two swept parameters; hatching where the mixing time is missing."""
    from matplotlib.colors import LogNorm

    ex, ey = _edges(x), _edges(y)
    norm = LogNorm() if name.startswith(_LOG_SCALE) and (np.isfinite(z) & (z > 0)).any() \
        else None
    if norm is not None:
        z = np.where(z > 0, z, np.nan)
    if np.isfinite(z).any():
        mesh = ax.pcolormesh(ex, ey, np.ma.masked_invalid(z), norm=norm)
        fig.colorbar(mesh, ax=ax)
    if status is not None:
        _hatch_status(ax, ex, ey, status)
    for vals, setter in ((x, ax.set_xscale), (y, ax.set_yscale)):
        if _is_log(vals):
            setter("log")
    ax.set_xlim(ex[0], ex[-1])
    ax.set_ylim(ey[0], ey[-1])
    ax.set_xlabel(dims[1])
    ax.set_ylabel(dims[0])


def _hatch_status(ax, ex, ey, status):
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    handles = []
    for code, (hatch, why) in MARKS.items():
        hit = status == code
        if hit.any():
            ax.pcolor(ex, ey, np.ma.masked_where(~hit, hit.astype(float)),
                      cmap=ListedColormap(["none"]), hatch=hatch, edgecolors="0.2",
                      linewidth=0.0)
            handles.append(Patch(facecolor="white", edgecolor="k", hatch=hatch, label=why))
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="upper right")


def _blank_note(ax, name, raw):
    """Say in the panel why its blank cells are blank."""
    notes = []
    if (~np.isfinite(raw)).any() and name in BLANK:
        notes.append(f"{int((~np.isfinite(raw)).sum())} cell(s) {BLANK[name]}")
    if name.startswith(_LOG_SCALE) and (raw <= 0).any():
        notes.append(f"{int((raw <= 0).sum())} cell(s) blank: 0 (below 1e-308, or no "
                     "mass left) on the log scale")
    if notes:
        ax.text(0.01, 0.01, "\n".join(notes), fontsize=6.5, transform=ax.transAxes,
                va="bottom", ha="left")
