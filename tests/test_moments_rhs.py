"""The moment ODEs' right side reads the rates record built once per system, and a changed
model gets its own: checked against the closed forms (nu = 0) and the record itself."""

import numpy as np
import pytest

from granmix import solve
from granmix.model import MixingModel
from granmix.solvers.moments import MomentSystem

THETA = np.linspace(0.0, 30.0, 31)


def test_the_right_side_builds_the_rates_once(monkeypatch):
    m = MixingModel(nu=0, lam=0, alpha=10.0, beta=0.05, c00=1e-3)
    system = MomentSystem(m)
    calls = []
    real = MixingModel.rates
    monkeypatch.setattr(MixingModel, "rates", lambda self: calls.append(1) or real(self))
    state = system.initial_state()
    for _ in range(5):
        system.rhs(0.0, state)
    assert calls == []  # neither ln C1 from the integral nor the C2 rate rebuild the record


@pytest.mark.parametrize("lam", [0.0, 1.0])
def test_cached_rates_follow_a_changed_model(lam):
    # one model, then a copy with other rates: each moment solve matches its own closed form
    # (C2 too, which reads the rates and g(2) on every call); a stale record would not
    a = MixingModel(nu=0, lam=lam, alpha=10.0, beta=0.05, c00=1e-3)
    b = a.with_(alpha=2.0, beta=0.4, daughters=3)
    sa, sb = MomentSystem(a), MomentSystem(b)
    assert (sa.rates.alpha, sb.rates.alpha) == (10.0, 2.0)
    assert sb.fixed.rates() == b.rates() and sb.fixed.g(2) == b.g(2) != a.g(2)
    for model in (a, b, a):
        numeric = solve(model, THETA, method="moments")
        exact = solve(model, THETA, method="analytic")
        for name in ("C0", "C1", "C2"):
            np.testing.assert_allclose(getattr(numeric, name), getattr(exact, name),
                                       rtol=1e-9, err_msg=name)
