"""The solver contract: declared options are validated and become CLI flags; the registry
and choose_method are the one way to a solver."""

import math

import numpy as np
import pytest

import granmix
from granmix import MixingModel, ParameterError
from granmix.cli import main as cli_main
from granmix.solvers import METHODS, base, choose_method, get_solver


def test_option_kinds_and_ranges():
    rtol = base.Option(1e-8, "tolerance", kind="float", low=1e-13, high=1e-2)
    assert rtol.validate("rtol", "1e-9") == 1e-9
    for bad in (1.0, 0.0, math.nan, "x"):
        with pytest.raises(ParameterError, match="rtol"):
            rtol.validate("rtol", bad)
    nodes = base.Option(4, "K", kind="int", low=1, high=8, high_open=False)
    assert nodes.validate("nodes", 8.0) == 8 and nodes.range_text == "[1, 8]"
    with pytest.raises(ParameterError, match="nodes must be <= 8"):
        nodes.validate("nodes", 9)
    with pytest.raises(ParameterError, match="nodes must be an integer"):
        nodes.validate("nodes", 2.5)
    flag = base.Option(True, "on", kind="bool")
    with pytest.raises(ParameterError, match="True or False"):
        flag.validate("flag", 1)
    seed = base.Option(None, "seed", kind="seed")
    assert seed.validate("seed", 2 ** 70) == 2 ** 70 and seed.validate("seed", None) is None
    assert base.Option.of_default(3).kind == "int" and not base.Option.of_default(3).cli


def test_every_registered_solver_declares_its_options():
    for name in METHODS:
        solver = get_solver(name)
        assert solver.name == name
        for key, opt in solver.options.items():
            assert isinstance(opt, base.Option), (name, key)
            if opt.default is not None:  # every default passes its own declaration
                assert opt.validate(key, opt.default) == opt.default, (name, key)


def test_choose_method_is_the_one_selector():
    from granmix.fit.cases import method_for

    for nu, lam, expected in [(0, 0, "analytic"), (0, 1, "analytic"), (1, 0, "moments"),
                              (0.5, 2 / 3, "qmom")]:
        assert choose_method(MixingModel(nu=nu, lam=lam)) == expected
        assert method_for(nu, lam) == expected


class Constant(base.Solver):
    """A test method: C0 and C1 stay at their initial values."""

    name = "constant"
    options = {"scale": base.Option(1.0, "multiply C0 by this", kind="float", low=0.0,
                                    low_open=True, high=10.0)}

    def supports(self, model):
        return None

    def _solve(self, model, theta, scale):
        n = theta.size
        return {"theta": theta, "C0": np.full(n, model.c00 * scale), "C1": np.full(n, model.c10)}


def test_a_new_solver_is_one_class_and_one_registry_line(monkeypatch, capsys):
    monkeypatch.setitem(METHODS, "constant", f"{__name__}:Constant")
    res = granmix.solve(MixingModel(), [0.0, 1.0], method="constant", scale=2.0)
    assert res.method == "constant" and res.settings == {"scale": 2.0}
    assert res.C0.tolist() == [2e-4, 2e-4] and res.status == "success"
    with pytest.raises(SystemExit):
        cli_main(["solve", "--help"])
    assert "--scale SCALE" in capsys.readouterr().out  # the flag comes from the declaration
    assert cli_main(["solve", "--method", "constant", "--scale", "3", "--theta", "0,1"]) == 0
    assert capsys.readouterr().out.splitlines()[1].startswith("0,0.0003")
    assert cli_main(["solve", "--method", "constant", "--scale", "30", "--theta", "0,1"]) == 2
    assert "scale must lie in (0, 10)" in capsys.readouterr().err


class Failing(Constant):
    name = "failing"

    def _solve(self, model, theta, scale):
        base.count("nfev", 7)  # work done before the failure is still reported
        raise FloatingPointError("overflow in the right side")


def test_a_failure_is_one_error_line_on_the_command_line(monkeypatch, capsys):
    monkeypatch.setitem(METHODS, "failing", f"{__name__}:Failing")
    res = granmix.solve(MixingModel(), [0.0, 1.0], method="failing")
    assert res.status == "failed" and "overflow in the right side" in res.message
    assert res.counters["nfev"] == 7
    assert "no rows" in repr(res) and "<table>" in res._repr_html_()
    assert cli_main(["solve", "--method", "failing", "--theta", "0,1"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.strip() == ("granmix solve: error: failing failed: "
                                                 "overflow in the right side")
