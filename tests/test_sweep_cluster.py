"""A real Dask cluster on loopback: a worker killed by its PID mid-map, the map completes."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import granmix
from granmix.sweep import CODES, MEASURES, open_map, parameter_map

pytest.importorskip("distributed")
SRC = str(Path(granmix.__file__).resolve().parents[1])
DASK = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
BETA, ALPHA = np.geomspace(0.01, 1, 80), np.geomspace(1, 100, 25)


def spawn(*args, log=None):
    """A process with granmix on its path; its stderr goes to ``log`` (or a pipe)."""
    env = {**os.environ, "PYTHONPATH": SRC, "NUMBA_NUM_THREADS": "1"}
    err = subprocess.PIPE if log is None else log
    return subprocess.Popen(list(args), env=env, stdout=subprocess.DEVNULL, stderr=err,
                            text=True)


def done_chunks(store: Path) -> int:
    import zarr

    try:
        return int(zarr.open_group(str(store), mode="r")["chunk_done"][:].sum())
    except Exception:  # noqa: BLE001 - not created yet
        return 0


@pytest.fixture
def cluster(tmp_path):
    if DASK is None:
        pytest.skip("the dask command is not installed")
    info = tmp_path / "scheduler.json"
    log = open(tmp_path / "cluster.log", "w")  # noqa: SIM115 - closed in finally
    procs = [spawn(DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                   "--scheduler-file", str(info), log=log)]
    try:
        deadline = time.monotonic() + 30
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for k in range(2):
            procs.append(spawn(DASK, "worker", address, "--nthreads", "1", "--no-nanny",
                               "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{k}",
                               "--death-timeout", "30", log=log))
        from distributed import Client

        with Client(address, timeout="20s") as client:
            client.wait_for_workers(2, timeout=30)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()


def test_map_survives_a_killed_worker(cluster, tmp_path):
    address, workers = cluster
    store = tmp_path / "map.zarr"
    started = time.monotonic()
    proc = spawn(sys.executable, "-m", "granmix", "map", "--axis", "beta=0.01:1:80:log",
                 "--axis", "alpha=1:100:25:log", "--nu", "1", "--scheduler", address,
                 "--chunk-size", "25", "-o", str(store))
    deadline = time.monotonic() + 60
    while done_chunks(store) < 4 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "the map finished before a worker could be killed"
    workers[0].kill()  # SIGKILL by PID: the worker dies with its chunk
    workers[0].wait(timeout=10)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "2 worker(s)" in err
    ds = open_map(store)
    assert done_chunks(store) == 80
    ref = parameter_map(granmix.MixingModel(nu=1), {"beta": BETA, "alpha": ALPHA},
                        progress=False)
    for name in (*MEASURES, *CODES):
        np.testing.assert_array_equal(ds[name].values, ref[name].values, err_msg=name)
    print(f"cluster map with a killed worker: {time.monotonic() - started:.1f} s")
