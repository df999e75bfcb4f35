"""Exact stochastic simulation (method "kmc") against exact means, invariants and the CLI.

Every reference here is independent of the simulation: closed forms (Poisson and binomial
pure death), the Kolmogorov forward equations of small Markov chains (scipy expm), the
linear mean equations of pure breakage built from scipy's beta-binomial, and the
martingale property of event counts. Tolerances are multiples of the ensemble's standard
error, with fixed seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, linalg, stats

import granmix
from granmix.errors import ParameterError
from granmix.solvers import _kmc_numba as K
from granmix.solvers import kmc

OFF = dict(detachment=False, attachment=False, aggregation=False, breakage=False)


def run_kmc(model, theta, **opts):
    opts = {"workers": 1, "progress": False, "seed": 12345, **opts}
    return granmix.solve(model, theta, method="kmc", **opts)


def assert_mean(result, name, exact, k=4.5):
    """|ensemble mean - exact| <= k standard errors.

    Plus a floor of three counts over the ensemble, 3/(R Ω), for rows where the events are
    so rare that the sample standard error is 0.
    """
    mean = result.columns()[name]
    sem = result.extra[f"{name}_sem"]
    floor = 3.0 / (result.settings["runs"] * result.settings["omega"])
    err = np.abs(mean - exact)
    bad = err > k * sem + floor
    assert not bad.any(), (name, result.theta[bad], mean[bad], np.asarray(exact)[bad],
                           sem[bad])


# --- pure detachment: each cluster is a pure-death process ----------------------------------
def death_chain_moments(i0, lam, theta):
    """Mean alive indicator and size of one cluster of i0 losing particles at rate j^lam."""
    sizes = np.arange(i0, 1, -1)            # states i0, ..., 2, then 0 (gone)
    n = sizes.size + 1
    Q = np.zeros((n, n))
    for a, j in enumerate(sizes):
        Q[a, a] = -float(j) ** lam
        Q[a, a + 1] = float(j) ** lam       # j -> j-1 (2 -> gone)
    alive, size = [], []
    for t in theta:
        p = linalg.expm(Q.T * t)[:, 0]
        alive.append(p[:-1].sum())
        size.append((p[:-1] * sizes).sum())
    return np.array(alive), np.array(size)


def test_death_chain_reference_matches_closed_forms():
    """The expm reference reproduces the Poisson (lam=0) and binomial (lam=1) closed forms."""
    i0, theta = 12, np.array([0.5, 3.0, 9.0])
    alive, size = death_chain_moments(i0, 0.0, theta)
    k = np.arange(i0 - 1)[:, None]
    pk = stats.poisson.pmf(k, theta)
    np.testing.assert_allclose(alive, pk.sum(0), rtol=1e-10)
    np.testing.assert_allclose(size, ((i0 - k) * pk).sum(0), rtol=1e-10)
    alive, size = death_chain_moments(i0, 1.0, theta)
    j = np.arange(2, i0 + 1)[:, None]
    pj = stats.binom.pmf(j, i0, np.exp(-theta))
    np.testing.assert_allclose(alive, pj.sum(0), rtol=1e-10)
    np.testing.assert_allclose(size, (j * pj).sum(0), rtol=1e-10)


@pytest.mark.parametrize("lam", [0.0, 1.0, 2.0 / 3.0])
def test_pure_detachment_against_pure_death(lam):
    i0, clusters = 40, 50
    model = granmix.MixingModel(**{**OFF, "detachment": True}, lam=lam, c00=1.0 / i0, c10=1.0)
    theta = np.array([0.0, 1.0, 5.0, 15.0, 30.0]) / (1.0 if lam == 0 else 4.0)
    res = run_kmc(model, theta, particles=i0 * clusters, runs=40)
    alive, size = death_chain_moments(i0, lam, theta)
    omega = i0 * clusters  # C1_0 = 1
    assert_mean(res, "C0", clusters * alive / omega)
    assert_mean(res, "C1", clusters * size / omega)
    # mass balance in every run, and no attachment events
    traj = run_kmc(model, theta, particles=i0 * clusters, runs=3, trajectories=True)
    ds = traj.trajectories
    np.testing.assert_allclose(ds.S + ds.C1, model.c10, rtol=0, atol=1e-12)
    assert traj.counters["events_attachment"] == 0


def test_all_runs_extinct_give_zeros_and_the_exact_extinction_time():
    """Without attachment every cluster dies; Cavg of empty runs is 0, never NaN."""
    i0, clusters, runs = 10, 10, 200
    model = granmix.MixingModel(**{**OFF, "detachment": True}, c00=1.0 / i0)
    theta = np.array([0.0, 5.0, 200.0])
    res = run_kmc(model, theta, particles=i0 * clusters, runs=runs, trajectories=True)
    cols = res.columns()
    for name in ("C0", "C1", "Cavg", "Cavg_norm"):
        assert np.all(np.isfinite(cols[name]))
        assert cols[name][-1] == 0.0
    assert cols["S"][-1] == pytest.approx(1.0)
    assert res.counters["extinct_runs"] == runs
    # a run ends at the last of its clusters' deaths: max of `clusters` Gamma(i0 - 1) times
    ext = res.trajectories.extinction_time.values
    F = stats.gamma(i0 - 1).cdf
    exact = integrate.quad(lambda t: 1.0 - F(t) ** clusters, 0, np.inf)[0]
    assert abs(ext.mean() - exact) < 4 * ext.std(ddof=1) / math.sqrt(runs)


# --- pure constant-kernel aggregation -----------------------------------------------------
def test_pure_aggregation_against_the_cluster_number_chain():
    """M -> M-1 at rate alpha M(M-1)/Omega: the exact finite-system mean, mass conserved."""
    i0, clusters, alpha = 20, 60, 10.0
    model = granmix.MixingModel(**{**OFF, "aggregation": True}, alpha=alpha, c00=1.0 / i0)
    omega = float(i0 * clusters)
    theta = np.array([0.0, 2.0, 10.0, 40.0, 200.0])
    res = run_kmc(model, theta, particles=i0 * clusters, runs=60)
    m = np.arange(clusters, 0, -1)
    n = m.size
    Q = np.zeros((n, n))
    for a, mm in enumerate(m[:-1]):
        rate = alpha * mm * (mm - 1) / omega
        Q[a, a], Q[a, a + 1] = -rate, rate
    exact = np.array([(linalg.expm(Q.T * t)[:, 0] * m).sum() for t in theta]) / omega
    assert_mean(res, "C0", exact)
    assert np.all(res.C1 == model.c10) and np.all(res.extra["C1_sem"] == 0)
    # Smoluchowski's mean field C0_0/(1 + alpha C0_0 theta) aggregates a little faster, by a
    # relative O(1/M) while many clusters are left (the chain's rate has M(M-1), not M^2)
    smol = model.c00 / (1 + alpha * model.c00 * theta)
    early = (theta > 0) & (theta <= 10)
    gap = exact[early] / smol[early] - 1
    assert np.all(gap > 0) and np.all(gap < 1 / (smol[early] * omega))


# --- pure breakage: linear mean equations --------------------------------------------------
def breakage_mean(model, i0, clusters, theta):
    """Mean cluster counts of a branching process: dn_j/dθ = β Σ_i i^ν n_i (p_j(i) - δ_ij)."""
    kern = model.fragmentation_kernel
    sizes = np.arange(2, i0 + 1)
    A = np.zeros((sizes.size, sizes.size))
    for col, i in enumerate(sizes):
        rate = model.beta * float(i) ** model.nu
        pmf = kern.expected_part_counts(int(i))
        A[:i - 1, col] += rate * pmf[2:i + 1]
        A[col, col] -= rate
    n0 = np.zeros(sizes.size)
    n0[-1] = clusters
    n = np.array([linalg.expm(A * t) @ n0 for t in theta])
    return n.sum(1), n @ sizes


@pytest.mark.parametrize("kernel,N,q,nu", [
    ("random-binary", 2, 1.0, 0.0),
    ("random-binary", 2, 1.0, 1.0),
    ("product", 3, 0.5, 1.0),
    ("sum", 3, 2.0, 0.0),
    ("equal", 2, 1.0, 1.0),
])
def test_pure_breakage_against_linear_mean_equations(kernel, N, q, nu):
    i0, clusters = 48, 40
    model = granmix.MixingModel(**{**OFF, "breakage": True}, beta=0.2, nu=nu, daughters=N,
                                kernel=kernel, q=q, c00=1.0 / i0)
    omega = float(i0 * clusters)
    theta = np.array([0.0, 0.3, 1.0, 3.0]) * (1.0 if nu else 10.0)
    res = run_kmc(model, theta, particles=i0 * clusters, runs=40)
    number, mass = breakage_mean(model, i0, clusters, theta)
    assert_mean(res, "C0", number / omega)
    assert_mean(res, "C1", mass / omega)


# --- event counts against the integrated rates ---------------------------------------------
def test_event_counts_match_the_integrated_rates():
    """N_k(θ) - ∫ r_k dθ is a martingale with variance E ∫ r_k dθ, for each channel k."""
    model = granmix.MixingModel(alpha=10.0, beta=0.05, nu=1.0, lam=2.0 / 3.0, daughters=3,
                                kernel="product", q=2.0, c00=1e-2)
    res = run_kmc(model, np.linspace(0, 40, 5), particles=10**4, runs=12, diagnostics=True)
    c = res.counters
    assert c["events_rejected"] > 0  # the class majorants were exercised
    for name in ("detachment", "attachment", "aggregation", "breakage"):
        n, lam_int = c[f"events_{name}"], c[f"compensator_{name}"]
        assert lam_int > 100
        assert abs(n - lam_int) < 4.5 * math.sqrt(lam_int), (name, n, lam_int)


# --- the data structure ---------------------------------------------------------------------
@pytest.mark.parametrize("lam,nu", [(0.0, 0.0), (2.0 / 3.0, 1.0), (0.0, 1.0)])
def test_size_classes_stay_consistent(lam, nu):
    model = granmix.MixingModel(alpha=10.0, beta=0.5, nu=nu, lam=lam, daughters=3, c00=1e-2)
    system = kmc.System.of(model, 4000)
    spec = kmc.KernelSpec.of(model, system)
    run = kmc.Run(spec, np.array([0.0, 1e3]), kmc.run_seeds(3, 1)[1][0])
    n_classes = spec.n_classes
    for _ in range(60):
        run.advance(max_events=500)
        start, sz = run.start, run.sz
        assert np.all(np.diff(start) >= 0) and start[0] == 0
        sizes = sz[:start[-1]]
        assert np.all(sizes >= 2)
        assert sizes.sum() + run.istate[K.I_FREE] == system.particles
        if n_classes > 1:
            for c in range(n_classes):
                block = sz[start[c]:start[c + 1]]
                assert np.all((block >= 2 ** (c + 1)) & (block < 2 ** (c + 2)))
        if run.done:
            break


def test_segmented_run_draws_the_same_numbers():
    model = granmix.MixingModel(lam=2.0 / 3.0, nu=1.0, c00=1e-2)
    spec = kmc.KernelSpec.of(model, kmc.System.of(model, 2000))
    theta = np.linspace(0, 20, 11)
    seed = kmc.run_seeds(7, 1)[1][0]
    whole = kmc.simulate(spec, theta, seed)
    run = kmc.Run(spec, theta, seed)
    while not run.done:
        run.advance(max_events=37)
    np.testing.assert_array_equal(whole[0], run.clusters)
    np.testing.assert_array_equal(whole[1], run.free)
    np.testing.assert_array_equal(whole[2], run.counters())


def test_split_counts_follow_the_kernel():
    """The numba Dirichlet-multinomial split against scipy's beta-binomial part counts."""
    for kernel, N, q in [("product", 3, 0.5), ("sum", 4, 2.0), ("equal", 3, 1.0)]:
        model = granmix.MixingModel(kernel=kernel, daughters=N, q=q)
        spec = kmc.KernelSpec.of(model, kmc.System.of(model.with_(c00=0.5), 2))
        i, draws = 9, 20000
        counts = K.sample_splits(i, draws, spec.n_parts, spec.family, spec.q,
                                 np.array([1, 2, 3, 4], dtype=np.uint64), 11)
        assert np.all(counts.sum(1) == i)
        observed = np.array([(counts == j).sum() for j in range(i + 1)]) / draws
        expected = model.fragmentation_kernel.expected_part_counts(i)
        se = np.sqrt(expected * N / draws) + 1e-9
        assert np.all(np.abs(observed - expected) < 5 * se), (kernel, observed, expected)


# --- ensemble statistics, seeds, workers ----------------------------------------------------
def test_ensemble_columns_and_delta_method():
    model = granmix.MixingModel(c00=1e-2)
    theta = np.array([0.0, 5.0, 50.0, 300.0])
    res = run_kmc(model, theta, particles=2000, runs=30, trajectories=True)
    ds = res.trajectories
    R = ds.sizes["run"]
    np.testing.assert_allclose(res.C0, ds.C0.mean("run"))
    np.testing.assert_allclose(res.Cavg, res.C1 / res.C0)  # ratio of the means
    np.testing.assert_allclose(res.extra["C0_sem"], ds.C0.std("run", ddof=1) / math.sqrt(R),
                               atol=1e-15)
    # θ = 0: every run is in the initial state, and the columns say so exactly
    assert res.C0[0] == model.c00 and res.Cavg[0] == model.cavg0
    assert all(res.extra[f"{q}_sem"][0] == 0 for q in kmc.ENSEMBLE_QUANTITIES)
    np.testing.assert_allclose(res.extra["C1_lo"], ds.C1.quantile(0.025, "run"))
    np.testing.assert_allclose(res.extra["S_hi"], ds.S.quantile(0.975, "run"))
    # jackknife standard error of the ratio of means, independent of the delta method
    c0, c1 = ds.C0.values, ds.C1.values
    loo = (c1.sum(0) - c1) / (c0.sum(0) - c0)
    jack = np.sqrt((R - 1) / R * ((loo - loo.mean(0)) ** 2).sum(0))
    np.testing.assert_allclose(res.extra["Cavg_sem"][1:], jack[1:], rtol=0.1)
    cols = res.columns()
    for q in kmc.ENSEMBLE_QUANTITIES:
        for suffix in ("_lo", "_hi", "_sem"):
            assert cols[q + suffix].shape == theta.shape
        assert np.all(cols[q + "_lo"] <= cols[q + "_hi"])
    assert res.horizon is None


def test_same_seed_same_numbers_whatever_the_workers():
    model = granmix.MixingModel(c00=1e-2)
    theta = np.array([0.0, 10.0, 100.0])
    a = run_kmc(model, theta, particles=1000, runs=5, seed=42)
    b = run_kmc(model, theta, particles=1000, runs=5, seed=42, workers=2)
    c = run_kmc(model, theta, particles=1000, runs=5, seed=43)
    for name, col in a.columns().items():
        np.testing.assert_array_equal(col, b.columns()[name])
    assert not np.array_equal(a.C0, c.C0)
    assert a.settings["seed"] == 42 and a.counters == b.counters


def test_fresh_seed_is_recorded_and_reproduces():
    model = granmix.MixingModel(c00=1e-2)
    theta = np.array([0.0, 10.0])
    a = run_kmc(model, theta, particles=1000, runs=2, seed=None)
    b = run_kmc(model, theta, particles=1000, runs=2, seed=a.settings["seed"])
    np.testing.assert_array_equal(a.C0, b.C0)


def test_single_run_has_bands_but_no_sem():
    res = run_kmc(granmix.MixingModel(c00=1e-2), [0.0, 10.0], particles=1000, runs=1)
    assert "C0_lo" in res.extra and "C0_sem" not in res.extra
    np.testing.assert_array_equal(res.extra["C0_lo"], res.C0)


@pytest.mark.parametrize("kw,match", [
    (dict(particles=1001), "multiple of the initial cluster size 100"),
    (dict(particles=0), "particles must be an integer >= 2"),
    (dict(particles=2.5), "particles must be an integer"),
    (dict(particles=10**9), "particles must be <="),
    (dict(runs=0), "runs must be an integer >= 1"),
    (dict(seed=-1), "seed must be an integer >= 0"),
    (dict(workers=0), "workers must be an integer >= 1"),
    (dict(trajectories=3), "trajectories must be"),
])
def test_bad_options_are_refused(kw, match):
    model = granmix.MixingModel(c00=1e-2)
    with pytest.raises(ParameterError, match=match):
        run_kmc(model, [0.0, 1.0], **{"particles": 1000, **kw})


def test_non_integer_initial_clusters_are_refused():
    with pytest.raises(ParameterError, match="initial cluster size C1_0/C0_0 = 3.333"):
        run_kmc(granmix.MixingModel(c00=0.3), [0.0, 1.0], particles=1000)
    with pytest.raises(ParameterError, match="must be >= 2 particles"):
        run_kmc(granmix.MixingModel(c00=1.0), [0.0, 1.0], particles=1000)


def test_trajectories_written_to_csv_and_netcdf(tmp_path):
    import pandas as pd
    import xarray as xr

    model = granmix.MixingModel(c00=1e-2)
    theta = [0.0, 1.0, 10.0]
    res = run_kmc(model, theta, particles=1000, runs=3, trajectories=str(tmp_path / "t.csv"))
    df = pd.read_csv(tmp_path / "t.csv")
    assert list(df.columns) == ["run", "theta", "C0", "C1", "S", "Cavg", "Cavg_norm"]
    assert len(df) == 9
    np.testing.assert_allclose(df.C0.values, res.trajectories.C0.values.ravel())
    run_kmc(model, theta, particles=1000, runs=3, trajectories=str(tmp_path / "t.nc"))
    with xr.open_dataset(tmp_path / "t.nc", engine="scipy") as ds:
        np.testing.assert_allclose(ds.C1.values, res.trajectories.C1.values)


# --- CLI ------------------------------------------------------------------------------------
def test_cli_solve_kmc(tmp_path, capsys):
    from granmix.cli import main

    out = tmp_path / "kmc.csv"
    argv = ["solve", "--method", "kmc", "--particles", "1e3", "--runs", "3", "--seed", "1",
            "--workers", "1", "--c00", "0.01", "--theta", "0,1,10", "-o", str(out)]
    assert main(argv) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[:6] == ["theta", "C0", "C1", "S", "Cavg", "Cavg_norm"]
    for col in ("C0_lo", "C1_hi", "C1_sem", "S_lo", "Cavg_hi", "Cavg_norm_sem"):
        assert col in header
    assert main(argv[:-2] + ["-o", str(tmp_path / "again.csv")]) == 0
    assert (tmp_path / "again.csv").read_text() == out.read_text()
    capsys.readouterr()
    assert main(["solve", "--method", "kmc", "--particles", "1001", "--c00", "0.01",
                 "--theta", "0,1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "multiple of the initial cluster size" in err[0]


def test_figures_of_an_ensemble_and_of_the_size_study(tmp_path):
    from granmix.plotting.kmc import plot_ensemble, plot_size_scaling

    model = granmix.MixingModel(c00=1e-2)
    theta = np.array([0.0, 1.0, 10.0, 100.0])
    res = run_kmc(model, theta, particles=1000, runs=4, trajectories=True)
    ref = granmix.solve(model, theta, method="moments")
    axes = plot_ensemble(res, reference=ref).axes
    assert len(axes) == 3 and len(axes[0].lines) >= 4 + 1 + 1
    axes[0].figure.savefig(tmp_path / "ensemble.png")
    ref = granmix.MixingResult(theta=theta, C0=res.C0 * 1.01, C1=res.C1 * 0.99, model=model,
                               method="test")
    study = kmc.size_scaling(model, theta, [1000, 2000], 4, ref, workers=1)
    axes = plot_size_scaling(study, 2).axes
    axes[0].figure.savefig(tmp_path / "scaling.png")
    assert (tmp_path / "scaling.png").stat().st_size > 0
