"""SIGINT and SIGTERM end a long command within 5 s: exit 130/143 with one line, every process
it started gone (checked by PID), and no output (nor temporary file) left behind."""

import os
import signal

import pytest

pytest.importorskip("psutil")  # installed with the dask extra
from interrupt_helpers import check_clean_exit, interrupt, start, wait_for_workers  # noqa: E402

#: The example data shipped with granmix (a particles series and drum dumps).
EXAMPLES = os.path.join(os.path.dirname(__import__("granmix").__file__), "example_data")

LONG_COMMANDS = {
    "kmc": ["solve", "--method", "kmc", "--workers", "2", "--runs", "400", "--particles", "1e6",
            "--nu", "1", "--theta-max", "1e4", "--points", "40", "--seed", "1", "-o", "out.csv"],
    "map-processes": ["map", "--axis", "alpha=1:1000:300:log", "--axis", "beta=0.01:1:40:log",
                      "--nu", "1", "--lam", "1", "--scheduler", "processes", "--workers", "2",
                      "--chunk-size", "4", "-o", "out.nc"],
    "map-dask": ["map", "--axis", "alpha=1:1000:300:log", "--axis", "beta=0.01:1:40:log",
                 "--nu", "1", "--lam", "1", "--scheduler", "dask", "--workers", "2",
                 "--chunk-size", "4", "-o", "out.nc"],
    "map-serial": ["map", "--axis", "alpha=1:1000:3000:log", "--axis", "beta=0.01:1:400:log",
                   "--nu", "1", "--lam", "1", "--scheduler", "serial", "-o", "out.nc"],
    "distribution": ["distribution", "--nu", "1", "--lam", "1", "--c00", "1e-6",
                     "--theta-max", "1e6", "--log", "--points", "80", "--accuracy", "1e-5",
                     "-o", "out.nc"],
    # long commands without workers: the signal still ends them at once and leaves nothing
    "fit": ["fit", os.path.join(EXAMPLES, "drum_series.csv"), "--quantity", "S,scale",
            "--json", "fit.json", "--quiet"],
    "particles": ["particles", os.path.join(EXAMPLES, "drum"), "-T", "2", "-R", "1000",
                  "--no-progress", "-o", "series.csv"],
    "paper": ["paper", "--out", "paper", "--quiet"],
}
WORKERS = {"kmc": 2, "map-processes": 2, "map-dask": 2, "map-serial": 0, "distribution": 0,
           "fit": 0, "particles": 0, "paper": 0}


#: Cases in the default suite (about 8 s each); the others run with GRANMIX_SLOW=1.
DEFAULT = {("kmc", signal.SIGTERM), ("map-processes", signal.SIGINT)}
CASES = [pytest.param(name, sig, id=f"{name}-{sig.name}",
                      marks=() if (name, sig) in DEFAULT else (pytest.mark.slow,))
         for name in LONG_COMMANDS for sig in (signal.SIGINT, signal.SIGTERM)]


@pytest.mark.parametrize(("name", "sig"), CASES)
def test_interrupt_ends_workers_and_leaves_no_output(name, sig, tmp_path):
    proc = start(LONG_COMMANDS[name], tmp_path)
    wait_for_workers(proc, WORKERS[name], settle=2.0 if WORKERS[name] else 5.0)
    pids, took, err = interrupt(proc, sig, name)
    check_clean_exit(proc, sig, pids, took, err)
    assert sorted(os.listdir(tmp_path)) == [], "output or temporary file left behind"
