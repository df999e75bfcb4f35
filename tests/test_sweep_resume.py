"""Resumable Zarr output: a map killed by SIGTERM, then resumed, equals the uninterrupted map."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import granmix
from granmix.errors import ParameterError
from granmix.sweep import CODES, MEASURES, open_map, parameter_map

SRC = str(Path(granmix.__file__).resolve().parents[1])
AXES = ["--axis", "beta=0.01:1:40:log", "--axis", "alpha=1:100:25:log"]
ARGS = ["map", *AXES, "--nu", "1", "--scheduler", "serial", "--chunk-size", "50"]


def cli(*args, **kw):
    env = {**os.environ, "PYTHONPATH": SRC, "NUMBA_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "granmix", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def done_chunks(store: Path) -> int:
    import zarr

    try:
        return int(zarr.open_group(str(store), mode="r")["chunk_done"][:].sum())
    except Exception:  # noqa: BLE001 - not created yet
        return 0


def assert_same_map(a, b):
    for name in (*MEASURES, *CODES):
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


@pytest.mark.slow
def test_sigterm_then_resume_equals_uninterrupted(tmp_path):
    store = tmp_path / "map.zarr"
    proc = cli(*ARGS, "-o", str(store))
    deadline = time.monotonic() + 60
    while done_chunks(store) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the map finished before it could be interrupted"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err  # 128 + SIGTERM
    assert "complete it with --resume" in err
    before = done_chunks(store)
    assert 3 <= before < 20  # 40 x 25 points in chunks of 2 x 25
    with pytest.warns(UserWarning, match="incomplete"):
        open_map(store)
    resumed = cli(*ARGS, "-o", str(store), "--resume")
    _, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err
    assert f"skipping {before} of 20 finished chunks" in err
    assert f"computing {20 - before}" in err
    ds = open_map(store)
    assert ds.attrs["complete"]
    beta, alpha = np.geomspace(0.01, 1, 40), np.geomspace(1, 100, 25)
    ref = parameter_map(granmix.MixingModel(nu=1), {"beta": beta, "alpha": alpha},
                        chunk_size=50, progress=False)
    assert_same_map(ds, ref)


def test_store_rules(tmp_path):
    base = granmix.MixingModel(nu=1)
    store = tmp_path / "m.zarr"
    ds = parameter_map(base, {"beta": [0.05, 0.1]}, output=store, chunk_size=1, progress=False)
    assert_same_map(open_map(store), ds)
    with pytest.raises(ParameterError, match="exists"):
        parameter_map(base, {"beta": [0.05, 0.1]}, output=store, progress=False)
    with pytest.raises(ParameterError, match="other settings"):
        parameter_map(base, {"beta": [0.05, 0.2]}, output=store, resume=True, chunk_size=1,
                      progress=False)
    messages = []
    again = parameter_map(base, {"beta": [0.05, 0.1]}, output=store, resume=True,
                          chunk_size=1, progress=False, report=messages.append)
    assert "skipping 2 of 2" in messages[0]
    assert_same_map(again, ds)
    with pytest.raises(ParameterError, match="resume"):
        parameter_map(base, {"beta": [0.1]}, resume=True, progress=False)


def test_interrupted_before_the_first_chunk_leaves_nothing(tmp_path, monkeypatch):
    import granmix.sweep as sweep

    calls = []

    def interrupted(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt("signal 15")
        return real(*args, **kw)

    real = sweep._evaluate_block
    monkeypatch.setattr(sweep, "_evaluate_block", lambda *a, **k: (_ for _ in ()).throw(
        KeyboardInterrupt("signal 15")))
    store = tmp_path / "first.zarr"
    with pytest.raises(KeyboardInterrupt):
        parameter_map(granmix.MixingModel(nu=1), {"beta": [0.05, 0.1]}, output=store,
                      chunk_size=1, progress=False)
    assert not store.exists()
    # interrupted after one finished chunk: kept, incomplete, and resumable
    monkeypatch.setattr(sweep, "_evaluate_block", interrupted)
    store = tmp_path / "second.zarr"
    with pytest.raises(KeyboardInterrupt):
        parameter_map(granmix.MixingModel(nu=1), {"beta": [0.05, 0.1]}, output=store,
                      chunk_size=1, progress=False)
    assert done_chunks(store) == 1
    monkeypatch.setattr(sweep, "_evaluate_block", real)
    ds = parameter_map(granmix.MixingModel(nu=1), {"beta": [0.05, 0.1]}, output=store,
                       chunk_size=1, progress=False, resume=True)
    assert_same_map(ds, parameter_map(granmix.MixingModel(nu=1), {"beta": [0.05, 0.1]},
                                      progress=False))


def test_an_error_before_the_first_chunk_leaves_no_store(tmp_path):
    store = tmp_path / "bad.zarr"
    with pytest.raises(ParameterError, match="method"):
        parameter_map(granmix.MixingModel(), {"beta": [0.1]}, method="nope", output=store,
                      progress=False)
    assert not store.exists()
