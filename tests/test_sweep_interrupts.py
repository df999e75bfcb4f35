"""SIGINT and SIGTERM end `granmix map` on local processes or a Dask local cluster within 5 s,
with every process it started gone (checked by PID); a Zarr store that holds a finished chunk
is kept, marked incomplete (the resumable state), and one with no finished chunk is removed.

System tests (make test-system): each starts worker processes, about 5 s on a quiet machine."""

import signal
import time
import warnings

import pytest

pytest.importorskip("psutil")
from interrupt_helpers import check_clean_exit, interrupt, start, wait_for_workers  # noqa: E402

#: About 60 s of work on 2 workers, in small chunks: the signal always comes mid-run.
AXES = ["--axis", "alpha=1:1000:200:log", "--axis", "beta=0.01:1:40:log", "--nu", "1",
        "--lam", "1", "--workers", "2"]


def start_map(argv, cwd):
    return start(["map", *argv], cwd, NUMBA_NUM_THREADS="1")


def done_chunks(store) -> int:
    import zarr

    try:
        return int(zarr.open_group(str(store), mode="r")["chunk_done"][:].sum())
    except Exception:  # noqa: BLE001 - not created yet
        return 0


def run_and_interrupt(tmp_path, scheduler, sig, chunks_first=2, chunk_size=8):
    store = tmp_path / "map.zarr"
    proc = start_map([*AXES, "--scheduler", scheduler, "--chunk-size", str(chunk_size), "-o",
                  str(store)], tmp_path)
    deadline = time.monotonic() + 90
    while done_chunks(store) < chunks_first and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    pids, took, err = interrupt(proc, sig, "granmix map")
    check_clean_exit(proc, sig, pids, took, err)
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
    proc = start_map([*AXES, "--scheduler", "processes", "--chunk-size", "4000", "-o",
                  str(store)], tmp_path)
    wait_for_workers(proc, 2, settle=1.5)
    pids, took, err = interrupt(proc, signal.SIGINT, "granmix map")
    check_clean_exit(proc, signal.SIGINT, pids, took, err)
    assert list(tmp_path.iterdir()) == [], "an empty store or another file was left"
    assert "removed" in err


@pytest.mark.system
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_dask_local_cluster_interrupt(tmp_path, sig):
    store, err = run_and_interrupt(tmp_path, "dask", sig)
    assert_kept_incomplete(store, err)
