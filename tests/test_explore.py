"""The explorer's logic without a browser: state and URL, the exported command, presets,
Table 1 asymptotes, uploads, exports, superseded computations and the server's life."""

from __future__ import annotations

import math
import os
import shlex
import subprocess
import sys
import threading
import time
import traceback
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from granmix import solve
from granmix.cli import main as cli_main
from granmix.errors import GranmixError, ParameterError
from granmix.explore import compute, export
from granmix.explore.jobs import Lane, Superseded
from granmix.explore.presets import PRESETS
from granmix.explore.server import is_loopback
from granmix.explore.state import ExploreState, snap_exponent, snap_log
from granmix.metrics import local_slope
from granmix.paper.McCoy_Madras_2005.settings import FAMILIES

DATA = Path(__file__).parent / "data" / "explore" / "drum_series.csv"
SRC = str(Path(__file__).resolve().parents[1] / "src")


def run_solve(command: str, tmp_path) -> dict[str, np.ndarray]:
    """Run an exported ``granmix solve ...`` line through the CLI; its CSV columns."""
    argv = shlex.split(command)
    assert argv[:2] == ["granmix", "solve"]
    out = tmp_path / "solve.csv"
    assert cli_main(argv[1:] + ["-o", str(out)]) == 0
    table = np.genfromtxt(out, delimiter=",", names=True)
    return {name: table[name] for name in table.dtype.names}


# --- state and URL ----------------------------------------------------------------------
def test_url_round_trip_keeps_every_field():
    s = ExploreState(alpha=3.5, beta=0.2, daughters=4, nu=1.0, lam=2 / 3, kernel="sum",
                     q=2.0, c00=1e-3, breakage=False, method="qmom", xscale="linear",
                     theta_max=50.0, points=77, compare="moments", preset="fig5")
    query = {k: [v.encode()] for k, v in s.to_query().items()}  # as Tornado delivers it
    assert ExploreState.from_query(query) == s
    assert ExploreState.from_query({}) == ExploreState()


@pytest.mark.parametrize("query, word", [({"beta": "abc"}, "beta"), ({"beta": "-1"}, "beta"),
                                         ({"daughters": "2.5"}, "daughters"),
                                         ({"method": "magic"}, "method"),
                                         ({"preset": "fig99"}, "preset"),
                                         ({"breakage": "maybe"}, "breakage")])
def test_bad_url_values_are_refused_by_name(query, word):
    with pytest.raises(ParameterError, match=word):
        ExploreState.from_query(query)


def test_sliders_snap_to_exact_values():
    assert snap_exponent(0.6666666667) == 2 / 3
    assert snap_exponent(0.083333) == 1 / 12
    assert snap_log(math.log10(0.05)) == 0.05
    assert snap_log(-1.30103) == 0.05


# --- the exported command reproduces the curves exactly ---------------------------------
@pytest.mark.parametrize("state", [
    ExploreState(),                                             # closed forms (Eqs. 30, 32)
    ExploreState(nu=1.0, beta=0.1, xscale="linear", theta_max=200.0, points=41),  # moments
    ExploreState(lam=2 / 3, theta_max=100.0, points=31),        # qmom
    ExploreState(lam=1.0, kernel="sum", q=2.0, daughters=3, aggregation=False, points=21),
    ExploreState(method="kmc", c00=1e-2, particles=2000, runs=2, seed=7, theta_max=10.0,
                 points=11),
], ids=["analytic", "moments", "qmom", "options", "kmc"])
def test_solve_command_reproduces_the_curves_exactly(state, tmp_path):
    curve = compute.solve_state(state)
    table = run_solve(curve["command"], tmp_path)
    for col in ("theta", "C0", "C1", "Cavg_norm"):
        np.testing.assert_array_equal(table[col], curve[col] if col != "theta"
                                      else curve["theta"], err_msg=col)


# --- presets come from the paper's settings ---------------------------------------------
def test_every_family_is_a_preset_with_its_curves():
    assert list(PRESETS) == list(FAMILIES)
    for key, family in FAMILIES.items():
        preset = PRESETS[key]
        states = preset.curve_states(ExploreState().with_(**preset.changes))
        assert len(states) == len(family.curves)
        for (label, st), curve in zip(states, family.curves, strict=True):
            assert st.model() == family.model(curve)
            assert label == family.label(curve, tex=False)
    assert PRESETS["lam23_nu0"].changes["lam"] == 2 / 3


def test_preset_curves_are_the_paper_family():
    """Fig. 5 (ν = 1, λ = 0): the preset's curves against granmix.solve of each family model
    on the same grid, with the reproduction's method."""
    preset = PRESETS["fig5"]
    state = ExploreState().with_(**preset.changes, points=60)
    curves = compute.compute_family(state)
    family = FAMILIES["fig5"]
    assert [c["label"] for c in curves] == [family.label(c, tex=False) for c in family.curves]
    for c, spec in zip(curves, family.curves, strict=True):
        ref = solve(family.model(spec), state.theta(), method=family.method_for(spec))
        np.testing.assert_allclose(c["C1"], ref.C1, rtol=2e-6, atol=1e-14)
        np.testing.assert_allclose(c["C0"], ref.C0, rtol=2e-6, atol=1e-14)


# --- Table 1 asymptotes -----------------------------------------------------------------
@pytest.mark.parametrize("nu, lam", [(0.0, 1.0), (1.0, 1.0), (1.0, 0.0)])
def test_power_law_asymptotes_follow_the_curves_slope(nu, lam):
    """The dashed power laws have Table 1's exponents, which the solved curves reach far
    past the horizon (measured independently by a least-squares slope)."""
    state = ExploreState(nu=nu, lam=lam, theta_min=1e-2, theta_max=1e6, points=400)
    view = compute.compute_view(state)
    for q, line in view["asymptotes"].items():
        t, y = line["theta"], line["y"]
        if "→" in line["law"]:  # a limit: C0 -> (N-1) beta/alpha
            assert np.allclose(y, (state.daughters - 1) * state.beta / state.alpha)
            assert view[q][-1] == pytest.approx(y[0], rel=0.02)
            continue
        law_slope = np.polyfit(np.log(t), np.log(y), 1)[0]
        curve_slope = local_slope(view["theta"], view[q], 1e4, 1e6)
        assert curve_slope == pytest.approx(law_slope, abs=0.03), (q, line["law"])
        assert y[-1] == pytest.approx(view[q][-1], rel=1e-12)


def test_no_asymptote_outside_table1():
    view = compute.compute_view(ExploreState(lam=2 / 3, theta_max=100.0, points=20))
    assert view["asymptotes"] == {}


def test_map_cells_are_their_own_solves():
    """The map's orientation and values: each cell is granmix.sweep.measure at its point."""
    from granmix.solvers import theta_grid
    from granmix.sweep import measure

    state = ExploreState(theta_max=1e4)
    m = compute.compute_map(state, "alpha", "beta", "mixing_time", size=3)
    assert m["z"].shape == (3, 3)  # rows: y (beta), columns: x (alpha)
    for j, i in ((2, 0), (0, 2)):  # fast breakage, slow aggregation mixes; the reverse not
        model = state.model().with_(alpha=m["x"][i], beta=m["y"][j])
        ref = measure(model, theta_grid(1e4, 200, log=True), "auto", 0.99)["mixing_time"]
        np.testing.assert_allclose(m["z"][j, i], ref, rtol=1e-9)
    assert np.isfinite(m["z"][2, 0]) and np.isnan(m["z"][0, 2])
    assert m["x"][0] == pytest.approx(1.0) and m["y"][-1] == pytest.approx(0.5)


def test_discrete_view_carries_the_size_distribution():
    state = ExploreState(method="discrete", c00=0.05, theta_max=5.0, points=6)
    view = compute.compute_view(state)
    d = view["distribution"]
    assert d["density"].shape == (len(view["theta"]), len(d["size"]))
    # C_i = density x width: its zeroth moment is C0 (the number of clusters) at every theta
    res = solve(state.model(), state.theta(), method="discrete")
    ci = d["density"] * np.asarray(res.distribution["width"])
    np.testing.assert_allclose(ci, res.distribution.values, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(ci.sum(axis=1), view["C0"], rtol=1e-9)


# --- uploads --------------------------------------------------------------------------
def test_bad_upload_gives_the_cli_message(tmp_path, capsys, monkeypatch):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,S\n0,0\n1,0.5\n2,x\n")
    monkeypatch.chdir(tmp_path)
    assert cli_main(["fit", "bad.csv"]) == 2
    cli_message = capsys.readouterr().err.strip().split("error: ", 1)[1]
    saved = tmp_path / "tmp123.csv"  # the explorer saves an upload under its own name
    saved.write_text(bad.read_text())
    with pytest.raises(GranmixError) as info:
        compute.read_upload(saved, "S", "t", shown_name="bad.csv")
    assert str(info.value) == cli_message


def test_series_overlay_uses_the_model_quantities():
    series = compute.read_upload(DATA, "S,scale")
    view = compute.series_view(series)
    plots = {c["quantity"]: c["plot"] for c in view["channels"]}
    assert plots == {"S": "C1", "scale": "Cavg_norm"}
    s = next(c for c in view["channels"] if c["quantity"] == "S")
    np.testing.assert_allclose(s["y"], 1 - s["measured"])


# --- exports ----------------------------------------------------------------------------
def test_csv_export_holds_every_curve_of_the_view(tmp_path):
    state = ExploreState(preset="fig6", nu=1.0, lam=1.0, compare="qmom", points=25)
    text = export.curves_csv(state)
    lines = text.splitlines()
    assert lines[0] == "curve,theta,C0,C1,S,Cavg,Cavg_norm"
    names = {ln.split(",")[0] for ln in lines[1:]}
    assert names == {"current", "comparison (qmom)"} | {
        f"fig6: {FAMILIES['fig6'].label(c, tex=False)}" for c in FAMILIES["fig6"].curves}
    current = np.array([[float(v) for v in ln.split(",")[1:]] for ln in lines[1:]
                        if ln.startswith("current,")])
    table = run_solve(state.solve_command(), tmp_path)
    np.testing.assert_array_equal(current[:, 2], table["C1"])
    cmds = export.commands_text(state).splitlines()
    assert sum(c.startswith("granmix solve") for c in cmds) == 2 + len(FAMILIES["fig6"].curves)
    assert "--method qmom" in cmds[4]


# --- computations that a newer one supersedes ---------------------------------------------
def test_lane_delivers_only_the_newest_result():
    got, gate = [], threading.Event()

    def slow_square(x):
        gate.wait(5)
        return x * x

    lane = Lane("test", lambda r, info: got.append(r), lambda m, info: got.append(m))
    try:
        lane.submit(slow_square, (2,))   # starts, blocks on the gate
        time.sleep(0.1)
        lane.submit(slow_square, (3,))   # overtaken before it starts
        lane.submit(slow_square, (4,))
        gate.set()
        deadline = time.monotonic() + 5
        while got != [16] and time.monotonic() < deadline:
            time.sleep(0.02)
        assert got == [16]
    finally:
        lane.close()


@pytest.mark.parametrize("state", [ExploreState(lam=2 / 3, points=2000),
                                   ExploreState(nu=1.0, points=2000)], ids=["qmom", "moments"])
def test_a_newer_request_stops_a_solve_inside_the_solver(state):
    """QMOM and the moment ODEs run in the lane's thread (a process start would cost more
    than their targets); a newer request stops a solve where it is, inside the solver, and
    the newer result is delivered."""
    got, stopped, started = [], [], threading.Event()

    def qmom_until_stopped():
        started.set()
        try:
            while True:
                compute.solve_state(state)
        except Superseded:
            stopped.append(traceback.extract_tb(sys.exc_info()[2])[-1].filename)
            raise

    compute.warm_up()  # as the server does before it serves: the solvers' imports
    lane = Lane("test", lambda r, info: got.append(r), lambda m, info: got.append(m))
    try:
        lane.submit(qmom_until_stopped)
        assert started.wait(30)
        time.sleep(0.05)
        lane.submit(math.factorial, (5,))
        deadline = time.monotonic() + 30
        while not got and time.monotonic() < deadline:
            time.sleep(0.01)
        assert got == [120] and len(stopped) == 1
        assert stopped[0] != __file__  # in the solver (granmix or scipy), not between solves
        assert not lane.cancel()  # nothing left running
    finally:
        lane.close()


def test_solves_wait_for_the_servers_warm_up():
    """The server's warm-up loads the solvers' modules on a thread; a session's solve that
    comes meanwhile waits for it (two threads must not load one lazy module at once)."""
    compute.start_warm_up()
    assert compute._WARMING.is_set()
    curve = compute.solve_state(ExploreState(lam=2 / 3, points=5, theta_max=10.0))
    assert not compute._WARMING.is_set() and curve["method"] == "qmom"


def test_lane_says_while_a_computation_is_in_its_thread():
    """The page's texts wait while the curve's solve is in the lane's thread."""
    release = threading.Event()
    done = []
    lane = Lane("test", lambda r, info: done.append(r), lambda m, info: done.append(m))
    try:
        assert not lane.in_thread
        lane.submit(release.wait, (30,))
        assert lane.in_thread
        release.set()
        deadline = time.monotonic() + 30
        while not done and time.monotonic() < deadline:
            time.sleep(0.01)
        assert done == [True] and not lane.in_thread
    finally:
        lane.close()


def test_lane_cancel_stops_a_slow_process():
    got, busy = [], []
    lane = Lane("test", lambda r, info: got.append(r), lambda m, info: got.append(m),
                lambda b, info: busy.append(b))
    try:
        lane.submit(time.sleep, (60,), slow=True)
        deadline = time.monotonic() + 30
        while lane.busy is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert lane.busy is not None
        process = lane._process
        t0 = time.monotonic()
        assert lane.cancel()
        # only the lane's thread reaps the process (a second thread polling the same child
        # races in multiprocessing); it reports "not busy" once the process has ended
        while len(busy) < 2 and time.monotonic() - t0 < 5:
            time.sleep(0.02)
        assert busy == [True, False] and time.monotonic() - t0 < 5
        assert process.exitcode is not None and not os.path.exists(f"/proc/{process.pid}")
        assert got == []
        deadline = time.monotonic() + 30
        lane.submit(math.factorial, (5,), slow=True)  # the lane still works
        while got == [] and time.monotonic() < deadline:
            time.sleep(0.02)
        assert got == [120]
    finally:
        lane.close()


def test_lane_reports_errors_as_one_line():
    got = []
    lane = Lane("test", lambda r, info: got.append(("ok", r)),
                lambda m, info: got.append(("error", m)))
    try:
        lane.submit(solve, ({"beta": -1.0}, [0.0, 1.0]))
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            time.sleep(0.02)
        assert got[0][0] == "error" and "beta" in got[0][1]
    finally:
        lane.close()


# --- the command and the server -----------------------------------------------------------
def test_cli_starts_without_bokeh():
    code = ("import sys, granmix.cli as c; c.build_parser(); "
            "print(any(m.split('.')[0] in ('bokeh', 'tornado', 'panel') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": SRC, "PATH": "/usr/bin:/bin"}, check=True)
    assert out.stdout.strip() == "False"


def test_bad_data_file_exits_2_before_serving(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,S\n0,0\n")
    assert cli_main(["explore", "--no-browser", "--data", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "no column 't'" in err and "Traceback" not in err


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")


@pytest.mark.slow  # the browser test also serves, exports and stops by SIGTERM, by default
@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_server_serves_exports_and_stops_on_signal(signame):
    import signal

    from granmix.explore.browser import server_output, start_server

    def get(path):
        with urllib.request.urlopen(url + path, timeout=30) as response:
            return response.read()

    proc, url = start_server("--data", str(DATA), "--quantity", "S,scale")
    try:
        assert b"granmix explore" in get("")
        # a session's document, as the server builds it from a link: --data preloaded
        from bokeh.client import pull_session

        with pull_session(url=url, arguments={"xscale": "linear", "theta_max": "100",
                                              "points": "11"}) as session:
            doc = session.document
            assert len(doc.get_model_by_name("data_C1").data["theta"]) == 9
            assert len(doc.get_model_by_name("data_Cavg_norm").data["theta"]) == 9
            np.testing.assert_allclose(doc.get_model_by_name("main_source").data["theta"],
                                       np.linspace(0, 100, 11))
        assert b"--beta 0.1 " in get("export/commands.sh?beta=0.1")
        with pytest.raises(urllib.error.HTTPError) as info:
            get("export/curves.csv?beta=oops")
        assert info.value.code == 400
        info.value.close()
    finally:
        proc.send_signal(getattr(signal, signame))
        rc = proc.wait(timeout=60)  # its interpreter's exit takes seconds under load
        err = server_output(proc)
        proc.stderr.close()
    assert rc == 0, err
    assert "stopped" in err and "Traceback" not in err


def test_port_in_use_is_one_line(capsys):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert cli_main(["explore", "--no-browser", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"port {port}" in err and "in use" in err


def test_host_beyond_loopback_is_warned_about(capsys):
    """--host binds elsewhere with a printed warning (here the port is taken, so the server
    stops right after it); the default loopback prints none."""
    import socket

    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", 0))
        s.listen()
        port = s.getsockname()[1]
        assert cli_main(["explore", "--no-browser", "--port", str(port),
                         "--host", "0.0.0.0"]) == 2
        warned = capsys.readouterr().err
        assert cli_main(["explore", "--no-browser", "--port", str(port)]) == 2
        quiet = capsys.readouterr().err
    assert "warning: serving on 0.0.0.0, not loopback" in warned and "in use" in warned
    assert "warning" not in quiet and "in use" in quiet



def test_qmom_check_is_the_solvers_error_estimate():
    """The explorer's slider path skips QMOM's K + 1 run (same C0, C1, tested by the command
    test); the estimate it shows afterwards is the solver's own C_err relative to C."""
    state = ExploreState(lam=2 / 3, theta_max=100.0, points=40)
    check = compute.qmom_check(state)
    ref = solve(state.model(), state.theta(), method="qmom")
    ok = ref.C1 > 0
    assert check["C1"] == pytest.approx(np.max(ref.extra["C1_err"][ok] / ref.C1[ok]))
    assert check["nodes"] == 4 and 0 < check["C1"] < 1


def test_app_refuses_a_bad_value_by_name_and_keeps_the_view():
    """The Bokeh document without a server: a bad θ range is refused with a one-line error,
    the state and the curve stay, and the next good move redraws from granmix.solve."""
    from bokeh.document import Document

    from granmix.explore.app import Explorer

    app = Explorer(Document())
    try:
        before = np.array(app.main_source.data["C1"])
        app._update(theta_min=1e9)
        assert "theta_min" in app.error.text and app.state.theta_min == 1e-3
        np.testing.assert_array_equal(app.main_source.data["C1"], before)
        app.widgets["beta"].value = math.log10(0.2)  # the slider's callback, as from the page
        assert app.state.beta == 0.2 and app.error.text == ""
        ref = solve(ExploreState(beta=0.2).model(), ExploreState().theta(), method="analytic")
        np.testing.assert_array_equal(app.main_source.data["C1"], ref.C1)
        app.widgets["method"].value = "moments"
        app.widgets["lam"].value = 0.66667  # snapped to 2/3: the moment ODEs refuse it
        assert app.state.lam == 2 / 3
        assert "moments" in app.error.text and len(app.main_source.data["C1"]) == 0
        with pytest.raises(ParameterError) as refused:  # refused at once, in solve's words
            solve(app.state.model(), app.state.theta(), method="moments")
        assert app.error.text == f"error: {refused.value}".replace("'", "&#x27;")
        app.figure_format.value = "svg"  # the plots' save tool then writes SVG
        assert {p.output_backend for p in app.figures.values()} == {"svg"}
        app.widgets["xscale"].value = "linear"  # rebuilt plots keep the format
        assert {p.output_backend for p in app.figures.values()} == {"svg"}
    finally:
        app._destroyed(None)


def test_difference_of_two_methods_on_their_common_rows():
    """moments against the closed forms (ν = 0, λ = 1): two solvers of the same equations,
    so their curves agree to the moment ODEs' tolerance; QMOM stops at the horizon and is
    compared on the rows it covers."""
    state = ExploreState(lam=1.0, theta_max=1e3, points=50)
    closed, ode = compute.solve_state(state), compute.solve_state(state, "moments")
    d = compute.difference(closed, ode)
    assert d["rows"] == 51 and d["C1"] < 1e-7 and d["C0"] < 1e-7
    q = compute.solve_state(state.with_(lam=2 / 3))
    d = compute.difference(q, compute.solve_state(state.with_(lam=2 / 3), "qmom"))
    assert d["rows"] == len(q["theta"]) and d["C1"] == 0.0


def test_a_slider_move_sends_only_what_changes_the_curves():
    """What a β move sends to the page (Bokeh's change events): one data source, holding the
    curve, its Table 1 lines and its horizon, so that the page gets one message and repaints
    each plot once; no axis range (the page sets it), no kmc band, no legend and no text
    (those follow later). The horizon is the solver's; the lines cover the last two decades
    of θ and end on the curve's last point."""
    from bokeh.document import Document
    from bokeh.document.events import ColumnDataChangedEvent, ModelChangedEvent

    from granmix.explore.app import Explorer

    doc = Document()
    app = Explorer(doc)
    events = []
    try:
        app._flush_text()
        laws = [app.law_items[q].label for q in ("C0", "Cavg_norm", "C1")]
        doc.on_change(events.append)
        app.widgets["beta"].value = math.log10(0.06)
        changed = {(e.model.name, getattr(e, "attr", None)) for e in events
                   if isinstance(e, ModelChangedEvent | ColumnDataChangedEvent)}
        assert changed == {("beta", "value"), ("main_source", "data")}
        # only the columns that change: θ stays
        (cols,) = [e.cols for e in events if isinstance(e, ColumnDataChangedEvent)]
        assert "theta" not in cols and {"C0", "Cavg_norm", "C1"} <= set(cols)
        data = app.main_source.data
        assert sorted(data) == ["C0", "C0_law", "C1", "C1_law", "Cavg_norm", "Cavg_norm_law",
                                "horizon", "theta"]
        state = ExploreState(beta=0.06)
        ref = solve(state.model(), state.theta(), method="analytic")
        assert data["horizon"][0] == ref.horizon and np.isnan(data["horizon"][1:]).all()
        for q in ("C0", "Cavg_norm", "C1"):
            drawn = ~np.isnan(data[f"{q}_law"])
            assert data["theta"][drawn].min() >= 1e4 / 100 and drawn[-1]
            assert data[f"{q}_law"][-1] == pytest.approx(data[q][-1], rel=1e-12)
        app._flush_text()
        # the legends keep their texts (a new one would lay the plot out again): the laws'
        # rates at these parameters are in the status
        assert laws == [app.law_items[q].label for q in ("C0", "Cavg_norm", "C1")]
        assert [app.law_items[q].visible for q in ("C0", "Cavg_norm", "C1")] == [True] * 3
        rate = 0.06 / ExploreState().alpha  # (N - 1) β / α, N = 2 (Table 1, ν = λ = 0)
        assert f"rate {rate:.4g}" in app.status.html
        # outside Table 1 (QMOM): no lines, no legend entries
        app._show_main(compute.compute_view(ExploreState(lam=2 / 3)), None)
        assert np.isnan(app.main_source.data["C1_law"]).all()
        assert not any(app.law_items[q].visible for q in ("C0", "Cavg_norm", "C1"))
        # BokehJS reads a plot's output backend only when it builds the plot's view (which
        # the save tool exports): choosing SVG gives new plots drawn as SVG, with the curve
        before = list(app.figures.values())
        app.figure_format.value = "svg"
        assert all(p.output_backend == "svg" for p in app.figures.values())
        assert not set(map(id, before)) & set(map(id, app.figures.values()))
        assert app.curves_panel.children == list(app.figures.values())
        assert len(app.main_source.data["theta"]) == ExploreState().points + 1
    finally:
        app._destroyed(None)



def test_only_a_module_being_loaded_counts_as_importing(tmp_path, monkeypatch):
    """A lane leaves a thread that loads a module alone (the module would stay half made);
    the thread running this test, in no import, is not importing."""
    import importlib

    from granmix.explore.jobs import _importing

    (tmp_path / "granmix_test_slow_module.py").write_text(
        "import builtins\nbuiltins.granmix_test_gate.wait(30)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    gate, inside = threading.Event(), threading.Event()
    import builtins
    monkeypatch.setattr(builtins, "granmix_test_gate", gate, raising=False)
    monkeypatch.delitem(sys.modules, "granmix_test_slow_module", raising=False)

    def load():
        inside.set()
        importlib.import_module("granmix_test_slow_module")

    thread = threading.Thread(target=load, daemon=True)
    thread.start()
    try:
        assert inside.wait(30)
        deadline = time.monotonic() + 30
        while not _importing(thread) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _importing(thread)
    finally:
        gate.set()
        thread.join(30)
    sys.modules.pop("granmix_test_slow_module", None)
    assert not _importing(threading.current_thread())
