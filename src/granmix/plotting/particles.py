"""Figure of a tracer-cluster time series (``granmix particles --figure``).

Six panels: the raw measures against time with their random-mixture baselines (fraction of
single tracers; mean and largest cluster size), the model-space quantities S, scale and
scale_excess, the Lacey and Danckwerts indices, cluster size distributions at a few times,
and one snapshot with the tracers coloured by cluster.
"""

from __future__ import annotations

import numpy as np

from . import pyplot


def _time_label(series) -> str:
    return "t [s]" if series.settings.get("dt") is not None else "t"


def _units(series) -> tuple[str, str]:
    """(time unit, length unit) for labels: seconds and metres when --dt was given in s."""
    if series.settings.get("dt") is not None:
        return " s", " [m]"
    return "", " (units of the dump)"


def plot_series(series, path=None, times: int = 4):
    """Draw the summary figure of a :class:`~granmix.particles.ParticleSeries`.

    Parameters
    ----------
    series : ParticleSeries
    path : path-like, optional
        Save the figure there (format from the suffix) and close it.
    times : int
        Number of snapshots whose size distributions are drawn.

    Returns
    -------
    matplotlib.figure.Figure (closed when saved to ``path``)
    """
    plt = pyplot()
    tab = series.table
    t = tab["t"].to_numpy()
    xl = _time_label(series)
    fig, axes = plt.subplots(2, 3, figsize=(14, 8), constrained_layout=True)
    (a_s, a_c, a_m), (a_i, a_d, a_v) = axes

    a_s.plot(t, tab["frac_single"], "o-", ms=3, label="tracers")
    a_s.plot(t, tab["frac_single_random"], "--", color="0.4", label="random mixture")
    a_s.set_ylabel("fraction of tracers that are single")
    a_s.set_ylim(bottom=0)
    a_s.legend(fontsize="small")

    a_c.semilogy(t, tab["mean_cluster_size"].where(tab["mean_cluster_size"] > 0), "o-", ms=3,
                 label="mean cluster size")
    a_c.semilogy(t, tab["mean_cluster_size_random"], "--", color="0.4",
                 label="mean, random mixture")
    a_c.semilogy(t, tab["largest_cluster"], "s:", ms=3, label="largest cluster")
    a_c.set_ylabel("tracers per cluster (size >= 2)")
    a_c.legend(fontsize="small")

    a_m.plot(t, tab["S"], "o-", ms=3, label="S = single / single (random)")
    a_m.plot(t, tab["scale"], "s-", ms=3, label=r"scale $C^{avg}/C^{avg}_0$")
    a_m.plot(t, tab["scale_excess"], "^-", ms=3, label="scale excess over random")
    a_m.axhline(1.0, color="0.7", lw=0.8)
    a_m.axhline(0.0, color="0.7", lw=0.8)
    a_m.set_ylabel("model quantities")
    a_m.legend(fontsize="small")

    a_i.plot(t, tab["lacey"], "o-", ms=3, label="Lacey index")
    a_i.plot(t, tab["danckwerts"], "s-", ms=3, label="Danckwerts intensity")
    a_i.axhline(1.0, color="0.7", lw=0.8)
    a_i.set_ylabel("grid indices")
    a_i.legend(fontsize="small")
    for ax in (a_s, a_c, a_m, a_i):
        ax.set_xlabel(xl)

    ds = series.distribution
    n = ds.sizes["step"]
    picks = sorted(set(np.linspace(0, n - 1, min(times, n)).round().astype(int).tolist()))
    sizes = ds["size"].to_numpy()
    for k in picks:
        counts = ds["cluster_count"].isel(step=k).to_numpy()
        keep = counts > 0
        (line,) = a_d.loglog(sizes[keep], counts[keep], "o", ms=4,
                             label=f"t = {float(ds['t'][k]):.3g}{_units(series)[0]}")
        rnd = ds["cluster_count_random"].isel(step=k).to_numpy()
        keep = rnd > 0
        a_d.loglog(sizes[keep], rnd[keep], ":", color=line.get_color(), lw=1)
    a_d.set_xlabel("cluster size (tracers)")
    a_d.set_ylabel("number of clusters (dotted: random)")
    a_d.legend(fontsize="small")

    if series.views:
        step, view = next(iter(series.views.items()))
        _draw_view(a_v, view, _units(series)[1])
        row = tab.index[tab["step"] == step]
        when = (f"t = {float(tab.loc[row[0], 't']):.3g}{_units(series)[0]}, " if len(row)
                else "")
        a_v.set_title(f"{when}step {step}: tracers coloured by cluster", fontsize="medium")
    else:
        a_v.set_axis_off()
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


def _draw_view(ax, view, length_unit: str = "", key: int = 5) -> None:
    """Project a snapshot on the plane of its two widest directions; colour tracers by
    cluster (singles black), the other particles light grey. The legend keys the ``key``
    largest clusters' colours to their sizes."""
    allpos = np.concatenate([view.tracer_positions, view.bulk_positions])
    extent = allpos.max(axis=0) - allpos.min(axis=0)
    d0, d1 = np.sort(np.argsort(extent)[-2:])
    ax.scatter(view.bulk_positions[:, d0], view.bulk_positions[:, d1], s=4, c="0.85",
               linewidths=0, label="bulk particle")
    sizes = view.sizes[view.labels]
    single = sizes == 1
    ax.scatter(view.tracer_positions[single, d0], view.tracer_positions[single, d1], s=6,
               c="k", linewidths=0, label="single tracer")
    # colour clusters by label, largest first in the colour cycle
    rank = np.argsort(np.argsort(-view.sizes))
    cmap = pyplot().get_cmap("tab20")
    colours = cmap(rank[view.labels[~single]] % 20)
    ax.scatter(view.tracer_positions[~single, d0], view.tracer_positions[~single, d1], s=10,
               c=colours, linewidths=0)
    clusters = [c for c in np.argsort(-view.sizes) if view.sizes[c] >= 2]
    for c in clusters[:key]:  # colour key: proxy markers for the largest clusters
        ax.scatter([], [], s=14, color=cmap(rank[c] % 20), label=f"cluster of {view.sizes[c]}")
    if len(clusters) > key:
        ax.scatter([], [], s=0, label=f"(+{len(clusters) - key} smaller clusters)")
    ax.legend(fontsize="x-small", loc="upper right", framealpha=0.8)
    ax.set_xlabel("xyz"[d0] + length_unit)
    ax.set_ylabel("xyz"[d1] + length_unit)
    ax.set_aspect("equal", adjustable="datalim")
