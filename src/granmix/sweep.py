r"""Maps of mixing behaviour over parameter space, serial, on local cores or on a Dask cluster.

:func:`parameter_map` solves the model at every point of a grid of parameters (any fields
of :class:`~granmix.model.MixingModel`: α, β, N, ν, λ, q, C0_0, ...) and reduces each
solution to a few numbers:

``mixing_time``
    θ at which the mixing effectiveness S (Eq. 15) first reaches ``target_S``;
``horizon``
    the validity horizon, θ where the mean cluster size C^avg falls below one particle;
``intensity_end``, ``scale_end``
    :math:`C^{(1)}` and :math:`C^{avg}/C^{avg}_0` at the last θ solved;
``clusters_max``, ``theta_clusters_max``
    the maximum of :math:`C^{(0)}` and where it occurs (Fig. 5a's maximum);
``tail_slope``
    local log-log slope of :math:`C^{(1)}` over the last decade solved (Table 1's exponent
    for power laws; steeply negative for exponential decay);
``theta_end``
    the last θ solved (less than requested where a solver stopped at its horizon).

The result is an :class:`xarray.Dataset` with one dimension per swept parameter, written to
NetCDF by the CLI (``granmix map``). Points are evaluated in chunks; ``scheduler`` chooses
where: ``"serial"``, ``"processes"`` (all local cores), ``"dask"`` (a local Dask cluster) or
the address of a running Dask scheduler (``"tcp://host:8786"``) to use many machines.
The numbers do not depend on the scheduler.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as local_as_completed
from dataclasses import fields

import numpy as np

from .errors import ParameterError
from .metrics import local_slope, mixing_time
from .model import MixingModel
from .solvers import solve, theta_grid

#: Quantities computed at every grid point, in output order.
MEASURES = ("mixing_time", "horizon", "intensity_end", "scale_end", "clusters_max",
            "theta_clusters_max", "tail_slope", "theta_end")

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


def measure(model: MixingModel, theta: np.ndarray, method: str, target_S: float) -> dict:
    """Solve one model and reduce the solution to :data:`MEASURES` (NaN where undefined)."""
    res = solve(model, theta, method=method)
    th = res.theta
    out = dict.fromkeys(MEASURES, math.nan)
    t_mix = mixing_time(res, S=target_S)
    out["mixing_time"] = math.nan if t_mix is None else t_mix
    out["horizon"] = math.nan if res.horizon is None else res.horizon
    out["intensity_end"] = float(res.C1[-1])
    out["scale_end"] = float(res.Cavg_norm[-1])
    k = int(np.argmax(res.C0))
    out["clusters_max"], out["theta_clusters_max"] = float(res.C0[k]), float(th[k])
    out["theta_end"] = float(th[-1])
    last = th[th > 0]
    if last.size:
        try:
            out["tail_slope"] = local_slope(th, res.C1, last[-1] / 10, last[-1])
        except ParameterError:
            pass
    return out


def _evaluate_chunk(base: dict, names: Sequence[str], points: Sequence[tuple], theta, method,
                    target_S) -> list[dict]:
    model0 = MixingModel(**base)
    rows = []
    for values in points:
        changes = dict(zip(names, values, strict=True))
        if "daughters" in changes:
            changes["daughters"] = int(round(changes["daughters"]))
        rows.append(measure(model0.with_(**changes), theta, method, target_S))
    return rows


def _chunks(seq, size):
    for i in range(0, len(seq), size):
        yield i, seq[i:i + size]


def parameter_map(base: MixingModel, axes: dict[str, Sequence[float]], *,
                  theta_max: float = 1e4, points: int = 200, method: str = "auto",
                  target_S: float = 0.99, scheduler: str = "serial", workers: int | None = None,
                  chunk_size: int = 16, progress: bool | None = None):
    """Evaluate :data:`MEASURES` on the Cartesian grid of ``axes`` around ``base``.

    Parameters
    ----------
    base : MixingModel
        Parameters not swept.
    axes : dict
        Parameter name -> values (names of :class:`MixingModel` fields, e.g. ``beta``,
        ``alpha``, ``daughters``, ``nu``, ``lam``, ``q``, ``c00``).
    theta_max, points : float, int
        Each solve uses a log θ grid from 1e-3 θ_max to θ_max (plus θ = 0).
    method : str
        Solver method (``auto`` takes the closed forms, moment ODEs or QMOM as they apply).
    target_S : float
        Mixing effectiveness defining ``mixing_time``.
    scheduler : str
        ``serial``, ``processes``, ``dask`` (local cluster) or a Dask scheduler address.
    workers : int, optional
        Local worker processes (default: all cores).
    chunk_size : int
        Grid points per task.
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal).

    Returns
    -------
    xarray.Dataset
        One variable per measure, dims = the swept parameters, attrs = the base model.
    """
    import xarray as xr
    from tqdm.auto import tqdm

    if not isinstance(base, MixingModel):
        raise ParameterError("base must be a MixingModel")
    if not axes:
        raise ParameterError("give at least one parameter axis to sweep")
    if not 0 < target_S <= base.c10:
        raise ParameterError(f"target S must lie in (0, C1_0 = {base.c10:g}], got {target_S}")
    if chunk_size < 1:
        raise ParameterError("chunk size must be >= 1")
    names = list(axes)
    for n in names:
        if n not in _SWEEPABLE:
            raise ParameterError(f"cannot sweep {n!r}")
    values = [np.asarray(axes[n], dtype=float) for n in names]
    grid = list(itertools.product(*[v.tolist() for v in values]))
    theta = theta_grid(theta_max, points, log=True)
    # validate every point before distributing work: errors name the parameter at once
    for point in grid:
        ch = dict(zip(names, point, strict=True))
        if "daughters" in ch:
            if ch["daughters"] != round(ch["daughters"]):
                raise ParameterError(f"daughters must be integers, got {ch['daughters']}")
            ch["daughters"] = int(ch["daughters"])
        base.with_(**ch)
    base_kw = base.to_dict()
    tasks = list(_chunks(grid, chunk_size))
    rows: list[dict | None] = [None] * len(grid)
    bar = tqdm(total=len(grid), desc="parameter map", unit="point",
               disable=None if progress is None else not progress, leave=False)

    def store(start, result):
        rows[start:start + len(result)] = result
        bar.update(len(result))

    try:
        if scheduler == "serial":
            for start, pts in tasks:
                store(start, _evaluate_chunk(base_kw, names, pts, theta, method, target_S))
        elif scheduler == "processes":
            n = workers or os.cpu_count() or 1
            with ProcessPoolExecutor(max_workers=n) as pool:
                futs = {pool.submit(_evaluate_chunk, base_kw, names, pts, theta, method,
                                    target_S): start for start, pts in tasks}
                for fut in local_as_completed(futs):
                    store(futs[fut], fut.result())
        else:
            _run_dask(scheduler, workers, tasks, base_kw, names, theta, method, target_S, store)
    finally:
        bar.close()
    shape = tuple(v.size for v in values)
    data = {m: (names, np.array([r[m] for r in rows], dtype=float).reshape(shape))
            for m in MEASURES}
    ds = xr.Dataset(data, coords={n: v for n, v in zip(names, values, strict=True)})
    ds.attrs.update({f"base_{k}": (str(v) if isinstance(v, bool) else v)
                     for k, v in base_kw.items()})
    ds.attrs.update(theta_max=float(theta_max), points=int(points), method=method,
                    target_S=float(target_S))
    return ds


def _run_dask(scheduler, workers, tasks, base_kw, names, theta, method, target_S, store):
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - the dask extra is installed by make
        raise ParameterError("scheduler 'dask' needs the dask extra: "
                             "pip install 'granmix[dask]'") from None
    if scheduler == "dask":
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None, host="127.0.0.1")
        client = Client(cluster)
    elif scheduler.startswith(("tcp://", "tls://", "ucx://")):  # inproc:// is this process
        cluster = None
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, ValueError, TimeoutError) as exc:
            raise ParameterError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") \
                from None
    else:
        raise ParameterError(f"invalid scheduler {scheduler!r}: choose serial, processes, dask "
                             "or a scheduler address such as tcp://host:8786")
    try:
        futures = [client.submit(_evaluate_chunk, base_kw, names, pts, theta, method, target_S,
                                 pure=False) for _, pts in tasks]
        starts = {f.key: start for f, (start, _) in zip(futures, tasks, strict=True)}
        for fut in as_completed(futures):
            store(starts[fut.key], fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
