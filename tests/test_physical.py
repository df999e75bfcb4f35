"""Physical units end to end: SI inputs <-> the dimensionless model (Eqs. 22, 37-39)."""

import math
import subprocess
import sys

import numpy as np
import pytest

import granmix
from granmix.errors import ParameterError
from granmix.model import DimensionalModel, MixingModel
from granmix.physical import (
    PhysicalUnitsWarning,
    dimensional_from,
    mixer,
    solve_dimensional,
    sphere_mass,
)

# A drum of 2 mm glass beads: x_m = 2500 kg/m^3 * pi (2 mm)^3 / 6
D, RHO = 2e-3, 2500.0
X_M = RHO * math.pi * D ** 3 / 6
LUMP, VOLUME = 1e4, 0.02  # 10^4 tracer particles in one lump, 20 litres of bed


def base_case_si(nu=0.0, lam=0.0, kappa_d=0.3):
    """SI coefficients chosen by hand so that Eq. 22 gives the paper's base case
    (alpha = 10, beta = 0.05, N = 2, C0_0 = 1e-4, C1_0 = 1)."""
    m_f = LUMP / VOLUME                      # every tracer free at full mixing [1/m^3]
    kappa_g = kappa_d / m_f                  # Eq. 21 (corrected): m_f = kappa_d/kappa_g
    k_a = 10.0 * kappa_g * X_M ** lam        # alpha = k_a/(kappa_g x_m^lam)
    kappa_b = 0.05 * kappa_d * X_M ** (lam - nu)  # beta = kappa_b x_m^(nu-lam)/kappa_d
    return dict(kappa_d=kappa_d, kappa_b=kappa_b, k_a=k_a, kappa_g=kappa_g, m_f=m_f)


def test_sphere_mass():
    assert sphere_mass(D, RHO) == pytest.approx(1.0471975511965976e-05, rel=1e-15)


@pytest.mark.parametrize("nu,lam", [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_si_base_case_recovers_the_dimensionless_solution(nu, lam):
    si = base_case_si(nu, lam)
    dm = mixer(particle_diameter=D, particle_density=RHO, lump_size=LUMP, bulk_volume=VOLUME,
               kappa_d=si["kappa_d"], kappa_b=si["kappa_b"], k_a=si["k_a"], nu=nu, lam=lam)
    # kappa_g defaults to kappa_d V / tracers, the value chosen by hand above
    assert dm.kappa_g == pytest.approx(si["kappa_g"], rel=1e-14)
    m = dm.to_dimensionless()
    base = MixingModel(nu=nu, lam=lam, alpha=10, beta=0.05, daughters=2, c00=1e-4, c10=1)
    for f in ("alpha", "beta", "c00", "c10"):
        assert getattr(m, f) == pytest.approx(getattr(base, f), rel=1e-12), f
    rate = si["kappa_d"] * X_M ** lam                # theta = t kappa_d x_m^lam (Eq. 22)
    theta = np.array([0.0, 0.5, 3.0, 20.0, 150.0])
    seconds = theta / rate
    res = granmix.solve(dm, t=seconds)
    ref = granmix.solve(base, theta)
    np.testing.assert_allclose(res.theta, theta, rtol=1e-13)
    np.testing.assert_allclose(res.C0, ref.C0, rtol=1e-9)
    np.testing.assert_allclose(res.C1, ref.C1, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(res.extra["t"], seconds, rtol=1e-13)
    # Eq. 38 (corrected): c0 = C0 m_f; c1 = C1 m_f x_m; at t = 0 the lump itself
    np.testing.assert_allclose(res.extra["c0"], ref.C0 * si["m_f"], rtol=1e-9)
    assert res.extra["c0"][0] == pytest.approx(1 / VOLUME, rel=1e-12)
    assert res.extra["c1"][0] == pytest.approx(LUMP * X_M / VOLUME, rel=1e-12)
    # the tracer mass balance (Eq. 14) in SI units: c1 + x_m m0 = the lump's mass per volume
    np.testing.assert_allclose(res.extra["c1"] + X_M * res.extra["m0"], LUMP * X_M / VOLUME,
                               rtol=1e-9)
    assert res.settings["seconds_per_theta"] == pytest.approx(1 / rate, rel=1e-14)
    df = res.to_dataframe()
    assert {"t", "c0", "c1"} <= set(df.columns)


def test_lam1_closed_form_in_seconds():
    """Eq. 28: C1 = 1/(1 + theta) whatever the rest, with theta = t kappa_d x_m (lam = 1)."""
    si = base_case_si(nu=1, lam=1, kappa_d=2.0e4)
    dm = mixer(particle_mass=X_M, lump_size=LUMP, bulk_volume=VOLUME, kappa_d=si["kappa_d"],
               kappa_b=si["kappa_b"], k_a=si["k_a"], nu=1, lam=1)
    t = np.linspace(0, 60, 7)
    res = granmix.solve(dm, t=t)
    np.testing.assert_allclose(res.C1, 1 / (1 + t * 2.0e4 * X_M), rtol=1e-7)


@pytest.mark.parametrize("nu,lam", [(0, 0), (1, 1), (0.5, 0.6667)])
def test_reverse_dimensionless_to_si(nu, lam):
    base = MixingModel(nu=nu, lam=lam, alpha=10, beta=0.05, daughters=2, c00=1e-4)
    dm = dimensional_from(base, x_m=X_M, kappa_d=0.7, free_particles_final=5e5)
    assert isinstance(dm, DimensionalModel)
    back = dm.to_dimensionless()
    for f in ("alpha", "beta", "c00", "c10", "nu", "lam", "daughters", "q"):
        assert getattr(back, f) == pytest.approx(getattr(base, f), rel=1e-12), f
    assert back.kernel == base.kernel
    # hand check of Eq. 22 reversed: kappa_g = kappa_d/m_f, k_a = alpha kappa_g x_m^lam
    assert dm.kappa_g == pytest.approx(0.7 / 5e5, rel=1e-15)
    assert dm.k_a == pytest.approx(10 * 0.7 / 5e5 * X_M ** lam, rel=1e-14)
    assert dm.cluster_mass == pytest.approx(1e4 * X_M, rel=1e-12)
    theta = np.array([0.0, 1.0, 10.0, 100.0])
    res = granmix.solve(dm, t=theta / (0.7 * X_M ** lam))
    ref = granmix.solve(base, theta)
    np.testing.assert_allclose(res.C1, ref.C1, rtol=1e-8)
    np.testing.assert_allclose(res.extra["t"], theta / (0.7 * X_M ** lam), rtol=1e-13)


def test_warns_when_c10_voids_the_mixing_effectiveness():
    """An inconsistent kappa_g (C1_0 = 4e-4): S can never exceed 4e-4, and a warning says so."""
    si = base_case_si()
    dm = mixer(particle_mass=X_M, lump_size=LUMP, bulk_volume=VOLUME, kappa_d=si["kappa_d"],
               kappa_b=si["kappa_b"], k_a=si["k_a"], kappa_g=si["kappa_g"] * 4e-4)
    assert dm.to_dimensionless().c10 == pytest.approx(4e-4, rel=1e-12)
    with pytest.warns(PhysicalUnitsWarning, match=r"can never exceed 0\.0004"):
        res = granmix.solve(dm, t=[0.0, 10.0, 100.0])
    assert res.S.max() <= 4e-4 * (1 + 1e-12)
    dm2 = mixer(particle_mass=X_M, lump_size=LUMP, bulk_volume=VOLUME, kappa_d=si["kappa_d"],
                kappa_b=si["kappa_b"], k_a=si["k_a"], kappa_g=si["kappa_g"] * 3)
    with pytest.warns(PhysicalUnitsWarning, match="not 1 - S"):
        granmix.solve(dm2, t=[0.0, 1.0])
    dm3 = mixer(particle_mass=X_M, lump_size=1.5, bulk_volume=VOLUME, kappa_d=si["kappa_d"],
                kappa_b=si["kappa_b"], k_a=si["k_a"])
    with pytest.warns(PhysicalUnitsWarning, match="fewer than two particles"):
        granmix.solve(dm3, t=[0.0, 1.0], method="moments")


def test_bad_physical_inputs_are_refused():
    si = base_case_si()
    kw = dict(bulk_volume=VOLUME, kappa_d=si["kappa_d"], kappa_b=si["kappa_b"], k_a=si["k_a"])
    with pytest.raises(ParameterError, match="at least one particle"):
        mixer(particle_mass=X_M, lump_size=0.5, **kw)
    with pytest.raises(ParameterError, match="diameter and density"):
        mixer(lump_size=10, particle_diameter=D, **kw)
    with pytest.raises(ParameterError, match="not both"):
        mixer(lump_size=10, particle_mass=X_M, particle_diameter=D, particle_density=RHO, **kw)
    with pytest.raises(ParameterError, match="bulk volume"):
        mixer(particle_mass=X_M, lump_size=10, **{**kw, "bulk_volume": -1})
    dm = mixer(particle_mass=X_M, lump_size=10, **kw)
    with pytest.raises(ParameterError, match="give theta"):
        granmix.solve(MixingModel())
    with pytest.raises(ParameterError, match="need a DimensionalModel"):
        granmix.solve(MixingModel(), t=[0, 1])
    with pytest.raises(ParameterError, match="not both"):
        solve_dimensional(dm, [0, 1], t=[0, 1])
    with pytest.raises(ParameterError, match="finite seconds"):
        granmix.solve(dm, t=[0, float("nan")])
    light = DimensionalModel(kappa_d=1, kappa_g=1, kappa_b=0.1, k_a=1, x_m=1e-5,
                             cluster_number=1, cluster_mass=1e-6)
    with pytest.raises(ParameterError, match="below one particle"):
        granmix.solve(light, t=[0, 1])


def _cli(capsys, *args):
    from granmix.cli import main

    capsys.readouterr()
    rc = main(["solve", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


SI_ARGS = ["--physical", "--particle-diameter", "2e-3", "--particle-density", "2500",
           "--lump-size", "1e4", "--bulk-volume", "0.02", "--kappa-d", "0.3",
           "--kappa-b", "0.015", "--k-a", f"{10 * 0.3 * VOLUME / LUMP!r}"]


def test_cli_physical_matches_dimensionless(capsys):
    rc, out, err = _cli(capsys, *SI_ARGS, "--t", "0,10,100,1000")
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert lines[0].split(",")[:3] == ["t", "theta", "C0"]
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    np.testing.assert_allclose(rows[:, 1], [0, 3, 30, 300], rtol=1e-13)
    ref = granmix.solve(MixingModel(alpha=10, beta=0.05, c00=1e-4), [0, 3, 30, 300])
    np.testing.assert_allclose(rows[:, 3], ref.C1, rtol=1e-9, atol=1e-15)


def test_cli_physical_errors_and_warning(capsys):
    rc, _, err = _cli(capsys, *SI_ARGS, "--alpha", "3", "--t", "0,1")
    assert rc == 2 and "--alpha is dimensionless" in err
    rc, _, err = _cli(capsys, *SI_ARGS[:-2], "--t", "0,1")
    assert rc == 2 and "needs --k-a" in err
    rc, _, err = _cli(capsys, *SI_ARGS)
    assert rc == 2 and "--t-max" in err
    rc, _, err = _cli(capsys, "--kappa-d", "0.3", "--theta", "0,1")
    assert rc == 2 and "--kappa-d is an SI input: add --physical" in err
    rc, _, err = _cli(capsys, *SI_ARGS, "--kappa-g", "2.4e-10", "--t", "0,1")
    assert rc == 0
    assert "granmix: warning: C1_0 = 0.0004 (not 1)" in err


@pytest.mark.slow
def test_cli_physical_subprocess_has_no_traceback():
    p = subprocess.run([sys.executable, "-m", "granmix", "solve", *SI_ARGS, "--t", "0,x"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--t must be comma-separated numbers" in p.stderr
    assert "Traceback" not in p.stderr
