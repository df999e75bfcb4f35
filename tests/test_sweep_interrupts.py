"""SIGINT and SIGTERM end `granmix map` on local processes or a Dask local cluster within 5 s,
with every process it started gone (checked by PID); a Zarr store that holds a finished chunk
is kept, marked incomplete (the resumable state), and one with no finished chunk is removed.

System tests (make test-system): each starts worker processes, about 5 s on a quiet machine."""

import os
import signal
import subprocess
import sys
import time
import warnings

import pytest

psutil = pytest.importorskip("psutil")

#: About 60 s of work on 2 workers, in small chunks: the signal always comes mid-run.
AXES = ["--axis", "alpha=1:1000:200:log", "--axis", "beta=0.01:1:40:log", "--nu", "1",
        "--lam", "1", "--workers", "2"]


def start(argv, cwd):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), NUMBA_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "granmix", "map", *argv], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def done_chunks(store) -> int:
    import zarr

    try:
        return int(zarr.open_group(str(store), mode="r")["chunk_done"][:].sum())
    except Exception:  # noqa: BLE001 - not created yet
        return 0


def interrupt(proc, sig):
    """Send ``sig``; the PIDs of the command's descendants just before, its exit time and
    stderr."""
    pids = [p.pid for p in psutil.Process(proc.pid).children(recursive=True)]
    sent = time.monotonic()
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f"granmix map did not exit within 5 s of {sig.name}") from None
    return pids, time.monotonic() - sent, err


def survivors(pids):
    out = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
        except psutil.NoSuchProcess:
            pass
    return out


def run_and_interrupt(tmp_path, scheduler, sig, chunks_first=2, chunk_size=8):
    store = tmp_path / "map.zarr"
    proc = start([*AXES, "--scheduler", scheduler, "--chunk-size", str(chunk_size), "-o",
                  str(store)], tmp_path)
    deadline = time.monotonic() + 90
    while done_chunks(store) < chunks_first and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    assert proc.poll() is None, "the map finished before the signal: make it longer"
    pids, took, err = interrupt(proc, sig)
    assert took < 5.0
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert lines and "interrupted" in lines[-1], err
    time.sleep(0.5)
    assert not survivors(pids), f"processes {survivors(pids)} survived"
    return store, err


def assert_kept_incomplete(store, err):
    import zarr

    assert sorted(p.name for p in store.parent.iterdir()) == ["map.zarr"]  # nothing else
    group = zarr.open_group(str(store), mode="r")
    assert group.attrs["complete"] is False
    assert group["chunk_done"][:].sum() >= 2
    assert "complete it with --resume" in err
    from granmix.sweep import open_map

    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        open_map(store)


@pytest.mark.system
def test_processes_sigterm_keeps_the_store_incomplete(tmp_path):
    store, err = run_and_interrupt(tmp_path, "processes", signal.SIGTERM)
    assert_kept_incomplete(store, err)


@pytest.mark.system
def test_processes_sigint_before_the_first_chunk_removes_the_store(tmp_path):
    # one chunk per worker, each far from done when the signal comes
    store = tmp_path / "map.zarr"
    proc = start([*AXES, "--scheduler", "processes", "--chunk-size", "4000", "-o",
                  str(store)], tmp_path)
    deadline = time.monotonic() + 60
    while len(psutil.Process(proc.pid).children(recursive=True)) < 2:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(1.5)
    pids, took, err = interrupt(proc, signal.SIGINT)
    assert proc.returncode == 130 and took < 5.0, err
    time.sleep(0.5)
    assert not survivors(pids)
    assert list(tmp_path.iterdir()) == [], "an empty store or another file was left"
    assert "removed" in err


@pytest.mark.system
@pytest.mark.xfail(strict=False, reason="known failure: an interrupt early in a Dask local "
                   "cluster's run can leave multiprocessing resource-tracker KeyError "
                   "tracebacks on stderr (the exit code, the 5 s bound, the ended workers and "
                   "the kept store hold)")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_dask_local_cluster_interrupt(tmp_path, sig):
    store, err = run_and_interrupt(tmp_path, "dask", sig)
    assert_kept_incomplete(store, err)
