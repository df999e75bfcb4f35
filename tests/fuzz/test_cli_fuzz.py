"""The CLI contract over mutated command lines, for every sub-command.

Each run starts from a small valid command and mutates it (values, flags, output paths).
Contract: exit 0 or 2 (3 is a bug, and so is 1 or an uncaught exception); after a failure
exactly one line on stderr (besides ``granmix: warning:`` lines), no traceback, and the
directory exactly as before (no output, no temporary file, nothing clobbered); no raw Python
warning on stderr; no run longer than 60 s. Runs are in-process (``granmix.cli.main``).

A run's length is its CPU time (``ITIMER_PROF``: the work it does, whatever the load of a
shared machine), with a wall-clock backstop of :data:`WALL_SECONDS` for a run that waits
without working; runs over 60 s of wall clock are counted apart (``over 60 s wall``).
"""

import contextlib
import io
import json
import os
import re
import signal
import time
from pathlib import Path

import pytest
from fuzz_strategies import OUTPUT_FLAGS, csv_series_text, dump_text, mutate_argv
from hypothesis import given

from granmix.cli import main

HANG_SECONDS = 60
#: A run that has not ended after this many seconds of wall clock hangs too (a deadlock).
WALL_SECONDS = 300

BASES = {
    "solve": (["solve", "--theta-max", "100", "--points", "8", "--log", "-o", "{d}/out.csv"],
              ["--nu", "--lam", "--alpha", "--beta", "-N", "--kernel", "--q", "--c00", "--c10",
               "--theta", "--theta-max", "--points", "--log", "--theta-min", "--method",
               "--rtol", "--nodes", "--format", "-o", "--particles", "--runs", "--seed"]),
    "distribution": (["distribution", "--theta-max", "10", "--points", "4", "--c00", "0.05",
                      "-o", "{d}/out.nc"],
                     ["--nu", "--lam", "--alpha", "--beta", "-N", "--c00", "--c10",
                      "--theta-max", "--points", "--mode", "--exact-max", "--max-size",
                      "--rtol", "-o", "--figure", "--sections-per-doubling"]),
    "fit": (["fit", "{d}/data.csv", "--cases", "0:0", "--quiet", "--json", "{d}/fit.json"],
            ["--quantity", "--time-column", "--cases", "--c00", "--lump-size", "--fit-c00",
             "--rtol", "--json", "--plot", "--sigma-column", "--option"]),
    "particles": (["particles", "{d}/two.dump", "-T", "2", "--no-progress", "-o",
                   "{d}/series.csv"],
                  ["-T", "--dt", "--time-origin", "-F", "-R", "--seed", "--cell",
                   "--min-cell-count", "--radius", "-o", "--netcdf", "--figure"]),
    "map": (["map", "--axis", "alpha=1,10", "--scheduler", "serial", "--points", "20",
             "-o", "{d}/map.csv"],
            ["--axis", "--nu", "--lam", "--alpha", "--beta", "-N", "--theta-max", "--points",
             "--method", "--target-s", "--chunk-size", "-o", "--plot", "--scheduler",
             "--option"]),
    "paper": (["paper", "--out", "{d}/paper", "--figures", "fig2", "--no-checks", "--quiet"],
              ["--out", "--figures", "--no-checks", "--dpi", "--no-svg", "--quiet"]),
}

RAW_WARNING = re.compile(r"\b\w*Warning\b|warnings\.warn")
NON_FINITE = re.compile(r"(?<![\w.])-?(nan|inf|infinity)(?![\w.])", re.IGNORECASE)


def log_run(argv, code, wall: float) -> None:
    """In the fuzz profile, one line per command line run (exit status, wall seconds, the
    command) in ``runs.log`` next to the counts (conftest.py), so that a long run can be
    followed and a stopped one still says what it ran."""
    if os.environ.get("GRANMIX_FUZZ_PROFILE") != "fuzz":
        return
    out = Path(os.environ.get("GRANMIX_FUZZ_OUT", "results/fuzz"))
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "runs.log", "a") as f:
        f.write(f"{code}\t{wall:.2f}\t{json.dumps(argv)}\n")


class Hang(BaseException):  # not an Exception: the error funnel must not catch it
    pass


def prepare(d: Path) -> dict:
    d.mkdir(parents=True, exist_ok=True)
    for p in sorted(d.rglob("*"), reverse=True):
        if p.is_file():
            p.unlink()
        elif p.is_dir():
            p.rmdir()
    (d / "existing.csv").write_text("precious\n")
    (d / "data.csv").write_text(csv_series_text())
    (d / "two.dump").write_text(dump_text(32, 0, unmixed=True)
                                + dump_text(32, 1).replace("TIMESTEP\n0", "TIMESTEP\n100"))
    (d / "ro").mkdir()
    return snapshot(d)


def snapshot(d: Path) -> dict:
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() else None)
            for p in d.rglob("*")}


def _timed_main(argv, d: Path, out, err):
    """``main(argv)`` run in ``d`` within the contract's time limits: its exit status, or
    :class:`Hang`."""
    fired = []

    def alarm(signum, frame):
        fired.append(signum)  # Python swallows an exception raised inside an at-fork hook
        raise Hang

    old = {sig: signal.signal(sig, alarm) for sig in (signal.SIGALRM, signal.SIGPROF)}
    signal.setitimer(signal.ITIMER_PROF, HANG_SECONDS)
    signal.setitimer(signal.ITIMER_REAL, WALL_SECONDS)
    cwd = os.getcwd()
    try:
        os.chdir(d)  # relative default outputs (distribution.nc) land in the run's folder
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # --help / --version
                code = exc.code
        if fired:  # the Hang was raised where Python ignores it (os.fork's hooks, __del__)
            raise Hang
        return code
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        for sig, handler in old.items():
            signal.signal(sig, handler)
        os.chdir(cwd)


def run_contract(argv, d: Path, tally: dict) -> None:
    before = prepare(d)
    argv = [a.replace("{d}", str(d)) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    start = time.perf_counter()
    try:
        code = _timed_main(argv, d, out, err)
    except Hang:
        tally["hang"] = tally.get("hang", 0) + 1
        log_run(argv, "hang", time.perf_counter() - start)
        raise AssertionError(f"hang over {HANG_SECONDS} s of CPU or {WALL_SECONDS} s: "
                             f"{argv}") from None
    tally["runs"] = tally.get("runs", 0) + 1
    wall = time.perf_counter() - start
    if wall > HANG_SECONDS:
        tally["over 60 s wall"] = tally.get("over 60 s wall", 0) + 1
    log_run(argv, code, wall)
    tally[f"exit {code}"] = tally.get(f"exit {code}", 0) + 1
    text = err.getvalue()
    lines = [line for line in text.splitlines() if line.strip()]
    assert code in (0, 2), f"exit {code} for {argv}:\n{text}"
    assert "Traceback" not in text, argv
    leaked = [line for line in lines if RAW_WARNING.search(line)
              and not line.startswith("granmix")]
    if leaked:
        tally["leaked warnings"] = tally.get("leaked warnings", 0) + 1
    assert not leaked, f"warning leaked for {argv}: {leaked}"
    after = snapshot(d)
    hidden = [k for k in after if Path(k).name.startswith(".")]
    assert not hidden, f"temporary file left by {argv}: {hidden}"
    if code != 0:
        errors = [line for line in lines if not line.startswith("granmix: warning")]
        assert len(errors) == 1, f"{len(errors)} error lines for {argv}:\n{text}"
        if after != before:
            tally["partial or clobbered"] = tally.get("partial or clobbered", 0) + 1
        assert after == before, f"failed run changed files: {argv}"
        assert out.getvalue() == "" or not any(f in argv for f in OUTPUT_FLAGS), argv
    else:
        targeted = {a for a in argv}
        for name, content in before.items():
            if str(d / name) not in targeted and name in after:
                assert after[name] == content, f"{name} clobbered by {argv}"
        if argv[0] == "solve":  # a number a user reads is finite, or missing with a warning
            new = [k for k in after if k not in before and after[k]]
            for text in (out.getvalue(), *(after[k].decode() for k in new
                                           if not k.endswith(".nc"))):
                assert not NON_FINITE.search(text), f"nan or inf printed by {argv}"
            for k in new:  # NetCDF (binary): a missing value is NaN there, never inf
                if k.endswith(".nc"):
                    _assert_no_inf(d / k, argv)


def _assert_no_inf(path: Path, argv) -> None:
    import numpy as np
    import xarray as xr

    with xr.open_dataset(path, engine="scipy") as ds:
        for name, var in ds.variables.items():
            if var.dtype.kind == "f":
                assert not np.isinf(var.values).any(), f"inf in {name} written by {argv}"


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_hang_inside_fork_hooks_is_still_a_hang(tmp_path, monkeypatch):
    """The last round's "Exception ignored in: logging._releaseLock": the contract's alarm
    fired while a map forked its workers, inside logging's at-fork hook (waiting for the
    logging lock), where Python prints the exception and goes on; the run then passed, and
    the lock it never took was released. Such a hang now fails the contract."""
    import logging
    import threading

    import test_cli_fuzz as this

    def hold_the_logging_lock():
        logging._acquireLock()  # as a thread inside logging does; released 1 s later
        time.sleep(1.0)
        logging._releaseLock()

    def forking_main(argv):
        threading.Thread(target=hold_the_logging_lock).start()
        time.sleep(0.1)
        pid = os.fork()  # the wall-clock alarm (0.4 s) fires in logging's before-fork hook
        if pid == 0:
            os._exit(0)
        os.waitpid(pid, 0)
        return 0

    monkeypatch.setattr(this, "main", forking_main)
    monkeypatch.setattr(this, "WALL_SECONDS", 0.4)
    tally = {}
    with pytest.raises(AssertionError, match="hang"):
        run_contract(["map"], tmp_path / "run", tally)
    assert tally["hang"] == 1


@pytest.fixture
def stub_paper(monkeypatch):
    """``paper`` runs for minutes: its options and paths are fuzzed, its work is stubbed."""
    import granmix.paper

    def reproduce(out, **kw):
        Path(out).mkdir(parents=True, exist_ok=True)
        return {"passed": {"claims": {}, "table1": True}, "timings_s": {"total": 0.0}}

    monkeypatch.setattr(granmix.paper, "reproduce", reproduce)


#: Failing examples found by the fuzzer, kept as regression tests (sub-command, argv).
REGRESSIONS = [
    ("solve", ["solve", "--theta", "0,1e50"]),
    ("solve", ["solve", "--theta-max", "100", "--points", "8", "--log", "-o", "{d}/ro"]),
    ("map", ["map", "--axis", "alpha=1,10", "--scheduler", "inproc://x"]),
    ("distribution", ["distribution", "--theta-max", "1e-300", "--points", "4", "--c00", "0.05",
                      "-o", "{d}/out.nc"]),
    ("particles", ["particles", "--seed", "-1", "{d}/two.dump", "-T", "2", "--no-progress",
                   "-o", "{d}/series.csv"]),
    ("particles", ["particles", "{d}/two.dump", "-T", "2", "-T", "99999999999999999999",
                   "--no-progress", "-o", "{d}/series.csv"]),
    ("distribution", ["distribution", "--theta-max", "10", "--points", "961430", "--c00",
                      "0.05", "-o", "{d}/out.nc"]),
    ("distribution", ["distribution", "--lam", "10", "--points", "4", "--c00", "0.05",
                      "-o", "{d}/out.nc"]),
    # over 60 s of CPU building 10^7 pivots per doubling (fifth round)
    ("distribution", ["distribution", "--sections-per-doubling", "16337601", "--theta-max",
                      "10", "--points", "4", "--c00", "0.05", "-o", "{d}/out.nc"]),
    # the contract's own check read a NetCDF output as text (UnicodeDecodeError)
    ("solve", ["solve", "--theta-max", "100", "--points", "8", "--log", "-o", "{d}/out.csv",
               "-o", "{d}/out.nc"]),
]


@pytest.mark.parametrize(("name", "argv"), REGRESSIONS)
def test_regressions(name, argv, tmp_path, counts, stub_paper):
    run_contract(argv, tmp_path / "run", counts.setdefault(name, {}))


def _make(name):
    base, flags = BASES[name]

    @given(argv=mutate_argv(base, flags))
    def test(argv, tmp_path_factory, counts, stub_paper):
        run_contract(argv, _workdir(tmp_path_factory, name), counts.setdefault(name, {}))

    test.__name__ = f"test_cli_contract_{name}"
    return test


_DIRS: dict[str, Path] = {}


def _workdir(factory, name) -> Path:
    if name not in _DIRS:
        _DIRS[name] = factory.mktemp(f"fuzz-{name}") / "run"
    return _DIRS[name]


test_cli_contract_solve = _make("solve")
test_cli_contract_distribution = _make("distribution")
test_cli_contract_fit = _make("fit")
test_cli_contract_particles = _make("particles")
test_cli_contract_map = _make("map")
test_cli_contract_paper = _make("paper")
