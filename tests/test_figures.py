"""Figures: every plot function returns a Figure; the paper figures state what they hold."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import granmix  # noqa: E402
from granmix.plotting.palette import PALETTE, colors, model_title, scaled_axis  # noqa: E402


def _luminance(c):
    r, g, b = to_rgb(c)
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def test_palette_neighbours_are_distinct_in_greyscale_or_hue():
    """Neighbouring colours differ in lightness by at least 0.08 or in hue clearly (the
    viridis samples of the old figures differed by 0.05 in lightness and little in hue)."""
    cols = colors(8)
    assert len(set(cols)) == 8
    for a, b in zip(cols, cols[1:], strict=False):
        ra, rb = np.array(to_rgb(a)), np.array(to_rgb(b))
        assert abs(_luminance(a) - _luminance(b)) > 0.08 or np.abs(ra - rb).max() > 0.4, (a, b)
    assert colors(10)[8] == PALETTE[0]


def test_result_plot_returns_a_figure():
    """(plot_ensemble and plot_size_scaling: tests/test_kmc.py; plot_fit: tests/test_fit*)"""
    m = granmix.MixingModel(c00=1e-2)
    res = granmix.solve(m, [0, 1, 10, 100])
    assert isinstance(res.plot(), Figure)


@pytest.mark.slow
def test_distribution_plot_returns_a_titled_figure():
    from granmix.plotting.distribution import plot_distribution

    m = granmix.MixingModel(c00=0.05)
    res = granmix.solve(m, [0, 0.1, 1, 10], method="discrete")
    fig = plot_distribution(res)
    assert isinstance(fig, Figure)
    title = fig._suptitle.get_text()
    assert r"$\nu = 0$" in title and "nu=" not in title  # the paper's symbols, not ASCII
    # the heat map is not mostly black: octaves below 1e-6 of the mass are blank (masked),
    # and few of the drawn cells sit in the darkest sixth of the colour scale
    mesh = fig.axes[1].collections[0]
    cells = mesh.get_array()
    assert np.ma.count_masked(cells) > 0
    drawn = cells.compressed()
    assert np.mean(drawn <= -5.0) < 0.5
    assert fig.axes[1].get_title(loc="left") == "where the tracer mass sits"


@pytest.mark.slow
def test_lam23_figure_labels_its_rows_and_explains_its_markers():
    from granmix.paper.McCoy_Madras_2005 import figures, run

    paper = run(figures=("fig_lam23",), claims=False)
    fig = figures.draw_figure(paper, "fig_lam23")
    texts = [t.get_text() for t in fig.texts]
    assert r"$\nu = 0$" in texts and r"$\nu = 1$" in texts  # one label per row
    caption = fig._suptitle.get_text()
    assert "validity horizon" in caption and "×" in caption and "solver stopped" in caption
    for ax in fig.axes:
        right = ax.get_title(loc="right")
        assert "N = 2" in right and r"\alpha = 10" in right and r"\beta = 0.05" in right


@pytest.mark.slow
def test_paper_panels_state_fixed_parameters_and_no_offset_label():
    from granmix.paper.McCoy_Madras_2005 import figures, run

    paper = run(figures=("fig3",), claims=False)
    fig = figures.draw_figure(paper, "fig3")
    fig.canvas.draw()
    ax_a = fig.axes[0]
    assert ax_a.xaxis.get_offset_text().get_text() == ""  # no detached "1e6"
    assert r"\times 10^{6}" in ax_a.get_xlabel()
    right = ax_a.get_title(loc="right")
    for sym in (r"\nu = 0", r"\lambda = 0", "N = 2", r"\alpha = 1000"):
        assert sym in right
    assert r"\beta" not in right  # β varies in Fig. 3a: not a fixed parameter
    assert "validity horizon" in fig._suptitle.get_text()


def test_scaled_axis_and_model_title():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1.4e6], [0, 1])
    scaled_axis(ax, "x", 1.4e6, "θ")
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert "1.4" in labels or "1" in labels
    plt.close(fig)
    title = model_title(granmix.MixingModel(nu=0, lam=2 / 3))
    assert r"$\lambda = 2/3$" in title


def test_report_verdict_wording():
    from granmix.paper.McCoy_Madras_2005.report import _verdict

    assert "not borne out by the equations" in _verdict(False)
    assert "FAIL" not in _verdict(False)
    assert "borne out" in _verdict(True)


@pytest.mark.parametrize("with_dt", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_snapshot_panel_has_units_and_a_cluster_key(tmp_path, with_dt):
    from granmix import example_data
    from granmix.particles import analyze_particles
    from granmix.plotting.particles import plot_series

    files = sorted(example_data.path("drum").glob("dump*.gz"))[:12]
    kw = {"dt": 2e-5} if with_dt else {}
    series = analyze_particles(files, 2, relabels=2, seed=1, **kw)
    fig = plot_series(series)
    assert isinstance(fig, Figure)
    snap = fig.axes[5]
    assert snap.get_xlabel().endswith("[m]" if with_dt else "(units of the dump)")
    texts = [t.get_text() for t in snap.get_legend().get_texts()]
    assert "single tracer" in texts and any(t.startswith("cluster of ") for t in texts)


def test_lam23_rows_are_labelled():
    from granmix.paper.McCoy_Madras_2005 import figures, settings

    assert figures.row_labels(settings.FIGURES["fig_lam23"]) == [r"$\nu = 0$", r"$\nu = 1$"]
    assert figures.row_labels(settings.FIGURES["fig3"]) is None  # one family per panel


def test_fit_figure_titles_what_it_plots_and_gives_the_time_unit(tmp_path):
    """The S panel plots 1 - S and says so; the time axis carries the series' unit."""
    from granmix import example_data
    from granmix.fit import fit, read_series
    from granmix.plotting.fit import plot_fit

    series = read_series(example_data.path("drum-series"), quantities=("S",))
    report = fit(series, cases="1:0", onset=0.0)
    fig = plot_fit(report, tmp_path / "fit.png")
    assert isinstance(fig, Figure) and (tmp_path / "fit.png").stat().st_size > 0
    assert fig.axes[0].get_title().startswith("1 - S")
    assert fig.axes[1].get_xlabel().endswith("[s]")


def test_map_figure_states_what_it_holds_fixed():
    from granmix.plotting.sweep import plot_map
    from granmix.sweep import parameter_map

    base = granmix.MixingModel(nu=0, lam=1, alpha=10, beta=0.05, daughters=3, c00=1e-3)
    ds = parameter_map(base, {"beta": [0.01, 0.1], "alpha": [1.0, 10.0]}, theta_max=100.0,
                       points=20, scheduler="serial", progress=False)
    fig = plot_map(ds, measures=["mixing_time", "horizon"])
    title = fig._suptitle.get_text()
    assert r"$\beta$" in title and r"$\alpha$" in title.split("fixed")[0]
    fixed = title.split("fixed: ")[1]
    for sym in (r"$\nu = 0$", r"$\lambda = 1$", "$N = 3$", "$C^{(0)}_0 = 0.001$"):
        assert sym in fixed, (sym, fixed)
    assert r"\alpha" not in fixed and r"\beta" not in fixed  # swept, so not fixed


def test_result_figures_state_the_model_and_the_horizon_dot():
    m = granmix.MixingModel(nu=0, lam=0, alpha=10, beta=0.05, c00=1e-4)
    res = granmix.solve(m, granmix.theta_grid(1e4, 20, log=True))
    title = res.plot()._suptitle.get_text()
    for sym in ("analytic", r"$\nu = 0$", r"$\lambda = 0$", r"$\alpha = 10$", r"$\beta = 0.05$",
                "$N = 2$", "C^{avg}_0 = 10000", "validity horizon, θ = 1138"):
        assert sym in title, (sym, title)
