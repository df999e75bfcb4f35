"""Figures of the stochastic simulation: an ensemble with its band, and the system-size laws."""

from __future__ import annotations

import numpy as np

from . import LABELS, pyplot, result_title


def plot_ensemble(result, reference=None, quantities=("C0", "C1", "Cavg_norm"), runs=5,
                  axes=None):
    """Ensemble mean, 95 % band and a few single runs of a ``method="kmc"`` result.

    Parameters
    ----------
    result : MixingResult
        From ``method="kmc"``; single runs are drawn when it holds ``trajectories``.
    reference : MixingResult, optional
        A deterministic solution (e.g. ``method="discrete"``) drawn dashed.
    quantities : sequence of str
        Columns to plot, one panel each, against θ on log axes.
    runs : int
        Number of single runs to draw.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    if axes is None:
        fig, axes = plt.subplots(1, len(quantities), figsize=(4.3 * len(quantities), 3.6),
                                 constrained_layout=True)
        fig.suptitle(result_title(result), fontsize=9)
    axes = np.atleast_1d(axes)
    theta = result.theta
    pos = theta > 0
    cols = result.columns()
    traj = getattr(result, "trajectories", None)
    for ax, q in zip(axes, quantities, strict=False):
        lo, hi = cols[f"{q}_lo"], cols[f"{q}_hi"]
        ax.fill_between(theta[pos], lo[pos], hi[pos], color="C0", alpha=0.25, lw=0,
                        label="95 % of runs")
        if traj is not None:
            for r in range(min(runs, traj.sizes["run"])):
                y = traj[q].values[r]
                ax.plot(theta[pos], y[pos], color="C0", lw=0.6, alpha=0.6,
                        label="single runs" if r == 0 else None)
        ax.plot(theta[pos], cols[q][pos], color="C0", lw=2, label="ensemble mean")
        if reference is not None:
            ref = reference.columns()[q]
            ax.plot(reference.theta[reference.theta > 0], ref[reference.theta > 0], "k--",
                    lw=1.2, label=f"{reference.method}")
        ax.set_xscale("log")
        if np.any(cols[q][pos] > 0):
            ax.set_yscale("log")
            # the resolution of a finite batch: one cluster (or particle) in Ω
            floor = _resolution(result, q)
            if floor is not None:
                ax.set_ylim(bottom=floor)
        ax.set_xlabel(LABELS["theta"])
        ax.set_ylabel(LABELS.get(q, q))
    s = result.settings
    axes[0].set_title(f"P = {s.get('particles')}, {s.get('runs')} runs", fontsize="small")
    axes[0].legend(fontsize="x-small")
    return axes[0].figure


def _resolution(result, q):
    omega = result.settings.get("omega")
    if not omega:
        return None
    return {"C0": 0.5 / omega, "C1": 0.5 / omega, "S": 0.5 / omega, "Cavg": 1.0,
            "Cavg_norm": 1.0 / result.model.cavg0}.get(q)


def plot_size_scaling(study, column, axes=None):
    """|bias| of the ensemble mean and spread of single runs against Ω, with 1/Ω and Ω^{-1/2}.

    ``study`` is a :class:`~granmix.studies.kmc_scaling.SizeScaling`; ``column`` picks the θ.
    Returns the matplotlib Figure.
    """
    plt = pyplot()
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(8.6, 3.6), constrained_layout=True)
    om = study.omega
    th = study.theta[column]
    for i, q in enumerate(("C0", "C1")):
        b = np.abs(study.bias[q][:, column])
        s = study.sem[q][:, column]
        slope, se = study.exponent("bias", q, column)
        axes[0].errorbar(om, b, yerr=2 * s, fmt="o", color=f"C{i}", capsize=3,
                         label=f"{q}: slope {slope:.2f} ± {se:.2f}")
        axes[0].plot(om, b[0] * om[0] / om, color=f"C{i}", lw=0.8, ls=":")
        sp = study.spread[q][:, column]
        slope, _ = study.exponent("spread", q, column)
        axes[1].plot(om, sp, "o", color=f"C{i}", label=f"{q}: slope {slope:.3f}")
        axes[1].plot(om, sp[0] * np.sqrt(om[0] / om), color=f"C{i}", lw=0.8, ls=":")
    axes[0].set_ylabel(f"|mean − discrete| / discrete at θ = {th:g}")
    axes[1].set_ylabel(f"single-run std / discrete at θ = {th:g}")
    axes[0].set_title("bias of the ensemble mean (dotted: 1/Ω; bars: 2 s.e.)",
                      fontsize="small")
    axes[1].set_title("spread of one run (dotted: Ω^-1/2)", fontsize="small")
    from matplotlib.ticker import NullFormatter

    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(om, [f"{o:g}" for o in om])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("system size Ω = P / C1_0")
        ax.legend(fontsize="x-small")
    return axes[0].figure
