r"""Maps of mixing behaviour over parameter space, serial, on local cores or on a Dask cluster.

:func:`parameter_map` solves the model at every point of a grid of parameters (any fields
of :class:`~granmix.model.MixingModel`: α, β, N, ν, λ, q, C0_0, ...) with
:func:`granmix.solve_batch` and keeps, per point, the measures of the solution itself
(:data:`MEASURES`; see :mod:`granmix.solvers.batch`): the mixing time and the validity
horizon by root finding, the maximum of :math:`C^{(0)}` and its θ by maximisation, the end
values, and the tail law of :math:`C^{(1)}` (``tail_exponent`` of a power law,
``tail_rate`` of an exponential, each NaN where the other holds). ``mixing_status`` says,
for every cell, whether the target was reached, reached past the validity horizon, not
reached by θ_max, never reachable, or cut short by the solver.

The θ grid of each solve starts, unless ``theta_min`` is given, where the fastest process
first acts (:func:`granmix.solvers.batch.default_theta_min` over the corners of the grid);
the measures do not depend on the grid.

The grid is cut into rectangular chunks. ``scheduler`` chooses where they run: ``"serial"``,
``"processes"`` (local cores), ``"dask"`` (a local Dask cluster) or the address of a running
Dask scheduler (``"tcp://host:8786"``); the numbers do not depend on the scheduler. On Dask a
chunk whose worker dies is run again (``retries``).

With ``output="map.zarr"`` every finished chunk is written at once into its region of a Zarr
store, and marked in its ``chunk_done`` array; ``resume=True`` completes an interrupted map
without recomputing a finished chunk. A store interrupted by a signal is kept, with
``attrs["complete"] = False``; one interrupted before its first chunk is removed.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import math
import os
import shutil
import signal
import threading
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as local_as_completed
from dataclasses import fields
from pathlib import Path

import numpy as np

from . import io
from .errors import ParameterError
from .model import MixingModel
from .result import cf_attributes
from .solvers.base import theta_grid, validate_options
from .solvers.batch import MEASURES as SOLUTION_MEASURES
from .solvers.batch import METHOD_CODES, MIXING_STATUS, STATUS, default_theta_min

#: Quantities stored at every grid point, in output order.
MEASURES = SOLUTION_MEASURES
#: Integer codes stored with each point (their meanings are in the variables' attrs).
CODES = {"mixing_status": MIXING_STATUS, "status": STATUS, "method": METHOD_CODES}

log = logging.getLogger(__name__)

_SWEEPABLE = {f.name for f in fields(MixingModel) if f.init} - {
    "kernel", "detachment", "attachment", "aggregation", "breakage"}


def parse_axis(text: str) -> tuple[str, np.ndarray]:
    """Parse ``NAME=v1,v2,...`` or ``NAME=start:stop:count[:log]`` into (name, values)."""
    if "=" not in text:
        raise ParameterError(f"axis {text!r} must look like beta=0.01:1:9:log or N=2,4,8")
    name, spec = (s.strip() for s in text.split("=", 1))
    name = {"N": "daughters", "lambda": "lam"}.get(name, name)
    if name not in _SWEEPABLE:
        raise ParameterError(f"cannot sweep {name!r}: choose from {', '.join(sorted(_SWEEPABLE))}")
    try:
        if ":" in spec:
            parts = spec.split(":")
            if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] != "log"):
                raise ValueError
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1:
                raise ValueError
            if len(parts) == 4:
                if not (start > 0 and stop > 0):
                    raise ParameterError(f"axis {name}: a log range needs positive ends")
                values = np.geomspace(start, stop, count)
            else:
                values = np.linspace(start, stop, count)
        else:
            values = np.array([float(v) for v in spec.split(",") if v.strip()])
    except ValueError:
        raise ParameterError(f"axis {name}: {spec!r} is not v1,v2,... or start:stop:count[:log]") \
            from None
    if values.size == 0:
        raise ParameterError(f"axis {name} has no values")
    return name, values


def measure(model: MixingModel, theta, method: str = "auto", target_S: float = 0.99,
            rtol: float = 1e-8, **options) -> dict:
    """The :data:`MEASURES` (and the codes of :data:`CODES`) of one model, computed as a map
    computes them (:func:`granmix.solve_batch`)."""
    from .solvers.batch import solve_batch

    ds = solve_batch([model], theta, method=method, rtol=rtol, target_S=target_S,
                     second_moment=False, **options)
    return {**{m: float(ds[m][0]) for m in MEASURES}, **{c: int(ds[c][0]) for c in CODES}}


def _changes(names, point) -> dict:
    ch = dict(zip(names, point, strict=True))
    if "daughters" in ch:
        ch["daughters"] = int(round(ch["daughters"]))
    return ch


def _evaluate_block(base_kw: dict, names: Sequence[str], block_values: Sequence[Sequence[float]],
                    theta, method, target_S, rtol, options, threads=None) -> dict:
    """Solve one rectangular block of the grid; returns measure -> array of its shape."""
    from .solvers.batch import solve_batch

    if threads is not None:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    model0 = MixingModel(**base_kw)
    shape = tuple(len(v) for v in block_values)
    models = [model0.with_(**_changes(names, p)) for p in itertools.product(*block_values)]
    ds = solve_batch(models, theta, method=method, rtol=rtol, target_S=target_S,
                     second_moment=False, **options)
    out = {m: ds[m].values.reshape(shape) for m in MEASURES}
    out.update({c: ds[c].values.reshape(shape) for c in CODES})
    return out


def block_shape(shape: Sequence[int], chunk_size: int) -> tuple[int, ...]:
    """Rectangular chunk of about ``chunk_size`` points: whole trailing axes first."""
    block = [1] * len(shape)
    size = 1
    for d in range(len(shape) - 1, -1, -1):
        if size * shape[d] <= chunk_size:
            block[d] = shape[d]
            size *= shape[d]
        else:
            block[d] = max(1, chunk_size // size)
            break
    return tuple(block)


def _blocks(shape, block):
    ranges = [range(0, n, b) for n, b in zip(shape, block, strict=True)]
    for starts in itertools.product(*ranges):
        yield tuple(slice(s, min(s + b, n)) for s, b, n in zip(starts, block, shape, strict=True))


def _corners(base: MixingModel, names, values) -> list[MixingModel]:
    """Models at the corners of the grid: the initial rates are monotone in each parameter."""
    ends = [sorted({float(v.min()), float(v.max())}) for v in values]
    return [base.with_(**_changes(names, p)) for p in itertools.product(*ends)]


class _Store:
    """A Zarr store of one map: measure arrays in chunk regions, ``chunk_done`` marks."""

    def __init__(self, path, names, values, block, n_chunks, settings, resume):
        import zarr

        self.path = Path(path)
        self.created = False
        if self.path.exists():
            if not resume:
                raise ParameterError(f"{self.path} exists: pass --resume to complete it, or "
                                     "remove it first")
            try:
                self.group = zarr.open_group(str(self.path), mode="r+")
                stored = json.loads(self.group.attrs["granmix_map"])
            except Exception:  # noqa: BLE001 - any unreadable store gets one clear line
                raise ParameterError(f"{self.path} is not a granmix map store") from None
            if stored != settings:
                diff = sorted(k for k in set(stored) | set(settings)
                              if stored.get(k) != settings.get(k))
                raise ParameterError(f"{self.path} was made with other settings "
                                     f"({', '.join(diff)}): cannot resume it with these")
            self.done = self.group["chunk_done"][:].astype(bool)
            return
        shape = tuple(len(v) for v in values)
        self.group = zarr.open_group(str(self.path), mode="w")
        self.created = True
        for name, v in zip(names, values, strict=True):
            self.group.create_array(name, data=np.asarray(v, dtype=float),
                                    dimension_names=[name])
        for m in MEASURES:
            self.group.create_array(m, shape=shape, chunks=block, dtype="f8",
                                    fill_value=np.nan, dimension_names=list(names))
        for c, meanings in CODES.items():
            arr = self.group.create_array(c, shape=shape, chunks=block, dtype="i1",
                                          fill_value=-1, dimension_names=list(names))
            arr.attrs.update(flag_values=list(range(len(meanings))),
                             flag_meanings="; ".join(meanings), missing_value=-1)
        self.group.create_array("chunk_done", shape=(n_chunks,), chunks=(n_chunks,),
                                dtype="u1", fill_value=0, dimension_names=["chunk"])
        self.group.attrs.update(granmix_map=json.dumps(settings), complete=False)
        self.done = np.zeros(n_chunks, dtype=bool)

    def write(self, index: int, region, block: dict):
        for name, arr in block.items():
            self.group[name][region] = arr
        self.done[index] = True
        self.group["chunk_done"][:] = self.done.astype("u1")  # after the data: crash-safe

    def finish(self):
        self.group.attrs["complete"] = True

    def discard_if_empty(self):
        if self.created and not self.done.any():
            shutil.rmtree(self.path, ignore_errors=True)
            return True
        return False


def open_map(path):
    """The map in a Zarr store as an :class:`xarray.Dataset` (warns if it is incomplete)."""
    import xarray as xr

    ds = xr.open_zarr(str(path), consolidated=False).drop_vars("chunk_done", errors="ignore")
    ds = ds.load()
    if not ds.attrs.get("complete", False):
        import warnings

        warnings.warn(f"{path} is an incomplete map: finish it with --resume", stacklevel=2)
    else:  # every cell is written: the codes are integers again
        for c in CODES:
            attrs = ds[c].attrs
            ds[c] = ds[c].astype(np.int8)
            ds[c].attrs.update(attrs)
    return cf_attributes(ds)


class _Terminate:
    """SIGINT and SIGTERM during a map (main thread only): the store is settled first (kept,
    marked incomplete, once it holds a finished chunk; removed before that), then the signal
    goes on to the handler that was installed before (the CLI's, which ends every worker
    process at once and exits 130/143), or becomes a KeyboardInterrupt. Held back while a
    chunk is being written, so that a store never holds half a chunk marked done."""

    def __init__(self, store=None, n_chunks=0, say=log.info):
        self.store, self.n_chunks, self.say = store, n_chunks, say
        self.holding = False
        self.pending = None
        self.settled = False
        self.previous = {}

    def settle(self):
        """Keep or remove the store, once."""
        if not self.settled:
            self.settled = True
            _interrupted(self.store, self.n_chunks, self.say)

    def _forward(self, signum, frame):
        self.settle()
        previous = self.previous.get(signum)
        if callable(previous) and previous is not signal.default_int_handler:
            previous(signum, frame)  # the CLI's handler: ends the workers and exits
        raise KeyboardInterrupt(f"signal {signum}")

    def __enter__(self):
        owner = os.getpid()
        if threading.current_thread() is threading.main_thread():
            def handler(signum, frame):
                if os.getpid() != owner:  # a forked pool worker: the parent settles the store
                    os._exit(128 + signum)
                if self.holding:
                    self.pending = signum
                    return
                self._forward(signum, frame)

            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, handler)
        return self

    @contextlib.contextmanager
    def hold(self):
        self.holding = True
        try:
            yield
        finally:
            self.holding = False
        if self.pending is not None:
            self._forward(self.pending, None)

    def __exit__(self, *exc):
        for sig, previous in self.previous.items():
            signal.signal(sig, previous)
        return False


def parameter_map(base: MixingModel, axes: dict[str, Sequence[float]], *,
                  theta_max: float = 1e4, theta_min: float | None = None, points: int = 200,
                  method: str = "auto", target_S: float = 0.99, rtol: float = 1e-8,
                  scheduler: str = "serial", workers: int | None = None,
                  chunk_size: int | None = None, progress: bool | None = None,
                  output: str | os.PathLike | None = None, resume: bool = False,
                  retries: int = 3, options: dict | None = None,
                  report: Callable[[str], None] | None = None):
    """Evaluate :data:`MEASURES` on the Cartesian grid of ``axes`` around ``base``.

    Parameters
    ----------
    base : MixingModel
        Parameters not swept.
    axes : dict
        Parameter name -> values (names of :class:`MixingModel` fields, e.g. ``beta``,
        ``alpha``, ``daughters``, ``nu``, ``lam``, ``q``, ``c00``).
    theta_max, theta_min, points : float, float or None, int
        Each solve runs to θ_max on a log grid of ``points`` from θ_min (default: where the
        fastest process first acts, :func:`~granmix.solvers.batch.default_theta_min`).
    method : str
        ``auto`` (compiled moment ODEs for ν = 1, closed forms for ν = 0, QMOM otherwise) or
        a solver name; ``options`` are passed to the ordinary solvers.
    target_S : float
        Mixing effectiveness defining ``mixing_time``.
    rtol : float
        Relative tolerance of the batch integrator (default 1e-8).
    scheduler : str
        ``serial``, ``processes``, ``dask`` (local cluster) or a Dask scheduler address.
    workers : int, optional
        Local worker processes (default: all cores).
    chunk_size : int, optional
        Points per task (default: about four tasks per worker, at most 4096 points).
    progress : bool or "lines", optional
        True: a progress bar; ``"lines"``: a line through ``report`` every
        :data:`PROGRESS_EVERY` seconds (chunks and points done, time so far and left);
        False: nothing. Default: a bar on a terminal, lines otherwise (a log, a pipe).
    output : path, optional
        A Zarr store (``.zarr``) written chunk by chunk; the Dataset is also returned.
    resume : bool
        Complete the store at ``output``, skipping its finished chunks.
    retries : int
        Times Dask runs a chunk again after its worker died.
    report : callable, optional
        Receives one-line messages (chunks skipped on resume, interruption); default: log.

    Returns
    -------
    xarray.Dataset
        One variable per measure and code, dims = the swept parameters, attrs = the settings.
    """
    say = report or log.info
    names, values = _checked_axes(base, axes, target_S, chunk_size, retries, rtol, resume,
                                  output)
    if theta_min is None:
        theta_min = min(default_theta_min(_corners(base, names, values)), 1e-3 * theta_max)
    theta = theta_grid(theta_max, points, log=True, theta_min=theta_min)
    shape = tuple(v.size for v in values)
    n_workers = 1 if scheduler == "serial" else (workers or os.cpu_count() or 1)
    if chunk_size is None:
        chunk_size = max(1, min(4096, math.ceil(int(np.prod(shape)) / (4 * n_workers))))
    block = block_shape(shape, chunk_size)
    regions = list(_blocks(shape, block))
    base_kw = base.to_dict()
    options = validate_options(method, options)  # before any work is distributed
    settings = {"axes": {n: v.tolist() for n, v in zip(names, values, strict=True)},
                "base": {k: (str(v) if isinstance(v, bool) else v) for k, v in base_kw.items()},
                "theta_max": float(theta_max), "theta_min": float(theta_min),
                "points": int(points), "method": method, "target_S": float(target_S),
                "rtol": float(rtol), "options": {k: repr(v) for k, v in options.items()},
                "block": list(block)}
    arrays = {m: np.full(shape, np.nan) for m in MEASURES}
    arrays.update({c: np.full(shape, -1, dtype=np.int8) for c in CODES})
    store = None
    if output is not None:
        store = _Store(output, names, values, block, len(regions), settings, resume)
    todo = _resume_todo(store, regions, arrays, say)
    bar = _Progress(sum(_size(regions[i]) for i in todo), len(todo), progress, say)
    terminate = _Terminate(store, len(regions), say)

    def store_chunk(index, result):
        region = regions[index]
        for name, arr in result.items():
            arrays[name][region] = arr
        if store is not None:
            with terminate.hold():
                store.write(index, region, result)
        bar.update(_size(region))

    def task(index):
        block_values = [v[s].tolist() for v, s in zip(values, regions[index], strict=True)]
        return (base_kw, names, block_values, theta, method, target_S, rtol, options)

    try:
        with terminate:
            _run_chunks(scheduler, n_workers, workers, todo, task, store_chunk, retries, say)
    except KeyboardInterrupt:
        terminate.settle()
        raise
    except Exception:
        if store is not None:
            store.discard_if_empty()  # no half-made output for an error before any chunk
        raise
    finally:
        bar.close()
    ds = _map_dataset(names, values, arrays, settings)
    if store is not None:
        store.finish()
    return ds


#: Seconds between two progress lines (``progress="lines"``, or a map whose stderr is not a
#: terminal).
PROGRESS_EVERY = 15.0


class _Progress:
    """Progress of a map: a tqdm bar, or one line per :data:`PROGRESS_EVERY` seconds through
    ``say`` (and one at the end), or nothing."""

    def __init__(self, total: int, chunks: int, progress, say):
        import sys
        import time

        self.total, self.chunks, self.say, self.clock = total, chunks, say, time.monotonic
        self.done_points = self.done_chunks = 0
        self.start = self.last = self.clock()
        if progress is None:
            progress = True if sys.stderr is not None and sys.stderr.isatty() else "lines"
        self.lines = progress == "lines"
        self.bar = None
        if progress is True:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc="parameter map", unit="point", leave=False)

    def update(self, points: int) -> None:
        self.done_points += points
        self.done_chunks += 1
        if self.bar is not None:
            self.bar.update(points)
        elif self.lines and (self.clock() - self.last >= PROGRESS_EVERY
                             or self.done_chunks == self.chunks):
            self.last = self.clock()
            self.say(self.line())

    def line(self) -> str:
        elapsed = self.clock() - self.start
        share = self.done_points / self.total if self.total else 1.0
        left = f", about {_duration(elapsed / share - elapsed)} left" if 0 < share < 1 else ""
        return (f"{self.done_chunks} of {self.chunks} chunks, {self.done_points:,} of "
                f"{self.total:,} points ({100 * share:.0f} %) in {_duration(elapsed)}{left}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    return f"{seconds // 60} min {seconds % 60:02d} s" if seconds >= 60 else f"{seconds} s"


def _checked_axes(base, axes, target_S, chunk_size, retries, rtol, resume, output):
    """The swept names and their values, every argument and value validated before any work
    is distributed (errors name the parameter at once)."""
    if not isinstance(base, MixingModel):
        raise ParameterError("base must be a MixingModel")
    if not axes:
        raise ParameterError("give at least one parameter axis to sweep")
    if not 0 < target_S <= 1.0:
        raise ParameterError(f"target S must lie in (0, 1], got {target_S}")
    if chunk_size is not None and chunk_size < 1:
        raise ParameterError("chunk size must be >= 1")
    if retries < 0:
        raise ParameterError("retries must be >= 0")
    if not 1e-14 <= rtol < 1e-2:
        raise ParameterError(f"rtol must lie in [1e-14, 0.01), got {rtol}")
    if resume and output is None:
        raise ParameterError("--resume needs the store to complete (-o map.zarr)")
    if output is not None and not str(output).endswith(".zarr"):
        raise ParameterError(f"chunked output goes to a Zarr store (.zarr), got {output}")
    names = list(axes)
    for n in names:
        if n not in _SWEEPABLE:
            raise ParameterError(f"cannot sweep {n!r}")
    values = [np.asarray(axes[n], dtype=float) for n in names]
    for n, v in zip(names, values, strict=True):
        if n == "daughters" and np.any(v != np.round(v)):
            raise ParameterError(f"daughters must be integers, got {v[v != np.round(v)][0]}")
        for x in v:
            base.with_(**_changes([n], [x]))
    return names, values


def _resume_todo(store, regions, arrays, say) -> list[int]:
    """The chunks still to compute; a resumed store's finished chunks are read into arrays."""
    todo = list(range(len(regions)))
    if store is None or not store.done.any():
        return todo
    skipped = [i for i in todo if store.done[i]]
    todo = [i for i in todo if not store.done[i]]
    say(f"resume: skipping {len(skipped)} of {len(regions)} finished chunks "
        f"({_ranges(skipped)}); computing {len(todo)}")
    for i in skipped:
        for name in arrays:
            arrays[name][regions[i]] = store.group[name][regions[i]]
    return todo


def _run_chunks(scheduler, n_workers, workers, todo, task, store_chunk, retries, say):
    """Run the chunks ``todo`` serially, on local processes or on Dask."""
    if scheduler == "serial":
        for i in todo:
            store_chunk(i, _evaluate_block(*task(i)))
    elif scheduler == "processes":
        _quiet_resource_tracker()
        pool = ProcessPoolExecutor(max_workers=n_workers)
        try:
            futs = {pool.submit(_evaluate_block, *task(i), threads=1): i for i in todo}
            for fut in local_as_completed(futs):
                store_chunk(futs[fut], fut.result())
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
    else:
        _run_dask(scheduler, workers, todo, task, store_chunk, retries, say)


def _interrupted(store, n_chunks, say):
    """A signal: keep a store that holds a finished chunk (marked incomplete), else remove it."""
    if store is None:
        return
    if store.discard_if_empty():
        say(f"interrupted before the first chunk: removed {store.path}")
    else:
        say(f"interrupted: {int(store.done.sum())} of {n_chunks} chunks are in "
            f"{store.path}; complete it with --resume")


def _map_dataset(names, values, arrays, settings):
    import xarray as xr

    data = {m: (names, arrays[m]) for m in MEASURES}
    for c, meanings in CODES.items():
        data[c] = (names, arrays[c], {"flag_values": list(range(len(meanings))),
                                      "flag_meanings": "; ".join(meanings)})
    ds = xr.Dataset(data, coords={n: v for n, v in zip(names, values, strict=True)})
    ds.attrs.update({f"base_{k}": v for k, v in settings["base"].items()})
    ds.attrs.update({k: settings[k] for k in ("theta_max", "theta_min", "points", "method",
                                              "target_S", "rtol")})
    if settings["options"]:  # what the ordinary solvers were given, as in a Zarr store
        ds.attrs["solver_options"] = json.dumps(settings["options"])
    return cf_attributes(ds)


def _size(region) -> int:
    return int(np.prod([s.stop - s.start for s in region]))


def _ranges(indices) -> str:
    """'0-3, 5, 7-8' for [0, 1, 2, 3, 5, 7, 8]."""
    parts = []
    for _, grp in itertools.groupby(enumerate(indices), lambda p: p[1] - p[0]):
        run = [v for _, v in grp]
        parts.append(f"{run[0]}" if len(run) == 1 else f"{run[0]}-{run[-1]}")
    return ", ".join(parts)


def _quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker with its stderr on the null device.

    The tracker is a helper process shared by the worker processes of a map. When an
    interrupt ends those workers at once, it reports their semaphores with tracebacks and
    leak warnings of its own; they say nothing the user can act on, and the interrupt's own
    one-line message is what the user needs. ``ensure_running`` leaves a tracker that is
    already running as it is (it starts one only when none is alive).
    """
    from multiprocessing import resource_tracker

    with io.stderr_to_null():
        resource_tracker.ensure_running()


def _remote_client(scheduler):
    """A Dask client of the scheduler at the address ``scheduler``, or one clear error."""
    import dask
    from distributed import Client

    before = {k: dask.config.get(k, None) for k in ("scheduler", "shuffle")}
    try:
        # not dask's default client: granmix submits to it directly, and a client that fails
        # to connect would otherwise stay the process's default scheduler (every later
        # dask computation, such as xarray writing a file, would then try to reach it)
        return Client(scheduler, timeout="10s", set_as_default=False)
    except (OSError, ValueError, TimeoutError) as exc:
        dask.config.set(before)
        raise ParameterError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") \
            from None


def _run_dask(scheduler, workers, todo, task, store_chunk, retries, say):
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - the dask extra is installed by make
        raise ParameterError("scheduler 'dask' needs the dask extra: "
                             "pip install 'granmix[dask]'") from None
    if scheduler == "dask":
        # the worker processes (and any helper process they start) write their logs to the
        # null device: a task's error comes back through its future, and an interrupt that
        # ends the workers at once must leave only granmix's own line on stderr
        with io.stderr_to_null():
            _quiet_resource_tracker()
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                   threads_per_worker=1, processes=True,
                                   dashboard_address=None, host="127.0.0.1",
                                   silence_logs=logging.ERROR)
        client = Client(cluster, set_as_default=False)
    # inproc:// is this process; ucx:// needs a transport granmix does not install
    elif scheduler.startswith(("tcp://", "tls://")):
        cluster = None
        client = _remote_client(scheduler)
    else:
        raise ParameterError(f"invalid scheduler {scheduler!r}: choose serial, processes, dask "
                             "or a scheduler address such as tcp://host:8786")
    try:
        n_workers = len(client.scheduler_info().get("workers", {}))
        say(f"dask: {n_workers} worker(s) at {client.scheduler.address}")
        token = uuid.uuid4().hex[:12]
        futures, chunk_of = [], {}
        for i in todo:
            fut = client.submit(_evaluate_block, *task(i), threads=1, pure=False,
                                retries=retries, key=f"granmix-map-{token}-{i}")
            futures.append(fut)
            chunk_of[fut.key] = i
        for fut in as_completed(futures, loop=client.loop):
            store_chunk(chunk_of[fut.key], fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
