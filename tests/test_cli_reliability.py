"""Regression tests of the robustness issue: every reproducer it lists, and the CLI contract
(exit 0 or 2, 3 for a bug; one line on stderr; no output after a failure; no clobbering)."""

import math
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

import granmix
from granmix import cli, metrics
from granmix.cli import main
from granmix.errors import GranmixError, ParameterError
from granmix.model import MixingModel
from granmix.particles import parse_dump
from granmix.particles.indices import cell_counts, grid_indices
from granmix.solvers import analytic


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(code, err, needle, status=2):
    assert code == status, err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    assert needle in err, err


def dump(n=40, seed=0, time_item=None, sep=" "):
    """A small LAMMPS dump; ``sep`` joins the words of every line."""
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * 10
    lines = []
    if time_item is not None:
        lines += ["ITEM: TIME", time_item]
    lines += ["ITEM: TIMESTEP", "0", "ITEM: NUMBER OF ATOMS", str(n),
              "ITEM: BOX BOUNDS ff ff ff", "0 10", "0 10", "0 10",
              "ITEM: ATOMS id type x y z radius"]
    for i in range(n):
        x, y, z = (float(v) for v in pos[i])
        lines.append(f"{i + 1} {1 + i % 2} {x!r} {y!r} {z!r} 0.6")
    return "\n".join(sep.join(line.split(" ")) for line in lines) + "\n"


# --- output paths, checked before the work --------------------------------------------------
@pytest.mark.parametrize("argv_tail, needle", [
    (["-o", "{tmp}/missing/out.csv"], "does not exist"),
    (["-o", "{tmp}"], "is a directory"),
    (["-o", "{tmp}/file.txt/out.csv"], "is not a directory"),
    (["--method", "kmc", "--trajectories", "{tmp}/nodir/t.nc"], "does not exist"),
])
def test_solve_output_path_refused_at_parse_time(argv_tail, needle, tmp_path, capsys,
                                                monkeypatch):
    from granmix.cli import solve as solve_cli

    def no_work(*args, **kwargs):
        raise AssertionError("solved before the output path was checked")

    monkeypatch.setattr(solve_cli, "solve", no_work)  # refused before any work
    (tmp_path / "file.txt").write_text("x")
    argv = ["solve", "--theta", "0,1", *[a.format(tmp=tmp_path) for a in argv_tail]]
    code, out, err = run(argv, capsys)
    one_line_error(code, err, needle)
    assert out == ""


@pytest.mark.parametrize("argv, needle", [
    (["map", "--axis", "alpha=1,2", "--plot", "{tmp}/m.bmp"], "unknown extension"),
    (["map", "--axis", "alpha=1,2", "--plot", "{tmp}/file.txt/m.png"], "is not a directory"),
    (["distribution", "-o", "{tmp}/d.txt"], "unknown extension"),
    (["distribution", "--figure", "{tmp}/no/d.png"], "does not exist"),
    (["fit", "data.csv", "--json", "{tmp}"], "is a directory"),
    (["particles", "x.dump", "-T", "2", "--netcdf", "{tmp}/x.txt"], "unknown extension"),
    (["paper", "--out", "{tmp}/file.txt/sub"], "is a file"),
])
def test_every_command_checks_its_output_paths(argv, needle, tmp_path, capsys):
    (tmp_path / "file.txt").write_text("x")
    code, out, err = run([a.format(tmp=tmp_path) for a in argv], capsys)
    one_line_error(code, err, needle)


def test_failed_run_neither_leaves_nor_clobbers_outputs(tmp_path, capsys, monkeypatch):
    """A run that fails after writing one output leaves the old files as they were."""
    from granmix import io

    old = tmp_path / "out.csv"
    old.write_text("precious\n")
    new = tmp_path / "new.csv"
    from granmix.cli import solve as solve_cli

    def failing_run(args):
        io.emit("first output\n", args.output)
        io.atomic_write_text(new, "second output\n")
        raise ParameterError("failed after writing")

    monkeypatch.setattr(solve_cli, "run", failing_run)
    code, out, err = run(["solve", "--theta", "0,1", "-o", str(old)], capsys)
    one_line_error(code, err, "failed after writing")
    assert old.read_text() == "precious\n"
    assert not new.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]  # no temporary left


# --- the error funnel -------------------------------------------------------------------------
def test_unexpected_exception_is_exit_3_with_log(tmp_path, capsys, monkeypatch):
    from granmix.cli import solve as solve_cli

    def buggy(args):
        return 1 / 0

    monkeypatch.setattr(solve_cli, "run", buggy)
    monkeypatch.setenv("GRANMIX_LOG_DIR", str(tmp_path))
    code, _, err = run(["solve", "--theta", "0,1"], capsys)
    one_line_error(code, err, "ZeroDivisionError", status=3)
    assert "bug" in err and cli.BUG_REPORT in err
    (log,) = tmp_path.glob("granmix-bug-*.log")
    assert "Traceback" in log.read_text() and str(log) in err
    code, _, err = run(["solve", "--theta", "0,1", "--debug"], capsys)
    assert code == 3 and "Traceback" in err  # --debug shows it


def test_unknown_flag_gets_did_you_mean(capsys):
    code, _, err = run(["solve", "--theta", "0,1", "--alpah", "3"], capsys)
    one_line_error(code, err, "did you mean --alpha?")
    code, _, err = run(["particles", "f", "-T", "1", "--relabls", "3"], capsys)
    one_line_error(code, err, "did you mean --relabels?")
    code, _, err = run(["slove", "--theta", "0,1"], capsys)
    one_line_error(code, err, "did you mean solve?")
    code, _, err = run(["solve", "--kernel", "prodcut", "--theta", "0,1"], capsys)
    one_line_error(code, err, "did you mean product?")


def test_library_warnings_do_not_reach_stderr(capsys, monkeypatch):
    import warnings

    from granmix.cli import solve as solve_cli

    def noisy(args):
        warnings.warn("overflow encountered in exp", RuntimeWarning, stacklevel=1)
        np.log(np.array([0.0]))  # numpy's own RuntimeWarning
        return 0

    monkeypatch.setattr(solve_cli, "run", noisy)
    code, _, err = run(["solve", "--theta", "0,1"], capsys)
    assert code == 0 and err == ""


# --- extreme values -------------------------------------------------------------------------
@pytest.mark.parametrize("argv, needle", [
    (["solve", "--nu", "1e308", "--theta", "0,1"], "nu"),
    (["solve", "--c00", "5e-324", "--theta", "0,1"], "initial cluster size"),
    (["solve", "-N", "99999999999999999999", "--theta", "1"], "daughters"),
    (["solve", "--points", "99999999999999999999", "--theta-max", "1"], "points"),
    (["solve", "--alpha", "nan", "--theta", "1"], "alpha"),
    (["solve", "--c10", "1e-300", "--theta", "0,1"], "c10"),  # found by the fuzzer
    (["distribution", "--lam", "1e12"], "lam"),
    (["distribution", "--c00", "1e-100", "-o", "x.nc"], "initial cluster size"),
    (["solve", "--method", "discrete", "--c00", "1e-30", "--theta", "0,1"], "too large"),
    (["map", "--axis", "alpha=1,2", "--scheduler", "inproc://x"], "scheduler"),
    (["particles", "x.dump", "-T", "2", "--time-origin", "nan"], "time-origin"),
    (["particles", "x.dump", "-T", "2", "-R", "100000000"], "relabels"),
])
def test_extreme_values_are_refused(argv, needle, capsys):
    code, out, err = run(argv, capsys)
    one_line_error(code, err, needle)
    assert out == ""


def test_dump_with_infinite_time_is_refused(tmp_path, capsys):
    p = tmp_path / "inf.dump"
    p.write_text(dump(time_item="inf"))
    code, out, err = run(["particles", str(p), "-T", "2"], capsys)
    one_line_error(code, err, "not finite")


# --- hangs ------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["solve", "--theta", "0,1e50"],
    ["solve", "--theta", "0,1e-320"],
    ["solve", "--nu", "1", "--theta-max", "1e-320", "--points", "10", "--log"],
])
def test_former_hangs_end_quickly(argv, capsys):
    t0 = time.process_time()  # CPU time, so that a loaded machine does not fail it
    code, out, err = run(argv, capsys)
    assert time.process_time() - t0 < 20  # they ran for over 70 s
    assert code == 0, err
    assert "Traceback" not in err and "nan" not in out.lower()


# Found by `make fuzz` (1000 command lines per sub-command) at the end of the fourth round:
# the discrete solver followed aggregates that grow without bound (a huge theta_max with
# beta = 0, or a huge alpha) for minutes. Now the automatic grid stops at its largest top
# with the status "truncated" (first case: about 3 s of CPU) and the ladder of section
# densities starts no solve forecast to pass the time limit (second case: it succeeds at 32
# sections per doubling in about 18 s of CPU). Their bound is CPU time, so that a loaded
# machine does not fail them; the wall-clock timeout (600 s) is only a backstop.
UNBOUNDED_AGGREGATION = [
    ["distribution", "--theta-max", "909051362600862.0", "--points", "4", "--c00", "0.05",
     "--beta", "0"],
    ["distribution", "--theta-max", "10", "--points", "4", "--alpha", "32764469",
     "--c00", "0.05"],
]


def _child_cpu_seconds() -> float:
    import resource

    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


@pytest.mark.slow
@pytest.mark.parametrize("argv", UNBOUNDED_AGGREGATION)
def test_unbounded_aggregation_ends_within_a_minute(argv, tmp_path):
    out = tmp_path / "out.nc"
    cmd = [sys.executable, "-m", "granmix", *argv, "-o", str(out)]
    cpu = _child_cpu_seconds()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    cpu = _child_cpu_seconds() - cpu
    assert cpu < 60, f"{cpu:.1f} s of CPU: {' '.join(argv)}"
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and out.exists()
    if "--beta" in argv:  # the mass reaches 2^40 by theta ~ 6e10: truncated, with a warning
        assert "granmix: warning: truncated" in proc.stderr
        assert "--max-size" in proc.stderr and "2199023255552" in proc.stderr
        strict = subprocess.run([*cmd, "--strict"], capture_output=True, text=True,
                                timeout=600)
        assert strict.returncode == 1, strict.stderr  # the CLI's rule for a non-success


def test_automatic_grid_stops_at_its_largest_top(monkeypatch):
    """Unbounded aggregation (beta = 0) on a small largest top: the integration stops when
    the mass reaches it, truncated, with the rows before it, and does not refine further."""
    from granmix.solvers.discrete import solver

    monkeypatch.setattr(solver, "MAX_AUTO_TOP", 2**14)
    m = MixingModel(c00=0.05, beta=0)
    res = granmix.solve(m, [0.0, 1.0, 10.0, 1e3, 1e6], method="discrete")
    assert res.status == solver.TRUNCATED and not res.success
    assert 10.0 < res.stopped_at < 1e3 and res.theta.size == 3
    assert "16384" in res.message and "max_size" in res.message
    assert res.settings["sections_per_doubling"] == 8  # the first density: no refinement
    assert res.counters["top_octave_mass"] < 1e-6  # the rows kept are not yet cut
    assert res.counters["mass_defect"] < 1e-8
    # a fixed max_size beyond the automatic largest top goes on past it
    fixed = granmix.solve(m, [0.0, 1.0, 10.0, 100.0], method="discrete", max_size=2**16,
                          sections_per_doubling=8)
    assert fixed.theta.size == 4


def test_ladder_does_not_start_a_solve_forecast_past_the_time_limit():
    from granmix.solvers.discrete.solver import _Budget

    budget = _Budget(10.0)
    assert budget.afford(16)  # fewer than two solves timed: the first two always run
    budget.took[:] = [1.0, 3.0]  # forecast 3 x 3 = 9 s, within the 10 s left
    assert budget.afford(32) and not budget.notes
    budget.took[:] = [1.0, 4.0]  # forecast 16 s
    assert not budget.afford(32)
    assert "32 sections per doubling not tried" in budget.notes[0]
    budget.took[:] = [3.0, 3.1]  # at least twice the last one
    budget.deadline -= 4.0
    assert not budget.afford(64)


def test_tiny_span_keeps_the_initial_state():
    res = granmix.solve(MixingModel(), [0.0, 1e-320])
    assert res.C1[-1] == res.C1[0] and res.C2[-1] == res.C2[0]


# --- numerics ---------------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # scipy's trial steps; the CLI hides them
def test_moments_rhs_no_overflow_error():
    m = MixingModel(alpha=0.0457, beta=102.5, daughters=7, nu=1, lam=0, kernel="equal",
                    c10=0.0211, c00=2.6e-10)
    res = granmix.solve(m, np.concatenate([[0], np.geomspace(1e-6, 6403, 40)]),
                        method="moments")
    for name, col in res.columns().items():
        assert np.all(np.isfinite(col)) and np.all(col >= 0), name


def test_dispersal_time_no_overflow_error():
    m = MixingModel(alpha=2.06e5, beta=2.0e-6, daughters=8, c10=0.0307, c00=1.06e-9)
    t = analytic.dispersal_time(m)
    assert t is None or t > 0  # e^{alpha I_d} overflows: dispersal never comes (inf)
    res = granmix.solve(m, [0, 1, 10, 100])
    assert np.all(np.isfinite(res.C1))


def test_polydispersity_never_inf_or_spurious_zero():
    m = MixingModel(alpha=733, beta=15819, daughters=11, kernel="equal", c00=0.0095)
    res = granmix.solve(m, np.concatenate([[0], np.geomspace(1e-6, 1e4, 60)]))
    p = res.polydispersity
    assert not np.isinf(p).any()
    kept = res.C1 > 0
    assert np.all(p[kept & ~np.isnan(p)] >= 1 - 1e-9)  # Cauchy-Schwarz where defined
    assert np.isnan(p).any() == (metrics.polydispersity_note(p) is not None)
    m2 = MixingModel(lam=1, c10=0.5)
    for th in (1450.0, 1480.0):
        p2 = granmix.solve(m2, [0.0, th]).polydispersity
        assert not np.isinf(p2).any() and not p2[-1] == 0.0


def test_degenerate_series_refused_with_reason():
    for t, y in (([1, 1, 1], [1, 2, 3]), ([0, 1], [1, 0.5]), ([0, 1, 2], [0, 0, 0])):
        with pytest.raises(ParameterError):
            metrics.exponential_rate(t, y, 0, math.inf)
        with pytest.raises(ParameterError):
            metrics.local_slope(t, y, 0, math.inf)


def test_constant_series_fit_is_one_line(tmp_path, capsys):
    p = tmp_path / "const.csv"
    p.write_text("t,S\n" + "".join(f"{i},0.5\n" for i in range(12)))
    code, _, err = run(["fit", str(p), "--cases", "0:0"], capsys)
    assert code in (0, 2) and "Traceback" not in err and "DLASCL" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1


# --- readers ----------------------------------------------------------------------------------
@pytest.mark.parametrize("sep", [" ", "\t", "  ", " \t "])
def test_dump_whitespace_as_lammps_reads_it(sep):
    ref = parse_dump(dump().encode(), "a")[0]
    (s,) = parse_dump(dump(sep=sep).encode(), "b")
    np.testing.assert_array_equal(s.positions, ref.positions)
    np.testing.assert_array_equal(s.types, ref.types)


def test_degenerate_boxes_refused():
    pos = np.zeros((10, 3))
    tracer = np.arange(10) % 2 == 0
    with pytest.raises(ParameterError):
        cell_counts(pos, tracer, 1.0, np.zeros(3), np.zeros(3), [True, False, False])
    with pytest.raises(ParameterError):
        cell_counts(np.array([[0, 0, 0], [1e300, 0, 0]]), [True, False], 1e-300)
    with pytest.raises(ParameterError):  # every particle in one cell
        grid_indices(pos, tracer, 1.0)
    with pytest.raises(ParameterError):
        cell_counts(np.array([[np.inf, 0, 0]]), [True], 1.0)
    with pytest.raises(GranmixError, match="zero length"):
        parse_dump(dump().replace("ITEM: BOX BOUNDS ff ff ff\n0 10", "ITEM: BOX BOUNDS pp ff ff\n"
                                  "0 0").encode(), "z")


def test_real_entry_point_bug_and_usage_statuses(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), GRANMIX_LOG_DIR=str(tmp_path))
    bad = subprocess.run([sys.executable, "-m", "granmix", "solve", "--thta", "1"],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "did you mean --theta?" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


# --- the remaining reproducers ------------------------------------------------------
NON_FINITE = re.compile(r"(?<![\w.])-?(nan|inf|infinity)(?![\w.])", re.IGNORECASE)


@pytest.mark.parametrize("argv", [
    ["solve", "--lam", "1", "--c10", "0.5", "--theta", "0,1450,1480"],  # C1 underflows
    ["solve", "--alpha", "733", "--beta", "15819", "-N", "11", "--kernel", "equal", "--c00",
     "0.0095", "--theta-max", "1e4", "--points", "5", "--log"],  # polydispersity was inf
])
def test_solve_never_prints_nan_or_inf(argv, capsys):
    for fmt in ("csv", "json"):
        code, out, err = run([*argv, "--format", fmt], capsys)
        assert code == 0, err
        assert not NON_FINITE.search(out), out
        assert "polydispersity missing" in err  # ... and the warning says why
    rows = [line.split(",") for line in run(argv, capsys)[1].splitlines()]
    assert rows[-1][rows[0].index("polydispersity")] == ""  # an empty field: missing


#: A log grid, and the linear grid of ``granmix solve --theta-max 1e4`` (steps of 100).
HORIZON_GRIDS = {"log": np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 28)]),
                 "linear": np.linspace(0.0, 1e4, 101)}


@pytest.mark.parametrize("grid", list(HORIZON_GRIDS))
@pytest.mark.parametrize("kw, exists", [
    (dict(alpha=6.95e6, beta=3e-6, daughters=11, lam=1.0, c00=2.79e-5, c10=1.61e-3), True),
    (dict(alpha=2.01e5, beta=2764.0, daughters=18, lam=0.0, c00=1.06e-3, c10=0.193), True),
    pytest.param(dict(alpha=1.81e7, beta=61.1, daughters=12, lam=0.0, c00=3.09e-8,
                      c10=1.49e-3), True, marks=pytest.mark.slow),
    (dict(alpha=1e7, beta=0.05, lam=0.0, c00=0.01, c10=0.01), False),  # Cavg_0 = 1, rises
    # Cavg_0 = 1, rises, then falls through one within the linear grid's first step: the
    # code of the issue gave 0.0 against 26.03 and 14.88 (found by running that code again)
    (dict(alpha=1000.0, beta=1.0, daughters=2, c00=0.03, c10=0.03), True),
    (dict(alpha=224192.1584089584, beta=1.0000000000023026, daughters=34, lam=1.0,
          q=5.051645133897426, c00=0.5, c10=0.5), True),
])
def test_closed_forms_and_moment_odes_agree_on_the_horizon_at_extreme_alpha(kw, exists, grid):
    """The issue found None against 0.0132, and 0.0 against 4.03, at extreme alpha: the
    horizon (Cavg = 1) of the closed forms and of the moment ODEs, two solvers of one model,
    must not depend on the grid the result is asked on."""
    m = MixingModel(**kw)
    theta = HORIZON_GRIDS[grid]
    a = granmix.solve(m, theta, method="analytic", second_moment=False)
    b = granmix.solve(m, theta, method="moments")
    assert (a.horizon is not None) == (b.horizon is not None) == exists, (a.horizon, b.horizon)
    if exists:
        assert a.horizon == pytest.approx(b.horizon, rel=1e-6)
        lo = a.horizon * (1 - 1e-6)  # Cavg >= 1 before the horizon, on a fine grid
        fine = np.concatenate([[0.0], np.geomspace(1e-9 * lo, lo, 400)])
        early = granmix.solve(m, fine, method="analytic", second_moment=False)
        assert np.all(early.C1 >= early.C0 * (1 - 1e-9))


def test_qmom_stop_without_a_sign_change_inside_the_step():
    """qmom._locate_stop raised ValueError (brentq without a bracket) when C^avg was below one
    at the end of a step but the dense output put both ends on the same side."""
    from granmix.solvers import qmom

    system = qmom.QMOMSystem(MixingModel(lam=0.5), 2, 1e-10)
    for ends in ((0.5, 0.2), (-0.1, -0.3)):  # ln C1 - ln C0 at both ends: no crossing inside

        def dense(t, ends=ends):
            state = system.initial_state()
            state[1] = state[0] + (ends[0] if t <= 1.0 else ends[1])
            return state

        tc, status, _ = qmom._locate_stop(system, dense, 1.0, 2.0, cavg_ok=False,
                                          overflow=False, flag=qmom.Q.REALIZABLE)
        assert tc == (2.0 if ends[0] > 0 else 1.0) and status == qmom.STOPPED_CAVG


@pytest.mark.slow
def test_discrete_time_limit_reproducer():
    """The issue's discrete case that ran for minutes stops at its time limit with a status
    that says so."""
    m = MixingModel(alpha=43, beta=0.47, daughters=20, nu=1, lam=1, q=0.18, c10=0.115,
                    c00=0.115 / 3)
    t0 = time.perf_counter()
    res = granmix.solve(m, [0.0, 1.0, 10.0, 100.0], method="discrete", time_limit=1.0)
    assert time.perf_counter() - t0 < 60
    assert "limit" in res.status and "time_limit" in res.message


@pytest.mark.slow
def test_discrete_mass_balance_reproducer(capsys):
    """The issue's command: S + sum i C_i = C1_0 holds to the integration tolerance (README),
    and the defect is reported with the result (it measured 1.0e-10; 2.3e-9 at rtol 1e-6)."""
    import json

    code, out, err = run(["solve", "--method", "discrete", "--lam", "1", "--c00", "0.1",
                          "--theta-max", "1e4", "--points", "20", "--log", "--format", "json"],
                         capsys)
    assert code == 0, err
    meta = json.loads(out)["metadata"]
    assert 0 <= meta["counter_mass_defect"] < meta["setting_rtol"]


def test_a_failed_run_removes_the_folders_it_created(tmp_path):
    """``paper --out`` creates its folder: a failure or an interrupt removes it again, with
    the files written into it, and leaves a folder that existed before."""
    from granmix import io

    with pytest.raises(ParameterError), io.transaction():
        out = io.make_directory(tmp_path / "new" / "paper")
        io.atomic_write_text(out / "table1.csv", "x\n")
        raise ParameterError("failed mid-way")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "old").mkdir()
    with pytest.raises(ParameterError), io.transaction():
        io.atomic_write_text(io.make_directory(tmp_path / "old") / "a.csv", "x\n")
        raise ParameterError("failed mid-way")
    assert [p.name for p in tmp_path.iterdir()] == ["old"] and not any((tmp_path / "old").iterdir())


@pytest.mark.slow
def test_map_outputs_for_every_axis_name(tmp_path, capsys):
    """The issue's KeyError in cli/map.py was not seen again: every way to name an axis (N
    as an alias of daughters) and every output (CSV to stdout or a file, NetCDF, a figure
    over one and over two axes) ends with exit 0, and the files exist."""
    base = ["map", "--scheduler", "serial", "--points", "12", "--theta-max", "100"]
    for axes in (["--axis", "N=2,3"], ["--axis", "daughters=2,3", "--axis", "c00=1e-4,1e-3"],
                 ["--axis", "q=0.5,1", "--axis", "nu=0,1"]):
        for out in ([], ["-o", str(tmp_path / "m.csv")], ["-o", str(tmp_path / "m.nc"),
                                                         "--plot", str(tmp_path / "m.png")]):
            code, stdout, err = run([*base, *axes, *out], capsys)
            assert code == 0, err
            assert "Traceback" not in err and all(line.startswith("granmix") for line in
                                                  err.splitlines())
            if not out:
                assert stdout.splitlines()[0].split(",")[0] in ("N", "daughters", "q")
    assert {p.name for p in tmp_path.iterdir()} == {"m.csv", "m.nc", "m.png"}


# --- the reproducers with the inputs that raised them ----------------------------------------
# Each command below raised the named exception in the code the robustness issue was filed
# against (commit 5f4c714, run again to find these inputs); each must now be one line, exit 2.
@pytest.mark.parametrize("argv, needle", [
    # KeyError ('O', 8) in distribution.write_netcdf: N beyond int64 became an object attribute
    (["distribution", "-N", "99999999999999999999", "--c00", "0.1", "--theta-max", "1",
      "--points", "3", "-o", "{tmp}/k.nc"], "daughters"),
    # KeyError ('O', 8) in cli/map.py (the map's NetCDF), and ValueError for N beyond int32
    (["map", "--axis", "alpha=1,2", "-N", "99999999999999999999", "--method", "moments",
      "--scheduler", "serial", "--points", "12", "--theta-max", "100", "-o", "{tmp}/m.nc"],
     "daughters"),
    (["map", "--axis", "alpha=1,2", "-N", "3000000000", "--scheduler", "serial", "--points",
      "12", "--theta-max", "100", "-o", "{tmp}/m.nc"], "daughters"),
    # ValueError in plotting.sweep.plot_map: a figure name without a format, after the work
    (["map", "--axis", "alpha=1,2", "--scheduler", "serial", "--points", "12", "--theta-max",
      "100", "--plot", "{tmp}/m."], "unknown extension"),
    (["map", "--axis", "alpha=1,2", "--axis", "beta=1,2", "--axis", "nu=0,1", "--scheduler",
      "serial", "--plot", "{tmp}/m.png"], "one or two parameters"),
    # ValueError in sweep._run_dask: a scheduler address without a port
    (["map", "--axis", "alpha=1,2", "--points", "12", "--theta-max", "100", "--scheduler",
      "tcp://"], "cannot reach the Dask scheduler"),
    (["map", "--axis", "alpha=1,2", "--points", "12", "--theta-max", "100", "--scheduler",
      "tcp://host:abc"], "cannot reach the Dask scheduler"),
    # TypeError from distributed for a transport granmix does not install (found this round)
    (["map", "--axis", "alpha=1,2", "--points", "12", "--theta-max", "100", "--scheduler",
      "ucx://x"], "invalid scheduler"),
    # OverflowError in discrete.initial_cluster_size: C1_0/C0_0 = inf
    (["distribution", "--c00", "1e-310", "--theta-max", "1", "--points", "3"],
     "initial cluster size"),
    # ValueError (math domain error) in analytic.second_moment_linear: C1_0^2 underflows
    (["solve", "--c10", "1e-300", "--theta", "0,1"], "c10"),
    # MemoryError / ValueError in base.theta_grid: a grid beyond memory
    (["solve", "--theta-max", "100", "--points", "338353755593806976", "--log"], "points"),
    # ValueError (NaN) in qmom._locate_stop, from a huge breakage exponent
    (["solve", "--theta-max", "100", "--points", "8", "--log", "--nu", "3907364"], "nu"),
])
def test_reproducers_with_their_original_inputs(argv, needle, tmp_path, capsys):
    code, out, err = run([a.format(tmp=tmp_path) for a in argv], capsys)
    one_line_error(code, err, needle)
    assert list(tmp_path.iterdir()) == []
    if "cannot reach" in needle:  # the failed client no longer stays dask's default scheduler
        import dask
        from distributed.client import _get_global_client

        assert dask.config.get("scheduler", None) is None
        assert _get_global_client() is None  # nor dask's default client (a later write used it)


def test_netcdf_holds_integers_beyond_32_bits(tmp_path):
    """The KeyError / ValueError of write_netcdf: NetCDF-3 has no 64-bit integers, so an
    attribute or size beyond 2^31 (a --max-size of 3e9) failed the write after the solve."""
    import xarray as xr

    from granmix import io
    from granmix.distribution import read_distribution, write_netcdf

    res = granmix.solve(MixingModel(c00=0.5), [0.0, 0.01], method="discrete")
    big = res.replace(settings={**res.settings, "max_size": 3_000_000_000})
    write_netcdf(big, tmp_path / "d.nc")
    back = read_distribution(tmp_path / "d.nc")
    assert int(back.attrs["setting_max_size"]) == 3_000_000_000  # stored as text or float
    np.testing.assert_array_equal(back["distribution"].values, res.distribution.values)
    sizes = np.array([2, 3, 2**40], dtype=np.int64)
    ds = xr.Dataset({"C": ("size", [1.0, 2.0, 3.0])}, coords={"size": sizes},
                    attrs={"small": 7, "huge": 2**45, "flag": 1})
    io.write_netcdf3(ds, tmp_path / "s.nc")
    with xr.open_dataset(tmp_path / "s.nc", engine="scipy") as got:
        assert got["size"].values.tolist() == sizes.tolist()
        assert got.attrs["huge"] == 2**45 and got.attrs["small"] == 7
        assert got["size"].dtype.kind == "f" and np.asarray(got.attrs["small"]).dtype.kind == "i"


@pytest.mark.slow
def test_distribution_max_size_beyond_32_bits(tmp_path, capsys):
    """Found this round: ``--max-size 3000000000`` solved, then failed to write (exit 3)."""
    code, _, err = run(["distribution", "--c00", "0.5", "--theta-max", "0.01", "--points", "2",
                        "--max-size", "3000000000", "-o", str(tmp_path / "k.nc")], capsys)
    assert code == 0, err
    assert (tmp_path / "k.nc").exists()


@pytest.mark.parametrize("argv,needle", [
    (["--mode", "full", "--max-size", "100000"], "99999 classes"),
    (["--mode", "full", "--c00", "1e-5"], "full mode"),
    (["--sections-per-doubling", "1000", "--max-size", "1000000000"], "--sections-per-doubling"),
])
def test_a_grid_beyond_memory_is_refused_before_it_is_built(argv, needle, tmp_path, capsys):
    """Found by `make fuzz`: a run killed by the kernel's OOM killer (a full-mode grid of a
    huge --max-size or initial size builds classes x classes matrices beyond memory)."""
    out = tmp_path / "d.nc"
    code, _, err = run(["distribution", "--theta-max", "10", "--points", "4", *argv,
                        "-o", str(out)], capsys)
    one_line_error(code, err, needle)
    assert "16384 classes" in err and not out.exists()


def test_automatic_full_grid_stops_at_its_largest_class_count(monkeypatch):
    from granmix.solvers.discrete import solver

    monkeypatch.setattr(solver, "MAX_CLASSES", 200)
    res = granmix.solve(MixingModel(c00=0.05, beta=0), [0.0, 1.0, 10.0, 1e3], method="discrete",
                        mode="full")
    assert res.status == solver.TRUNCATED and res.theta.size < 4
    assert res.counters["classes"] <= 200 and "200 classes" in res.message


def test_huge_section_density_is_refused(tmp_path, capsys):
    """Found by `make fuzz` this round: `--sections-per-doubling 16337601` ran for over a
    minute of CPU building 10^7 pivots per doubling, however few distinct sizes they round
    to on a small grid."""
    out = tmp_path / "d.nc"
    code, _, err = run(["distribution", "--sections-per-doubling", "16337601", "--theta-max",
                        "10", "--points", "4", "--c00", "0.05", "-o", str(out)], capsys)
    one_line_error(code, err, "sections_per_doubling must be <= 1024")
    assert not out.exists()


def test_a_ladder_cut_by_its_forecast_says_so(monkeypatch):
    """The ladder's stop on the time forecast reaches the result's warnings (the forecast
    itself: test_ladder_does_not_start_a_solve_forecast_past_the_time_limit)."""
    from granmix.solvers.discrete import solver

    def afford(self, density):
        self.notes.append(f"{density} sections per doubling not tried: forecast 99 s")
        return False

    monkeypatch.setattr(solver._Budget, "afford", afford)
    res = granmix.solve(MixingModel(c00=0.5), [0.0, 0.1, 1.0], method="discrete")
    assert res.settings["sections_per_doubling"] == 8 and res.theta.size == 3
    assert "16 sections per doubling not tried" in res.counters["warnings"]
