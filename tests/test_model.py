"""MixingModel validation and the dimensional form (Eq. 22, Eqs. 37-39)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import granmix
from granmix.errors import ParameterError
from granmix.model import DimensionalModel, MixingModel


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"daughters": 1}, "daughters"),
        ({"daughters": 2.5}, "daughters"),
        ({"alpha": -1}, "alpha"),
        ({"beta": -0.1}, "beta"),
        ({"beta": math.nan}, "beta"),
        ({"alpha": math.inf}, "alpha"),
        ({"nu": -1}, "nu"),
        ({"lam": math.nan}, "lam"),
        ({"q": 0}, "q"),
        ({"q": -2}, "q"),
        ({"c00": 0}, "c00"),
        ({"c00": -1e-4}, "c00"),
        ({"c10": 0}, "c10"),
        ({"kernel": "triangle"}, "kernel"),
        ({"alpha": "ten"}, "alpha"),
        ({"breakage": "yes"}, "breakage"),
        ({"daughters": True}, "daughters"),
    ],
)
def test_invalid_parameters_name_the_parameter(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        MixingModel(**kwargs)


def test_named_kernel_special_cases():
    rb = MixingModel(kernel="random-binary")
    assert (rb.kernel, rb.daughters, rb.q) == ("product", 2, 1.0)
    eq = MixingModel(kernel="equal", daughters=5)
    assert eq.kernel == "product" and math.isinf(eq.q)
    assert eq.g(2) == pytest.approx(5**-1)
    with pytest.raises(ParameterError, match="random-binary"):
        MixingModel(kernel="random-binary", daughters=3)


def test_beta_eff_and_switches():
    m = MixingModel(beta=0.05, daughters=4)
    assert m.beta_eff == pytest.approx(0.15)
    assert m.with_(breakage=False).beta_eff == 0.0
    assert m.with_(aggregation=False).alpha_eff == 0.0
    assert m.cavg0 == pytest.approx(1e4)


def _dimensional_rhs(p: DimensionalModel):
    """Eqs. 10, 17, 18 in physical units (the printed typos corrected)."""

    def rhs(t, y):
        c0, c1, m0 = y
        c_nu = c0 if p.nu == 0 else c1
        c_lam = c0 if p.lam == 0 else c1
        dc0 = p.kappa_b * (p.daughters - 1) * c_nu - p.k_a * c0**2
        dc1 = p.x_m * c_lam * (p.kappa_g * m0 - p.kappa_d)
        dm0 = (p.kappa_d - p.kappa_g * m0) * c_lam
        return [dc0, dc1, dm0]

    return rhs


@pytest.mark.parametrize("nu,lam", [(0, 0), (0, 1), (1, 0), (1, 1)])
@pytest.mark.parametrize("c10_target", [1.0, 0.8])
def test_dimensional_equations_map_onto_dimensionless(nu, lam, c10_target):
    # physical coefficients in SI-like units; x_m far from 1 so that x_m^lambda matters
    x_m = 2.0e-3 if lam == 1 else 3.0e-6
    kappa_d = 0.7 / x_m**lam
    kappa_g = 1.3e-2 / x_m**lam
    mf = kappa_d / kappa_g
    cluster_number = 1e-4 * mf
    cluster_mass = c10_target * mf * x_m / cluster_number
    p = DimensionalModel(
        kappa_d=kappa_d,
        kappa_g=kappa_g,
        kappa_b=0.03 * kappa_d / x_m ** (nu - lam),
        k_a=4.0 * kappa_g * x_m**lam,
        x_m=x_m,
        cluster_number=cluster_number,
        cluster_mass=cluster_mass,
        nu=nu,
        lam=lam,
        daughters=3,
    )
    m = p.to_dimensionless()
    assert m.alpha == pytest.approx(4.0)
    assert m.beta == pytest.approx(0.03)
    assert m.c00 == pytest.approx(1e-4)
    assert m.c10 == pytest.approx(c10_target)
    t = np.linspace(0, p.time(150.0), 7)
    sol = solve_ivp(
        _dimensional_rhs(p),
        (0, t[-1]),
        [cluster_number, cluster_number * cluster_mass, 0.0],
        method="LSODA",
        rtol=1e-11,
        atol=1e-30,
        t_eval=t,
    )
    res = granmix.solve(m, p.theta(t))
    keep = res.C1 > 0
    np.testing.assert_allclose(
        p.cluster_number_concentration(res.C0[keep]), sol.y[0][keep], rtol=1e-7
    )
    np.testing.assert_allclose(
        p.cluster_mass_concentration(res.C1[keep]), sol.y[1][keep], rtol=1e-7
    )
    # free particles: S = m0/m_f (Eq. 15)
    np.testing.assert_allclose(
        res.S[keep] * p.free_particles_final,
        sol.y[2][keep],
        rtol=1e-7,
        atol=1e-12 * p.free_particles_final,
    )


def test_time_roundtrip_and_eq37():
    p = DimensionalModel(
        kappa_d=2.0,
        kappa_g=0.5,
        kappa_b=0.1,
        k_a=0.4,
        x_m=1e-3,
        cluster_number=1.0,
        cluster_mass=1.0,
        nu=0,
        lam=2 / 3,
        daughters=4,
    )
    assert p.time(p.theta(12.5)) == pytest.approx(12.5)
    m = p.to_dimensionless()
    # Eq. 37: C0_f = (N-1) beta/alpha = (N-1)(k_b/k_a)(kappa_g/kappa_d), c0_f = C0_f m_f
    c0f = m.beta_eff / m.alpha
    assert c0f == pytest.approx(3 * 0.1 / 0.4 * 0.5 / 2.0 * p.x_m ** (0 - 2 / 3) * p.x_m ** (2 / 3))
    assert p.cluster_number_concentration(c0f) == pytest.approx(p.final_cluster_number())


def test_dimensional_validation():
    with pytest.raises(ParameterError, match="x_m"):
        DimensionalModel(
            kappa_d=1, kappa_g=1, kappa_b=1, k_a=1, x_m=0, cluster_number=1, cluster_mass=1
        )
    with pytest.raises(ParameterError, match="k_a"):
        DimensionalModel(
            kappa_d=1, kappa_g=1, kappa_b=1, k_a=-1, x_m=1, cluster_number=1, cluster_mass=1
        )
