"""The figure families of McCoy & Madras (2005) as data: they match the captions, every panel
shows the whole transition of its curves, and the figures are drawn from that data."""

import math

import numpy as np
import pytest

from granmix import metrics
from granmix.fit import qmom_available
from granmix.paper.McCoy_Madras_2005 import figures, settings, simulation

S = settings

#: The lambda = 2/3 families need QMOM: where it is not installed they cannot run, and their
#: tests are expected to fail (strictly: if they pass there, something is wrong).
NEEDS_QMOM = pytest.mark.xfail(not qmom_available(), strict=True,
                               reason="the lambda = 2/3 families need method qmom")


def _require(fr):
    """Fail (not skip) when a family was not solved: a QMOM regression must show."""
    assert not fr.skipped, fr.skipped

# The captions of Figs. 2-6, transcribed from the paper (independent of settings.py).
CAPTIONS = {
    "fig2": (0.0, 0.0, {"alpha": 10, "daughters": 2}, "beta",
             [0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25]),
    "fig3a": (0.0, 0.0, {"alpha": 1000, "daughters": 2}, "beta",
              [0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25]),
    "fig3b": (0.0, 0.0, {"alpha": 10, "beta": 0.05}, "daughters", [2, 3, 4, 6, 8, 10]),
    "fig3c": (0.0, 0.0, {"alpha": 0.001, "beta": 1}, "daughters", [5, 10, 15, 20, 25, 30]),
    "fig3d": (0.0, 0.0, {"alpha": 0.01, "daughters": 20}, "beta", [10, 20, 30, 40, 50]),
    "fig4a": (0.0, 1.0, {"alpha": 10, "daughters": 2}, "beta",
              [0.01, 0.05, 0.1, 0.15, 0.2, 0.25]),
    "fig5": (1.0, 0.0, {"alpha": 10, "daughters": 2}, "beta",
             [0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25]),
    "fig6": (1.0, 1.0, {"alpha": 10, "daughters": 2}, "beta",
             [0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25]),
}


@pytest.fixture(scope="module")
def family_run():
    return simulation.run(claims=False)


def test_base_case_is_the_papers():
    m = S.Family("x", 0.0, 0.0).model({})
    assert (m.daughters, m.alpha, m.beta, m.c00, m.c10) == (2, 10.0, 0.05, 1e-4, 1.0)


@pytest.mark.parametrize("name", sorted(CAPTIONS))
def test_families_match_the_captions(name):
    nu, lam, fixed, varied, values = CAPTIONS[name]
    fam = S.FAMILIES[name]
    assert fam.varied == (varied,)
    assert [c[varied] for c in fam.curves] == values
    for curve in fam.curves:
        m = fam.model(curve)
        assert (m.nu, m.lam) == (nu, lam)
        for k, v in fixed.items():
            assert getattr(m, k) == v


def test_fig4b_varies_everything_but_lambda():
    fam = S.FAMILIES["fig4b"]
    models = [fam.model(c) for c in fam.curves]
    assert all(m.lam == 1.0 for m in models)
    for attr in ("alpha", "beta", "daughters", "nu"):
        assert len({getattr(m, attr) for m in models}) > 1, attr


def test_every_family_is_drawn_and_every_panel_is_valid():
    used = {p.family for f in S.FIGURES.values() for p in f.panels}
    assert used == set(S.FAMILIES)
    for fig in S.FIGURES.values():
        letters = [p.letter for p in fig.panels]
        assert letters == sorted(letters) and len(set(letters)) == len(letters)
        for p in fig.panels:
            assert p.quantity in metrics.QUANTITIES
            assert {p.xscale, p.yscale} <= {"linear", "log"}
            g = p.grid()
            assert g[0] == 0.0 and g[-1] == pytest.approx(p.theta_max)
            assert np.all(np.diff(g) > 0)
            if p.xscale == "log":
                assert 0 < p.theta_min < p.theta_max


def test_paper_panels_use_log_axes_where_the_text_says():
    # Fig. 2b "nearly linear on a semilogarithmic plot"; Fig. 5c "slope -2 on log-log"
    b = S.FIGURES["fig2"].panels[1]
    assert (b.quantity, b.xscale, b.yscale) == ("Cavg_norm", "linear", "log")
    c = S.FIGURES["fig5"].panels[2]
    assert (c.quantity, c.xscale, c.yscale) == ("C1", "log", "log")


def _panels():
    return [(k, p) for k, f in S.FIGURES.items() for p in f.panels]


def _fractional(name):
    fam = S.FAMILIES[name]
    return any(c.get(x, getattr(fam, x)) not in (0, 1) for c in fam.curves for x in ("nu", "lam"))


def _panel_params():
    return [pytest.param(k, p, marks=[NEEDS_QMOM] if _fractional(p.family) else [])
            for k, p in _panels()]


@pytest.mark.parametrize("key,panel", _panel_params(), ids=lambda v: getattr(v, "letter", v))
def test_each_panel_shows_the_whole_transition(family_run, key, panel):
    fr = family_run.families[panel.family]
    _require(fr)
    lo = panel.theta_min if panel.xscale == "log" else 0.0
    for curve in fr.curves:
        t, y = curve.theta, curve.y(panel.quantity)
        inside = (t >= lo) & (t <= panel.theta_max)
        y = y[inside]
        assert y.size > 50
        if curve.stopped_at is not None:
            continue  # the solver's own horizon ends the curve
        m = S.FAMILIES[panel.family].model({k: v for k, v in curve.parameters.items()
                                            if k in ("alpha", "beta", "daughters", "nu",
                                                     "lam", "c00", "c10")})
        if panel.quantity == "C0":
            if m.nu == 0:  # reaches its final state, Eq. 31
                assert y[-1] == pytest.approx((m.daughters - 1) * m.beta / m.alpha, rel=0.05)
            else:  # the maximum lies inside, with room on either side
                k = int(np.argmax(y))
                assert 0.05 * y.size < k < 0.95 * y.size
        else:  # a decay: starts near its initial value and falls by decades
            assert y[0] > 0.5
            assert y[-1] < 0.05 * y[0]


def test_figures_are_drawn_from_the_data(family_run):
    plt = pytest.importorskip("matplotlib.pyplot")
    for key in ("fig2", "fig4", "fig5"):
        fig = figures.draw_figure(family_run, key)
        try:
            axes = [ax for ax in fig.axes if ax.get_visible()]
            assert len(axes) == len(S.FIGURES[key].panels)
            for ax, panel in zip(axes, S.FIGURES[key].panels, strict=True):
                fam = S.FAMILIES[panel.family]
                _, labels = ax.get_legend_handles_labels()
                assert labels == [fam.label(c) for c in fam.curves]
                assert ax.get_xlim()[1] == pytest.approx(panel.theta_max)
                assert (ax.get_xscale(), ax.get_yscale()) == (panel.xscale, panel.yscale)
                # one horizon dot per curve whose horizon lies in the panel's range
                lo = panel.theta_min if panel.xscale == "log" else 0.0
                n_dots = sum(1 for c in family_run.families[panel.family].curves
                             if c.horizon is not None and lo < c.horizon <= panel.theta_max)
                dots = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
                assert len(dots) == n_dots
                for d in dots:  # at C^avg = 1: C1 = C0, Cavg_norm = 1/Cavg0
                    if panel.quantity == "Cavg_norm":
                        assert d.get_ydata()[0] == pytest.approx(1e-4, rel=0.02)
        finally:
            plt.close(fig)


def test_every_figure_file_is_written(family_run, tmp_path):
    # PNG only here; test_paper_report checks SVG files, the slow CLI test all of them
    files = figures.save_figures(family_run, tmp_path, dpi=30, formats=("png",))
    drawn = [k for k in S.FIGURES if not family_run.figure_skipped(k)]
    assert sorted(files) == sorted(drawn)
    assert set(S.FIGURES) - set(drawn) <= ({"fig_lam23"} if not qmom_available() else set())
    for key in drawn:
        png = tmp_path / f"{key}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 1000


@NEEDS_QMOM
def test_extension_matches_integer_cases_where_it_must(family_run):
    """λ = 2/3 curves sit between λ = 0 and λ = 1, and C0 for ν = 0 does not depend on λ."""
    fr = family_run.families["lam23_nu0"]
    _require(fr)
    by_lam = {c.parameters["lam"]: c for c in fr.curves}
    mid = by_lam[2.0 / 3.0]
    n = mid.theta.size
    for c in (by_lam[0.0], by_lam[1.0]):
        np.testing.assert_allclose(mid.C0, c.C0[:n], rtol=1e-6)
    # C1 decays as (S-1) C^(lambda): for clusters of mean size > 1, C^(2/3) lies between
    # C^(0) and C^(1), so the lambda = 2/3 decay lies between the two integer ones
    t = mid.theta
    sel = (t > 1) & (t < 0.5 * (mid.horizon or math.inf))
    lo, hi = by_lam[1.0].C1[:n][sel], by_lam[0.0].C1[:n][sel]
    assert np.all((mid.C1[sel] >= np.minimum(lo, hi) * (1 - 1e-9))
                  & (mid.C1[sel] <= np.maximum(lo, hi) * (1 + 1e-9)))


def test_unavailable_fractional_method_skips_the_family():
    fam = S.Family("tmp", 0.0, 0.0, {}, ({"lam": 0.5},), fractional_method="no-such-method")
    fr = simulation.solve_family(fam, np.linspace(0, 10, 5))
    assert fr.skipped and "no-such-method" in fr.skipped and fr.curves == []


def test_typo_list_eq9_equal_fragment_term():
    """The corrected equal-fragment birth term N^2 k (Nx)^nu c(Nx) conserves mass, the printed
    N k (xN)^nu c(x) does not (checked by quadrature on a test density)."""
    from scipy.integrate import quad

    assert any(w.startswith("Eq. 9") for w, *_ in S.TYPOS)
    N, nu = 3, 0.5
    c = lambda x: x * math.exp(-x)  # noqa: E731
    loss = quad(lambda x: x * x ** nu * c(x), 0, math.inf)[0]  # mass broken per unit time
    corrected = quad(lambda x: x * N ** 2 * (N * x) ** nu * c(N * x), 0, math.inf)[0]
    printed = quad(lambda x: x * N * (N * x) ** nu * c(x), 0, math.inf)[0]
    assert corrected == pytest.approx(loss, rel=1e-10)
    assert abs(printed / loss - 1) > 0.5
    # and the fragment number: N fragments per break
    n_loss = quad(lambda x: x ** nu * c(x), 0, math.inf)[0]
    n_born = quad(lambda x: N ** 2 * (N * x) ** nu * c(N * x), 0, math.inf)[0]
    assert n_born == pytest.approx(N * n_loss, rel=1e-10)


def test_typo_table_is_complete_and_self_contained():
    wheres = [w for w, *_ in S.TYPOS]
    for must in ("Eq. 5a", "Eq. 10", "Eq. 11", "Eq. 17", "Eq. 21", "Eq. 24", "Eq. 38",
                 "Table 1 title", "Figs. 3c, 3d"):
        assert must in wheres
    assert wheres.count("Eq. 22") == 2  # alpha and beta
    assert all(len(row) == 4 and all(row) for row in S.TYPOS)
