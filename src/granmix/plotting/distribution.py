"""Figures of the cluster size distribution and of the discrete-vs-moment comparison."""

from __future__ import annotations

import numpy as np

from . import LABELS, pyplot
from .palette import colors, model_title


def _pick_thetas(theta, count):
    pos = np.nonzero(theta > 0)[0]
    if pos.size == 0:
        return [0]
    picks = np.unique(np.geomspace(theta[pos[0]], theta[-1], count))
    idx = sorted({int(np.argmin(np.abs(np.log(theta[pos]) - np.log(t)))) + int(pos[0])
                  for t in picks})
    return ([0] if theta[0] == 0 else []) + idx


def plot_distribution(result, axes=None, count: int = 7):
    """Two panels: number density :math:`C_i` per unit size at several θ (log-log), and the
    share of the cluster mass per size octave against θ (a map of where the mass sits).

    Parameters
    ----------
    result : MixingResult
        A result with a ``distribution`` (method ``discrete``).
    axes : pair of Axes, optional
    count : int
        Number of θ curves in the first panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    dist = result.distribution
    if dist is None:
        raise ValueError(f"method {result.method!r} has no size distribution")
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(10.5, 4.0), constrained_layout=True)
    ax_d, ax_m = axes
    theta = dist["theta"].values
    size = dist["size"].values.astype(float)
    width = dist["width"].values
    C = dist.values
    rows = _pick_thetas(theta, count)
    palette = colors(len(rows))
    # values below the integration's absolute tolerance are noise, not a distribution
    floor = float(result.settings.get("atol", 1e-12)) * result.model.c00
    for n, k in enumerate(rows):
        dens = C[k] / width
        keep = C[k] > floor
        if not np.any(keep):
            continue
        ax_d.loglog(size[keep], dens[keep], color=palette[n],
                    marker="o" if np.count_nonzero(keep) < 3 else None, ms=3,
                    label=f"θ = {theta[k]:.3g}")
    n_exact = int(dist.attrs.get("exact_classes", 0))
    if 0 < n_exact < size.size:
        ax_d.axvline(size[n_exact - 1], color="0.6", lw=0.8, ls=":")
        ax_d.text(size[n_exact - 1], ax_d.get_ylim()[0], " exact | sections", fontsize=7,
                  color="0.4", va="bottom")
    ax_d.set_xlabel("cluster size i (particles)")
    ax_d.set_ylabel(r"number density $C_i$ per unit size")
    ax_d.legend(fontsize=7)
    # mass share per octave of size
    edges = 2.0 ** np.arange(1, np.ceil(np.log2(size[-1])) + 2)
    octave = np.clip(np.searchsorted(edges, size, side="right") - 1, 0, edges.size - 2)
    mass = C * size[None, :]
    share = np.zeros((theta.size, edges.size - 1))
    for j in range(edges.size - 1):
        share[:, j] = mass[:, octave == j].sum(axis=1)
    share /= result.model.c10
    pos = theta > 0
    if np.count_nonzero(pos) >= 2:
        t = theta[pos]
        t_edges = np.concatenate([[t[0] ** 1.5 / t[1] ** 0.5],
                                  np.sqrt(t[1:] * t[:-1]), [t[-1] ** 1.5 / t[-2] ** 0.5]])
        # octaves holding less than 1e-6 of the mass are left blank (white), not dark
        with np.errstate(divide="ignore"):
            img = np.ma.masked_less(np.log10(share[pos].T), -6.0)
        mesh = ax_m.pcolormesh(t_edges, edges, img, vmin=-6, vmax=0, cmap="viridis",
                               shading="flat")
        ax_m.set_xscale("log")
        ax_m.set_yscale("log")
        used = np.nonzero((share >= 1e-6).any(axis=0))[0]
        if used.size:  # the octaves that ever hold mass, not the grid's empty top
            ax_m.set_ylim(edges[used[0]], edges[min(used[-1] + 1, edges.size - 1)])
        plt.colorbar(mesh, ax=ax_m,
                     label=r"$\log_{10}$ share of $C^{(1)}_0$ per octave (blank: < $10^{-6}$)")
    ax_m.set_xlabel(LABELS["theta"])
    ax_m.set_ylabel("cluster size i (particles, one band per octave)")
    ax_d.set_title("size distribution at several times", loc="left")
    ax_m.set_title("where the tracer mass sits", loc="left")
    fig = ax_d.figure
    fig.suptitle(f"Particle-resolved model ({result.method}): {model_title(result.model)}, "
                 f"$C^{{avg}}_0 = {result.model.cavg0:g}$")
    return fig


def save_distribution_figure(result, path) -> None:
    """Draw :func:`plot_distribution` and save it atomically to ``path``."""
    from ..io import atomic_path

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.0), constrained_layout=True)
    try:
        plot_distribution(result, axes=axes)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=130, format=str(path).rsplit(".", 1)[-1])
    finally:
        plt.close(fig)


def plot_discrete_vs_moments(comparisons, path=None):
    """C0 and Cavg/Cavg_0 of the discrete (solid) and moment (dashed) models, one column per
    (ν, λ) case, one colour per :math:`C^{avg}_0`; a dot marks where they part (1 %).

    ``comparisons`` is the list returned by
    :func:`granmix.studies.discrete_vs_moments.run`.
    """
    plt = pyplot()
    cases = sorted({(c["nu"], c["lam"]) for c in comparisons})
    fig, axes = plt.subplots(2, len(cases), figsize=(3.6 * len(cases), 6.4),
                             constrained_layout=True, squeeze=False)
    cavgs = sorted({c["cavg0"] for c in comparisons})
    colors = {cv: plt.get_cmap("plasma")(n / max(len(cavgs), 1)) for n, cv in enumerate(cavgs)}
    for j, case in enumerate(cases):
        for c in (c for c in comparisons if (c["nu"], c["lam"]) == case):
            th = c["theta"]
            pos = th > 0
            for i, (key, norm) in enumerate((("C0", 1.0), ("Cavg", c["cavg0"]))):
                ax = axes[i, j]
                yd, ym = c["discrete"][key] / norm, c["moments"][key] / norm
                kd = pos & np.isfinite(yd) & (np.nan_to_num(yd) > 0)
                km = pos & (ym > 0)
                ax.loglog(th[kd], yd[kd], color=colors[c["cavg0"]],
                          label=f"discrete, $C^{{avg}}_0$ = {c['cavg0']:.0e}")
                ax.loglog(th[km], ym[km], color=colors[c["cavg0"]], ls="--", lw=0.9)
                tp = c["parting_theta"]
                if tp is not None:
                    yp = np.interp(np.log(tp), np.log(th[km]), np.log(ym[km]))
                    ax.plot([tp], [np.exp(yp)], "o", color=colors[c["cavg0"]], ms=4)
        axes[0, j].set_title(f"ν = {case[0]:g}, λ = {case[1]:g}")
        axes[0, j].set_ylabel(LABELS["C0"])
        axes[1, j].set_ylabel(LABELS["Cavg_norm"])
        axes[1, j].set_xlabel(LABELS["theta"])
    axes[0, 0].legend(fontsize=7, title="solid: discrete, dashed: moments", title_fontsize=7)
    if path is not None:
        from ..io import atomic_path

        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=130, format=str(path).rsplit(".", 1)[-1])
        plt.close(fig)
    return fig
