"""Figure of ``granmix compare``: both groups' curves with their fits, and the parameters'
95 % intervals side by side."""

from __future__ import annotations

from . import pyplot


def _quantity(report) -> str:
    qs = report.groups[report.names[0]].series.quantities
    return next((q for q in ("S", "intensity") if q in qs), qs[0])


def plot_compare(report, path=None):
    """Plot a :class:`~granmix.fit.compare.CompareReport`; save to ``path`` or return it.

    Left: every series of both groups (points, one colour per group) with the compared
    case's fit of its group (lines; S itself for S). Right: τ, α and β_eff of each group
    with their 95 % intervals, and the test's p-value in the title.
    """
    from .fit import series_and_fits, time_label, write_figure

    plt = pyplot()
    names = report.names
    fig, axes = plt.subplots(1, 4, figsize=(12.5, 3.8), constrained_layout=True,
                             gridspec_kw={"width_ratios": [2.6, 1, 1, 1]})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    q = _quantity(report)
    ax = axes[0]
    for g, col in zip(names, colors, strict=False):
        fit = report.group_fit(g)
        members = report.groups[g].members
        start = 0
        for k, s in enumerate(members):
            m = len(s.t)
            ch = next(c for c in s.channels if c.quantity == q)
            z_fit = fit.z[q][start:start + m]
            start += m
            y_fit = 1.0 - z_fit if q == "S" else z_fit
            fit_style = {"ls": "-", "lw": 1.2, "color": col,
                         "label": f"{g} fit ({report.case})" if k == 0 else None}
            series_and_fits(ax, s.t, ch.measured, [(s.t, y_fit, fit_style)], color=col,
                            label=f"{g} data" if k == 0 else None, ms=2.2, alpha=0.5)
    ax.set_xlabel(time_label(report.groups[names[0]].series))
    ax.set_ylabel({"S": "mixing effectiveness S"}.get(q, q))
    ax.legend(fontsize="x-small")
    ax.set_title(f"{names[0]} vs {names[1]}: {report.p_same_text}",
                 fontsize="medium")
    for ax, name in zip(axes[1:], ("tau", "alpha", "beta_eff"), strict=True):
        drawn = 0
        for i, (g, col) in enumerate(zip(names, colors, strict=False)):
            e = report.group_fit(g).params.get(name)
            if e is None:
                continue
            drawn += 1
            lo, hi = e.ci95
            lo = e.value if lo is None else lo
            hi_open = hi is None
            hi = e.value * 10 if hi is None else hi
            ax.errorbar([i], [e.value], yerr=[[e.value - lo], [hi - e.value]], fmt="o",
                        color=col, capsize=4, uplims=hi_open)
        ax.set_xticks(range(len(names)), names)
        ax.set_xlim(-0.6, len(names) - 0.4)
        ax.set_yscale("log")
        ax.set_title(f"{name} (95 %)", fontsize="medium")
        if not drawn:  # e.g. alpha and beta_eff for lam = 1 fitted to S alone (Eq. 28)
            ax.text(0.5, 0.5, f"{name} not fitted\nin case {report.case}:\nit does not enter "
                    "the fitted\nquantity", transform=ax.transAxes, ha="center",
                    va="center", fontsize="small", color="0.4")
    return write_figure(fig, path)

