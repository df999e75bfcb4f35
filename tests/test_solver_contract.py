"""The solver contract: declared options are validated and become CLI flags; the registry
and choose_method are the one way to a solver."""

import json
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


def test_validate_options_is_the_one_check_of_passed_options():
    v = base.validate_options
    assert v("qmom", {"nodes": "5", "rtol": 1e-9, "max_steps": None}) == {"nodes": 5,
                                                                          "rtol": 1e-9}
    # "auto": an option of any candidate, valid for each candidate that declares it
    assert v("auto", {"nodes": 3, "atol": 1e-12}) == {"nodes": 3, "atol": 1e-12}
    with pytest.raises(ParameterError, match="method 'analytic': rtol must lie in"):
        v("auto", {"rtol": 0.5})
    with pytest.raises(ParameterError, match="none of the methods analytic, moments, qmom "
                                             "takes option 'foo'.*qmom: error_estimate"):
        v("auto", {"foo": 1})
    with pytest.raises(ParameterError, match="method 'moments' does not take option 'nodes'"):
        v("moments", {"nodes": 3})
    with pytest.raises(ParameterError, match="invalid method 'nope'"):
        v("nope", {})
    with pytest.raises(ParameterError, match="rtol must be a number"):
        v("moments", {"rtol": True})  # a bool is not a number here
    # a command line sets neither output files nor undeclared options
    assert v("kmc", {"trajectories": "t.csv"}) == {"trajectories": "t.csv"}
    with pytest.raises(ParameterError, match="kmc' does not take option 'trajectories'"):
        v("kmc", {"trajectories": "t.csv"}, command_line=True)
    assert base.declared_options("analytic", {"nodes": 3, "rtol": 1e-12}) == {"rtol": 1e-12}


def test_fit_map_and_paper_read_the_declarations(monkeypatch, capsys):
    from granmix.fit.cases import solver_options
    from granmix.paper.McCoy_Madras_2005 import settings

    settings.check_solver_settings()
    bad = dict(settings.SOLVER_OPTIONS, moments={"rtol": 1.0})
    monkeypatch.setattr(settings, "SOLVER_OPTIONS", bad)
    with pytest.raises(ParameterError, match="method 'moments': rtol must lie in"):
        settings.check_solver_settings()
    # fit: each case's method takes the given options it declares, over the fit's own
    given = base.validate_options("auto", {"nodes": 3, "rtol": 1e-8})
    assert solver_options("qmom", 1e-9, given) == {"rtol": 1e-8, "error_estimate": False,
                                                   "nodes": 3}
    assert solver_options("analytic", 1e-9, given) == {"second_moment": False, "rtol": 1e-8}
    # the command lines: --option NAME=VALUE, refused before any work with one line
    assert cli_main(["fit", "missing.csv", "--option", "nodes=0"]) == 2
    assert capsys.readouterr().err.strip() == ("granmix fit: error: method 'qmom': nodes must "
                                               "be an integer >= 1, got 0")
    assert cli_main(["map", "--axis", "beta=0.1,0.2", "--option", "error-estimate=maybe"]) == 2
    assert "error_estimate must be True or False, got 'maybe'" in capsys.readouterr().err
    assert cli_main(["map", "--axis", "beta=0.1", "--option", "nodes"]) == 2
    assert "expected NAME=VALUE" in capsys.readouterr().err
    # a new solver's options reach map's --option without touching map
    monkeypatch.setitem(METHODS, "constant", f"{__name__}:Constant")
    with pytest.raises(SystemExit):
        cli_main(["map", "--help"])
    assert "constant: scale" in " ".join(capsys.readouterr().out.split())


def test_map_passes_the_options_to_its_ordinary_solvers():
    from granmix.sweep import parameter_map

    kw = dict(theta_max=50.0, points=12, scheduler="serial", progress=False)
    base_model = MixingModel(nu=0.0, lam=0.5)
    three = parameter_map(base_model, {"beta": [0.05]}, options={"nodes": 3,
                                                                 "error_estimate": False}, **kw)
    four = parameter_map(base_model, {"beta": [0.05]}, options={"error_estimate": False}, **kw)
    assert json.loads(three.attrs["solver_options"]) == {"nodes": "3",
                                                         "error_estimate": "False"}
    for ds, nodes in ((three, 3), (four, 4)):  # each as the solver itself gives it
        direct = granmix.solve(base_model, [0.0, 50.0], method="qmom", nodes=nodes,
                               error_estimate=False)
        assert float(ds["intensity_end"][0]) == pytest.approx(direct.C1[-1], rel=1e-8)
    assert float(three["intensity_end"][0]) != pytest.approx(float(four["intensity_end"][0]),
                                                             rel=1e-4)
