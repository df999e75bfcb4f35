"""Quadrature method of moments (method "qmom") against independent references.

* integer exponents: the moment ODEs / closed forms (exact moment equations);
* λ = 2/3 with attachment and detachment only: the exact master equation of the same
  continuous model on integer sizes (sizes stay on the integers when they start there);
* fractional ν with breakage into equal halves only: the exact generation-by-generation ODEs;
* a narrow population: dξ/dθ = -(1 - S) ξ^λ, the one-node limit;
* convergence in K on the Figure 2 families with λ = 2/3.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import granmix
from granmix.cli import main as cli_main
from granmix.errors import ParameterError
from granmix.model import MixingModel
from granmix.result import STOPPED_CAVG, STOPPED_UNREALIZABLE, SUCCESS
from granmix.solvers import choose_method
from granmix.solvers import qmom as qmom_module

GRID = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 80)])


def qmom(model, theta=GRID, **kw):
    kw.setdefault("error_estimate", False)
    return granmix.solve(model, theta, method="qmom", **kw)


# --- integer exponents: exact against the moment equations ---------------------------------
@pytest.mark.parametrize("nu,lam", [(0, 0), (0, 1), (1, 0), (1, 1)])
@pytest.mark.parametrize("nodes", [2, 4])
def test_integer_exponents_match_moment_solution(nu, lam, nodes):
    model = MixingModel(nu=nu, lam=lam)
    res = qmom(model, nodes=nodes)
    assert res.stopped_at is not None and res.theta.size > 40
    ref = granmix.solve(model, res.theta, method="moments")
    np.testing.assert_allclose(res.C0, ref.C0, rtol=1e-8, atol=0)
    np.testing.assert_allclose(res.C1, ref.C1, rtol=1e-8, atol=0)
    if nu == 0:  # the C2 equation closes for nu = 0: exact too
        np.testing.assert_allclose(res.C2, ref.C2, rtol=1e-8, atol=0)


def test_one_node_meets_the_closed_form_horizon():
    """K = 1 is the monodisperse closure, exact for C0 and C1 when nu = lam = 0: it must stop
    exactly where the closed forms put C_avg = 1."""
    model = MixingModel(nu=0, lam=0)
    res = qmom(model, nodes=1)
    closed = granmix.solve(model, [0.0, 1e4], method="analytic")
    assert res.status == STOPPED_CAVG
    assert res.stopped_at == pytest.approx(closed.horizon, rel=1e-8)
    assert res.horizon == res.stopped_at


def test_random_binary_moments_become_unrealizable():
    """nu = lam = 0, random binary kernel: exact moments, but they stop being those of a
    distribution on sizes >= 0 before C_avg reaches 1 (the issue quotes 800-900, C_avg 3-6)."""
    model = MixingModel(nu=0, lam=0, kernel="random-binary")
    res = qmom(model, nodes=4)
    assert res.status == STOPPED_UNREALIZABLE
    assert 700 < res.stopped_at < 950
    assert "node reached zero or negative size" in res.message
    assert 3 < res.Cavg[-1] < 10
    # the stop is not the validity horizon: C^avg is still above one particle
    assert res.validity_horizon is None and res.horizon is None
    assert res.stop_reason == res.message
    assert len(res.theta_requested) == GRID.size
    assert res.theta[-1] <= res.stopped_at < GRID[res.theta.size]
    # the exact moments cross C_avg = 1 only later
    assert granmix.solve(model, [0.0, 1e4], method="analytic").horizon > res.stopped_at


# --- lambda = 2/3 against the master equation on integer sizes ---------------------------------
def master_equation_moments(xi0, lam, theta, extra=150):
    """Attachment (rate S i^lam, i -> i+1) and detachment (rate i^lam, i -> i-1) on sizes
    0..xi0+extra, started from one size: the continuous model keeps integer sizes integer."""
    c00 = 1.0 / xi0
    sizes = np.arange(xi0 + extra + 1, dtype=float)
    rate = sizes ** lam

    def rhs(t, n):
        S = 1.0 - sizes @ n
        dn = -(S + 1.0) * rate * n
        dn[1:] += S * rate[:-1] * n[:-1]
        dn[:-1] += rate[1:] * n[1:]
        return dn

    n0 = np.zeros(sizes.size)
    n0[xi0] = c00
    sol = solve_ivp(rhs, (0, theta[-1]), n0, t_eval=theta, method="DOP853", rtol=1e-12,
                    atol=1e-18)
    assert sol.y[-1].max() < 1e-8 * c00  # truncation at the top size is negligible
    return sol.y.sum(0), sizes @ sol.y


XI0, LAM_SURFACE = 30, 2 / 3
THETA_LATTICE = np.linspace(0.0, 40.0, 21)
#: attachment and detachment only, from one integer size
LATTICE_MODEL = MixingModel(alpha=0, beta=0, lam=LAM_SURFACE, c00=1 / XI0, aggregation=False,
                            breakage=False)


def test_two_thirds_attachment_detachment_converges_to_master_equation():
    xi0, theta, model = XI0, THETA_LATTICE, LATTICE_MODEL
    C0, C1 = master_equation_moments(xi0, LAM_SURFACE, theta)
    errors = []
    for k in (2, 3, 4, 5, 6):
        res = qmom(model, theta, nodes=k)
        assert res.status == SUCCESS
        np.testing.assert_allclose(res.C0, 1 / xi0, rtol=1e-12)  # no breakage: C0 fixed
        np.testing.assert_allclose(C0, 1 / xi0, rtol=1e-9)
        errors.append(np.max(np.abs(res.C1 / C1 - 1)))
    errors = np.array(errors)
    assert np.all(np.diff(errors) < 0), errors
    assert errors[-1] < 1e-2
    order = -np.polyfit(np.log([2, 3, 4, 5, 6]), np.log(errors), 1)[0]
    assert order > 1.5, order


def test_error_estimate_tracks_true_error():
    theta, model = THETA_LATTICE, LATTICE_MODEL
    _, C1 = master_equation_moments(XI0, LAM_SURFACE, theta)
    res = qmom(model, theta, nodes=4, error_estimate=True)
    true = np.abs(res.C1 - C1)[5:]
    est = res.extra["C1_err"][5:]
    assert np.all(est > 0)
    assert np.all(est < true) and np.all(true < 5 * est)
    # it is the K vs K+1 difference, computed here independently
    other = qmom(model, theta, nodes=5)
    np.testing.assert_allclose(res.extra["C1_err"], np.abs(res.C1 - other.C1), rtol=1e-12,
                               atol=1e-300)
    np.testing.assert_allclose(res.extra["C0_err"], np.abs(res.C0 - other.C0), rtol=1e-12,
                               atol=1e-300)
    assert res.extra["C1_err"][0] == 0.0


# --- fractional nu against exact breakage into equal halves ---------------------------------
def test_fractional_nu_breakage_converges_to_generation_odes():
    nu, beta, xi0, gens = 0.5, 0.05, 1e4, 40
    sizes = xi0 / 2.0 ** np.arange(gens)
    rate = beta * sizes ** nu

    def rhs(t, n):
        d = -rate * n
        d[1:] += 2 * rate[:-1] * n[:-1]
        return d

    theta = np.linspace(0.0, 2.0, 11)
    n0 = np.zeros(gens)
    n0[0] = 1e-4
    ref = solve_ivp(rhs, (0, 2.0), n0, t_eval=theta, method="LSODA", rtol=1e-12, atol=1e-24)
    C0 = ref.y.sum(0)
    model = MixingModel(alpha=0, beta=beta, nu=nu, kernel="equal", daughters=2, c00=1e-4,
                        aggregation=False, attachment=False, detachment=False)
    errors = []
    for k in (1, 2, 3, 4, 5, 6):
        res = qmom(model, theta, nodes=k)
        np.testing.assert_allclose(res.C1, 1.0, rtol=1e-9)  # breakage conserves mass
        errors.append(np.max(np.abs(res.C0 / C0 - 1)))
    assert np.all(np.diff(errors) < 0), errors
    assert errors[-1] < 3e-3 and errors[-1] < errors[0] / 30


# --- the narrow-population limit -------------------------------------------------------------
def narrow_size(model, theta):
    """dξ/dθ = -(1 - S) ξ^lam with S = C1_0 - C0_0 ξ (no breakage, no aggregation)."""
    sol = solve_ivp(lambda t, x: -(1 - model.c10 + model.c00 * x) * x ** model.lam,
                    (0, theta[-1]), [model.cavg0], t_eval=theta, method="LSODA", rtol=1e-12,
                    atol=1e-12 * model.cavg0)
    return sol.y[0]


@pytest.mark.parametrize("c00", [1e-3, 1e-4, 1e-6])
def test_narrow_population_shrinks_as_xi_to_the_lambda(c00):
    model = MixingModel(alpha=0.0, beta=0.0, lam=2 / 3, c00=c00, aggregation=False,
                        breakage=False)
    theta = np.linspace(0.0, 30.0, 16)
    xi = narrow_size(model, theta)
    one = qmom(model, theta, nodes=1)  # one node is exactly the narrow population
    np.testing.assert_allclose(one.Cavg, xi, rtol=1e-8)
    res = qmom(model, theta, nodes=4)
    dev = np.abs(res.Cavg / xi - 1)
    # the first correction to C^(lam) is lam(lam-1)/2 (polydispersity - 1)
    assert np.all(dev <= 0.1 * (res.polydispersity - 1) + 1e-9)


def test_narrow_population_limit_is_approached_as_clusters_grow():
    devs = []
    for c00 in (1e-3, 1e-4, 1e-6):
        model = MixingModel(alpha=0.0, beta=0.0, lam=2 / 3, c00=c00, aggregation=False,
                            breakage=False)
        theta = np.linspace(0.0, 30.0, 16)
        devs.append(np.max(np.abs(qmom(model, theta, nodes=4).Cavg / narrow_size(model, theta)
                                  - 1)))
    assert devs[0] > 10 * devs[1] > 100 * devs[2]


# --- convergence in K on the Figure 2 families, lambda = 2/3 ---------------------------------
@pytest.mark.parametrize("nu", [0.0, 1 / 3, 2 / 3, 1.0])
def test_figure2_families_converge_in_nodes(nu):
    model = MixingModel(alpha=10, beta=0.05, daughters=2, nu=nu, lam=2 / 3)
    runs = {k: qmom(model, nodes=k) for k in (2, 3, 4, 5, 6)}
    for res in runs.values():
        assert res.status == STOPPED_CAVG  # every solve reaches its horizon cleanly
        assert np.all(np.isfinite(res.C2)) and np.all(res.C0 > 0)
    t_probe = [0.1 * runs[2].stopped_at, 0.5 * runs[2].stopped_at]

    def at(res, t):
        return np.exp(np.interp(np.log(t), np.log(res.theta[1:]), np.log(res.C1[1:])))

    changes = [max(abs(at(runs[k], t) / at(runs[k + 1], t) - 1) for t in t_probe)
               for k in (2, 3, 4, 5)]
    assert np.all(np.diff(changes) < 0), changes
    assert changes[2] < 0.03  # K = 4 (the default) vs 5
    horizons = [runs[k].stopped_at for k in (2, 3, 4, 5, 6)]  # later with K, converging
    assert np.all(np.diff(horizons) > 0) and np.all(np.diff(np.diff(horizons)) < 0)


def test_default_is_fast_path_and_carries_error_estimate():
    model = MixingModel(nu=0.5, lam=0.6667)
    assert choose_method(model) == "qmom"
    res = granmix.solve(model, GRID)
    assert res.method == "qmom" and res.settings["nodes"] == 4
    assert set(res.extra) >= {"C0_err", "C1_err", "nodes_used"}
    assert np.all(res.extra["C1_err"] >= 0) and np.all(np.isfinite(res.extra["C1_err"]))
    assert res.extra["nodes_used"][0] == 1  # the single initial size: one node
    assert res.extra["nodes_used"][-1] == 4


# --- robustness ---------------------------------------------------------------------------
ODD_MODELS = [
    dict(alpha=0.0),  # C0 grows without aggregation
    dict(c10=2.0, nu=0.5, lam=2 / 3),  # incomplete mixing
    dict(c10=0.5),
    dict(c00=1e-12, nu=0.5, lam=2 / 3),  # moments spanning 1e-12 .. 1e72
    dict(nu=2.5, lam=1.5),
    dict(kernel="sum", q=2.0, daughters=3, nu=0.5, lam=2 / 3),
    dict(alpha=0.001, beta=1.0, daughters=30, nu=1 / 3, lam=2 / 3),  # Fig. 3c rates
    dict(alpha=0.0, beta=0.0, nu=0.5, lam=2 / 3, aggregation=False, breakage=False,
         attachment=False),
]


@pytest.mark.parametrize("kw", ODD_MODELS)
def test_never_nan_never_negative(kw):
    res = qmom(MixingModel(**kw), nodes=4, error_estimate=True)
    assert res.status in (SUCCESS, STOPPED_CAVG, STOPPED_UNREALIZABLE) or \
        res.status.startswith("stopped")
    for col in res.columns().values():
        assert np.all(np.isfinite(col))
    assert np.all(res.C0 >= 0) and np.all(res.C1 >= 0)
    if res.stopped_at is not None:
        assert res.message and res.stop_reason
        if res.status == STOPPED_CAVG:
            assert res.validity_horizon == res.stopped_at
        assert np.all(res.theta <= res.stopped_at)


def test_work_cap_stops_with_a_message():
    res = qmom(MixingModel(nu=0.5, lam=2 / 3), nodes=4, max_steps=5)
    assert res.status == STOPPED_UNREALIZABLE
    assert "work limit" in res.message and res.stopped_at > 0


def test_inversion_exceptions_become_an_early_stop(monkeypatch):
    system_cls = qmom_module.QMOMSystem
    original = system_cls.rhs

    def flaky(self, t, y):
        if self.nfev > 50:
            raise np.linalg.LinAlgError("eigenvalues did not converge")
        return original(self, t, y)

    monkeypatch.setattr(system_cls, "rhs", flaky)
    res = qmom(MixingModel(nu=0.5, lam=2 / 3), nodes=3)
    assert res.status == STOPPED_UNREALIZABLE
    assert "inversion failed" in res.message
    assert np.all(np.isfinite(res.C1))


@pytest.mark.parametrize("opts", [dict(nodes=0), dict(nodes=13), dict(nodes=2.5),
                                  dict(nodes="x"), dict(rtol=0.0), dict(rtol=0.5),
                                  dict(rtol=1e-20), dict(error_estimate="yes"),
                                  dict(max_steps=0), dict(order=2)])
def test_bad_options_raise_one_line(opts):
    with pytest.raises(ParameterError) as info:
        granmix.solve(MixingModel(nu=0.5, lam=2 / 3), [0, 1], method="qmom", **opts)
    assert "\n" not in str(info.value)


# --- quadrature inversion -----------------------------------------------------------------
def test_gauss_quadrature_recovers_discrete_measures():
    from granmix.numerics.quadrature import REALIZABLE, gauss_quadrature

    rng = np.random.default_rng(7)
    for k in (1, 2, 3, 4, 5):
        for scale in (1.0, 1e12):
            x = np.sort(rng.uniform(0.2, 4.0, k)) * scale
            w = rng.uniform(0.1, 1.0, k) * 1e-6
            m = [(w * x ** n).sum() for n in range(2 * k)]
            nodes, weights, flag = gauss_quadrature(m)
            assert flag == REALIZABLE and nodes.size == k
            np.testing.assert_allclose(nodes, x, rtol=1e-6)
            np.testing.assert_allclose(weights, w, rtol=1e-5)


def test_gauss_quadrature_degenerate_and_unrealizable_sets():
    from granmix.numerics import quadrature as q

    delta = [1e-4 * 1e4 ** n for n in range(8)]  # Eq. 13: one cluster size
    nodes, weights, flag = q.gauss_quadrature(delta)
    assert flag == q.REALIZABLE and nodes.size == 1
    assert nodes[0] == pytest.approx(1e4) and weights[0] == pytest.approx(1e-4)
    two = [0.5 * 1.0 ** n + 0.5 * 3.0 ** n for n in range(8)]  # two points, 4 asked
    nodes, _, flag = q.gauss_quadrature(two)
    assert flag == q.REALIZABLE and np.allclose(nodes, [1.0, 3.0])
    assert q.gauss_quadrature([1.0, 1.0, 0.9, 1.0])[2] == q.NEGATIVE_B  # variance < 0
    neg = [0.5 * (-1.0) ** n + 0.5 * 3.0 ** n for n in range(4)]  # a node at -1
    assert q.gauss_quadrature(neg)[2] == q.NEGATIVE_NODE
    assert q.gauss_quadrature([1.0, 1.0, math.nan, 2.0])[2] == q.NOT_FINITE


def test_golub_welsch_matches_dense_eigensolver():
    from granmix.numerics.quadrature import golub_welsch

    rng = np.random.default_rng(3)
    for k in (2, 3, 5, 8):
        a = rng.uniform(-2, 2, k)
        b = np.concatenate([[1.0], rng.uniform(0.1, 2, k - 1)])
        jac = np.diag(a) + np.diag(np.sqrt(b[1:]), 1) + np.diag(np.sqrt(b[1:]), -1)
        vals, vecs = np.linalg.eigh(jac)
        nodes, v0sq, ok = golub_welsch(a, b, k)
        order = np.argsort(nodes)
        assert ok
        np.testing.assert_allclose(nodes[order], vals, atol=1e-12)
        np.testing.assert_allclose(v0sq[order], vecs[0] ** 2, atol=1e-12)


# --- CLI ----------------------------------------------------------------------------------
def test_cli_fractional_exponents_stop_and_warn(capsys):
    code = cli_main(["solve", "--nu", "0.5", "--lam", "0.6667", "--method", "qmom", "--nodes",
                     "3", "--theta-max", "1e4", "--points", "9", "--log"])
    out, err = capsys.readouterr()
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0].startswith("theta,C0,C1,S,Cavg") and "C1_err" in lines[0]
    assert 2 < len(lines) - 1 < 10  # rows past the horizon omitted
    assert "stopped: mean cluster size below one particle" in err and "omitted" in err
    assert "nan" not in out.lower()


@pytest.mark.parametrize("method", ["analytic", "moments"])
def test_cli_integer_methods_refuse_fractional_exponents(capsys, method):
    code = cli_main(["solve", "--nu", "0.5", "--lam", "0.6667", "--method", method,
                     "--theta", "0,1"])
    _, err = capsys.readouterr()
    assert code == 2 and "qmom" in err and len(err.strip().splitlines()) == 1


def test_cli_nodes_option_validated(capsys):
    code = cli_main(["solve", "--lam", "0.6667", "--method", "qmom", "--nodes", "0",
                     "--theta", "0,1"])
    _, err = capsys.readouterr()
    assert code == 2 and "nodes" in err


def test_cli_help_lists_nodes(capsys):
    with pytest.raises(SystemExit):
        cli_main(["solve", "--help"])
    assert "--nodes" in capsys.readouterr().out


# --- the convergence study behind the default K ------------------------------------------
def test_convergence_study_rows_and_tables():
    from granmix.studies.qmom_convergence import family_table, run_family, summary_table

    rows = run_family(0.5, 0.25, nodes=(2, 3, 4))
    assert [r["K"] for r in rows] == [2, 3, 4]
    assert rows[0]["dC1"] > rows[1]["dC1"] > 0 and "dC1" not in rows[2]
    assert all(r["limit"] == "Cavg<1" for r in rows)
    assert "| 3 |" in summary_table(rows)
    assert "| 0.5 | 0.25 |" in family_table(rows, k=3)


@pytest.mark.slow
def test_convergence_study_full():
    from granmix.studies.qmom_convergence import main

    text = main()
    assert text.count("Cavg<1") == 12 and "| 6 |" in text
