"""A model builds its rates record once and keeps it, and a changed model gets its own: the
moment ODEs' right side, checked against the closed forms (nu = 0) and the record itself."""

import pickle

import numpy as np
import pytest

import granmix.rates
from granmix import solve
from granmix.model import MixingModel
from granmix.solvers.moments import MomentSystem

THETA = np.linspace(0.0, 30.0, 31)


def test_the_right_side_builds_the_rates_once(monkeypatch):
    calls = []
    real = granmix.rates.rates_of
    monkeypatch.setattr(granmix.rates, "rates_of", lambda model: calls.append(1) or real(model))
    m = MixingModel(nu=0, lam=0, alpha=10.0, beta=0.05, c00=1e-3)
    system = MomentSystem(m)
    state = system.initial_state()
    for _ in range(5):
        system.rhs(0.0, state)
    assert calls == [1]  # neither ln C1 from the integral nor the C2 rate rebuild the record
    assert m.rates() is system.rates and calls == [1]


def test_the_kept_record_leaves_equality_pickling_and_to_dict_alone():
    a = MixingModel(nu=1, lam=0, alpha=3.0, c00=1e-3)
    fresh = MixingModel(nu=1, lam=0, alpha=3.0, c00=1e-3)
    a.rates(), a.g(2)
    assert a == fresh and hash(a) == hash(fresh)  # a filled cache is not a parameter
    assert a.to_dict() == fresh.to_dict() and not any(k.startswith("_") for k in a.to_dict())
    b = pickle.loads(pickle.dumps(a))
    assert b == a and b.rates() == a.rates() and b.g(2) == a.g(2)
    c = a.with_(alpha=5.0)  # a copy builds its own, from its own parameters
    assert c.rates().alpha == 5.0 and a.rates().alpha == 3.0


@pytest.mark.parametrize("lam", [0.0, 1.0])
def test_cached_rates_follow_a_changed_model(lam):
    # one model, then a copy with other rates: each moment solve matches its own closed form
    # (C2 too, which reads the rates and g(2) on every call); a stale record would not
    a = MixingModel(nu=0, lam=lam, alpha=10.0, beta=0.05, c00=1e-3)
    b = a.with_(alpha=2.0, beta=0.4, daughters=3)
    sa, sb = MomentSystem(a), MomentSystem(b)
    assert (sa.rates.alpha, sb.rates.alpha) == (10.0, 2.0)
    assert sb.rates == b.rates() and b.g(2) != a.g(2)
    for model in (a, b, a):
        numeric = solve(model, THETA, method="moments")
        exact = solve(model, THETA, method="analytic")
        for name in ("C0", "C1", "C2"):
            np.testing.assert_allclose(getattr(numeric, name), getattr(exact, name),
                                       rtol=1e-9, err_msg=name)
