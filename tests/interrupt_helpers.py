"""The interrupt test's steps, shared by tests/test_cli_interrupts.py and
tests/test_sweep_interrupts.py: start a granmix command in a fresh process, send it SIGINT or
SIGTERM, and check that it exits within 5 s with 128 + the signal and one final line, and that
no process it started survives (checked by PID)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import psutil

#: Seconds the command has to exit after the signal.
EXIT_WITHIN = 5.0


def start(argv, cwd, **env) -> subprocess.Popen:
    """``granmix ARGV...`` in ``cwd``, run by this interpreter with this test run's path."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), **env)
    return subprocess.Popen([sys.executable, "-m", "granmix", *argv], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def started(proc) -> list[int]:
    """PIDs of every process the command has started (its descendants) just now."""
    try:
        return [p.pid for p in psutil.Process(proc.pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def wait_for_workers(proc, n, timeout=60.0, settle=2.0) -> list[int]:
    """Wait until the command runs ``n`` processes of its own, then ``settle`` seconds more
    (the work is under way); returns their PIDs."""
    deadline = time.monotonic() + timeout
    while len(started(proc)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the command did not start its workers"
        time.sleep(0.05)
    time.sleep(settle)
    return started(proc)


def interrupt(proc, sig, name="the command"):
    """Send ``sig`` to a running command: the PIDs it had started just before, the seconds it
    took to exit, and its stderr. Fails if it does not exit within :data:`EXIT_WITHIN`."""
    assert proc.poll() is None, "the command finished before the signal: make it longer"
    pids = started(proc)
    sent = time.monotonic()
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=EXIT_WITHIN)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError(f"{name} did not exit within {EXIT_WITHIN:g} s of {sig.name}") \
            from None
    return pids, time.monotonic() - sent, err


def survivors(pids, wait=1.0) -> list[str]:
    """Those of ``pids`` still running after up to ``wait`` seconds (a zombie has ended)."""
    deadline = time.monotonic() + wait
    while True:
        alive = []
        for pid in pids:
            try:
                p = psutil.Process(pid)
                if p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(f"{pid}: {p.status()} {' '.join(p.cmdline())}")
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.05)


def check_clean_exit(proc, sig, pids, took, err) -> None:
    """Exit 128 + ``sig`` within the bound, granmix's own lines only (the last one says it was
    interrupted), no traceback, and none of ``pids`` left running."""
    assert took < EXIT_WITHIN, f"exit took {took:.1f} s"
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()  # progress notes of the command, then one final line
    assert lines and "interrupted" in lines[-1], err
    assert all(line.startswith("granmix") for line in lines), err
    left = survivors(pids)
    assert not left, f"processes {left} survived"
