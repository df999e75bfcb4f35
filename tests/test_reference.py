"""The reference solver: the raw moment equations agree with the closed forms and the
transformed moment ODEs, and it was added through the solver contract alone."""

import numpy as np
import pytest

import granmix
from granmix import MixingModel, ParameterError
from granmix.cli import main as cli_main

THETA = np.concatenate([[0.0], np.geomspace(1e-3, 150.0, 25)])  # before every horizon


@pytest.mark.parametrize("nu,lam", [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_agrees_with_the_transformed_equations(nu, lam):
    model = MixingModel(nu=nu, lam=lam, alpha=10, beta=0.05, c00=1e-3)
    ref = granmix.solve(model, THETA, method="reference")
    other = granmix.solve(model, THETA, method="analytic" if nu == 0 else "moments")
    assert ref.status == "success" and ref.counters["nfev"] > 0
    np.testing.assert_allclose(ref.C0, other.C0, rtol=1e-7)
    np.testing.assert_allclose(ref.C1, other.C1, rtol=1e-7)
    if lam == 1:  # Eq. 28 whatever nu
        np.testing.assert_allclose(ref.C1, 1 / (1 + THETA), rtol=1e-7)


def test_tolerance_is_the_accuracy():
    model = MixingModel(nu=0, lam=0)
    exact = granmix.solve(model, THETA, method="analytic")
    errs = [np.max(np.abs(granmix.solve(model, THETA, method="reference", rtol=r).C1
                          / exact.C1 - 1)) for r in (1e-5, 1e-8, 1e-11)]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-9


def test_declared_options_are_validated_and_on_the_command_line(capsys):
    model = MixingModel()
    with pytest.raises(ParameterError, match=r"rtol must lie in \[1e-13, 0.01\)"):
        granmix.solve(model, [0, 1], method="reference", rtol=1.0)
    with pytest.raises(ParameterError, match="integrator must be one of"):
        granmix.solve(model, [0, 1], method="reference", integrator="Euler")
    with pytest.raises(ParameterError, match="finite dispersal"):
        granmix.solve(model.with_(c10=0.5), [0, 1], method="reference")
    assert cli_main(["solve", "--method", "reference", "--rtol", "1e-9", "--theta",
                     "0,1,10"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("theta,C0,C1,S,Cavg,Cavg_norm") and len(out.splitlines()) == 4


def test_a_numerical_failure_is_a_status_not_an_exception():
    """An integrator that gives up becomes status 'failed' with its message and no rows."""
    from granmix.solvers.reference import ReferenceSolver

    class GivesUp(ReferenceSolver):
        def _solve(self, model, theta, **options):
            raise RuntimeError("step size too small\nsecond line")

    res = GivesUp().solve(MixingModel(), [0.0, 1e3, 1e6])
    assert res.status == "failed" and res.message == "reference failed: step size too small"
    assert res.theta.size == 0 and res.C1.size == 0 and res.theta_requested.size == 3
    assert res.stopped_at == 0.0 and res.stop_reason == res.message and not res.success
    assert res.metadata(json_safe=True)["status"] == "failed"
    with pytest.raises(ParameterError, match="does not take option"):
        GivesUp().solve(MixingModel(), [0.0, 1.0], nodes=3)


def test_the_base_class_counts_the_work():
    """The reference solver counts right-side calls through the contract (base.counted),
    and the count is the integrator's own."""
    from scipy.integrate import solve_ivp

    model = MixingModel(nu=1, lam=0)
    res = granmix.solve(model, THETA, method="reference")
    calls = solve_ivp(lambda t, c: [0.05 * c[1] - 10 * c[0] ** 2, -c[1] * c[0]], (0.0, THETA[-1]),
                      [1e-4, 1.0], method="LSODA", t_eval=THETA[1:], rtol=1e-10, atol=1e-300)
    assert res.counters["nfev"] == calls.nfev
