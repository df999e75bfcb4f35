"""The time-series driver: snapshots in, the paper's mixing measures over time out.

:func:`analyze_particles` reads every snapshot, measures its tracer clusters, the random
baseline and the grid indices, and returns a :class:`ParticleSeries` (the CSV table of
:data:`COLUMNS`, the cluster size distributions as an :class:`xarray.Dataset`, and what the
figure needs). :func:`run_particles` is the one function ``granmix particles`` calls: it also
writes the outputs, all of them or none.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import io
from ..errors import GranmixError, InputFileError, ParameterError
from ..result import cf_attributes
from .clusters import ClusterStatistics, ContactGraph, random_relabellings
from .indices import default_cell, grid_indices
from .noise import (
    DEFAULT_RELABELS,
    S_MAX,
    baseline_share,
    pooled_variance,
    relabels_needed,
    sigma_columns,
)
from .readers import Snapshot, expand_paths, is_dump, read_snapshots

#: Columns of the CSV time series, with their meaning (also in the package docstring).
COLUMNS = {
    "step": "timestep of the snapshot (for a table with only t: its index in time order)",
    "t": "time since the first snapshot: (step - first step) x dt, or the file's own time",
    "n_particles": "particles in the snapshot",
    "n_tracer": "tracer particles (types given by --tracer-type)",
    "n_clusters": "tracer clusters of two or more tracers",
    "frac_single": "fraction of tracers touching no other tracer (mixing effectiveness)",
    "frac_in_clusters": "fraction of tracers in clusters, 1 - frac_single (intensity of "
                        "segregation C1)",
    "mean_cluster_size": "tracers per cluster of >= 2, singles excluded (scale of segregation "
                         "Cavg; 0 when no cluster is left)",
    "largest_cluster": "tracers in the largest cluster",
    "frac_single_random": "frac_single of a random mixture: mean over the relabellings",
    "mean_cluster_size_random": "mean_cluster_size of a random mixture (mean over relabellings)",
    "n_clusters_random": "n_clusters of a random mixture (mean over relabellings)",
    "lacey": "Lacey's mixing index on the grid (0 segregated, about 1 random)",
    "danckwerts": "Danckwerts' intensity of segregation on the grid (1 segregated, near 0 "
                  "random)",
    "S": "mixing effectiveness relative to a random mixture, frac_single / frac_single_random "
         "(0 for a compact lump, about 1 at full mixing; noise can take it above 1)",
    "intensity": "1 - S: intensity of segregation C1 relative to a random mixture",
    "scale": "mean_cluster_size / its value in the first snapshot: Cavg/Cavg_0",
    "scale_excess": "(mean_cluster_size - mean_cluster_size_random) / (the same in the first "
                    "snapshot): tends to 0 at full mixing (can go slightly below)",
    "clusters": "n_clusters / n_tracer: the scaled cluster number C0 (clusters per tracer)",
    "sigma_S": "standard deviation of S: the configuration's sampling noise and the random "
               "baseline's, sqrt(V_f (1 + S^2/R)) / frac_single_random (granmix.particles.noise)",
    "sigma_intensity": "standard deviation of intensity (= sigma_S)",
    "sigma_scale": "standard deviation of scale: sqrt(V_m) / first mean_cluster_size",
    "sigma_scale_excess": "standard deviation of scale_excess: sqrt(V_m (1 + 1/R)) / (its "
                          "first-snapshot denominator)",
}
#: The noise columns (written after the measures).
SIGMA_COLUMNS = ("sigma_S", "sigma_intensity", "sigma_scale", "sigma_scale_excess")
#: Description of the optional column written with ``period``.
REVOLUTIONS = "t / period: drum revolutions since the first snapshot (with --period)"
#: First line of the CSV: this prefix, then the metadata as one JSON object (read by
#: :func:`granmix.fit.data.read_series`, which holds the same prefix).
METADATA_PREFIX = "# granmix particles metadata: "
#: Version tag of the metadata object.
METADATA_FORMAT = "granmix-particles-1"

#: How the columns map onto the model's quantities, for ``granmix fit --quantity``.
FIT_QUANTITIES = {"S": "S", "intensity": "intensity", "scale": "scale", "clusters": "clusters"}


@dataclass
class SnapshotView:
    """What the figure draws of one snapshot: tracer positions and cluster labels, and a
    sample of the other particles."""

    step: int
    tracer_positions: np.ndarray   # (n_tracer, 3)
    labels: np.ndarray             # cluster label of each tracer
    sizes: np.ndarray              # tracers with each label
    bulk_positions: np.ndarray


@dataclass
class ParticleSeries:
    """Mixing measures of a series of snapshots.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per snapshot, ordered in time, with the columns of :data:`COLUMNS`.
    distribution : xarray.Dataset
        ``cluster_count(step, size)``: clusters of each size (singles are size 1) and
        ``cluster_count_random(step, size)``, its mean over the random relabellings, with
        the coordinate ``t``. ``size`` lists only the sizes that occur.
    views : dict
        :class:`SnapshotView` by step, for the figure (a few snapshots only).
    settings : dict
        The analysis options as used.
    notes : list of str
        Remarks for the user (e.g. that t is in timesteps because no dt was given).
    """

    table: object
    distribution: object
    views: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    #: What ``granmix fit`` reads: n_tracer, lump_size, dt, period, relabels, ... (written as
    #: the CSV's first line, :data:`METADATA_PREFIX` + JSON).
    metadata: dict = field(default_factory=dict)

    def to_csv(self) -> str:
        """The table as CSV text, floats at full precision, after the metadata line."""
        import json

        body = io.table_to_csv({c: self.table[c].to_numpy() for c in self.table.columns})
        if not self.metadata:
            return body
        return METADATA_PREFIX + json.dumps(self.metadata, sort_keys=True) + "\n" + body

    def to_netcdf(self, path) -> None:
        """Write :attr:`distribution` to a NetCDF file (atomically; NetCDF3 via scipy)."""
        with io.atomic_path(path) as tmp:
            self.distribution.to_netcdf(tmp, engine="scipy")

    def plot(self, path=None):
        """The summary figure (see :func:`granmix.plotting.particles.plot_series`)."""
        from ..plotting.particles import plot_series

        return plot_series(self, path)


def _tracer_mask(snap: Snapshot, tracer_types) -> np.ndarray:
    mask = np.isin(snap.types, np.asarray(tracer_types, dtype=np.int64))
    if not mask.any():
        present = ", ".join(str(t) for t in np.unique(snap.types)[:10])
        raise InputFileError(f"{snap.source}:{snap.line}: no particle of tracer type "
                             f"{','.join(map(str, tracer_types))} in the snapshot at step "
                             f"{snap.step} (types present: {present or 'none'})")
    if mask.all():
        raise InputFileError(f"{snap.source}:{snap.line}: every particle of the snapshot at "
                             f"step {snap.step} is a tracer; there is no bulk to mix into")
    return mask


def analyze_snapshot(snap: Snapshot, tracer_types, *, contact_factor: float = 1.05,
                     relabels: int = DEFAULT_RELABELS, seed: int = 0,
                     cell: float | None = None,
                     min_cell_count: int = 1, strategy: str = "auto"):
    """Cluster statistics, random baseline and grid indices of one snapshot.

    The random relabellings use the generator ``numpy.random.default_rng([seed, step])``,
    so the result of a snapshot does not depend on the other files or their order.

    Returns
    -------
    row : dict
        The per-snapshot columns of :data:`COLUMNS` (those not normalised by the series).
    stats : ClusterStatistics
        Of the true tracers.
    random : list of ClusterStatistics
        One per relabelling.
    labels : ndarray
        Cluster label of each tracer (index order).
    mask : ndarray of bool
        The tracer mask.
    """
    try:
        return _analyze_snapshot(snap, tracer_types, contact_factor, relabels, seed, cell,
                                 min_cell_count, strategy)
    except ParameterError as exc:   # say which snapshot could not be analysed
        raise ParameterError(f"{snap.source}:{snap.line} (step {snap.step}): {exc}") from None


def _analyze_snapshot(snap, tracer_types, contact_factor, relabels, seed, cell,
                      min_cell_count, strategy):
    mask = _tracer_mask(snap, tracer_types)
    n_tracer = int(mask.sum())
    graph = ContactGraph(snap.positions, snap.radius, contact_factor, snap.box_lo,
                         snap.box_length, snap.periodic, strategy=strategy,
                         labelled=n_tracer * (1 + relabels))
    labels, sizes = graph.clusters(mask)
    stats = ClusterStatistics.from_sizes(sizes)
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(snap.step) & 0xFFFFFFFF])
    rand = random_relabellings(graph, n_tracer, relabels, rng)
    grid = grid_indices(snap.positions, mask, cell if cell is not None else default_cell(
        snap.radius), snap.box_lo, snap.box_length, snap.periodic, min_count=min_cell_count)
    row = {
        "step": int(snap.step),
        "n_particles": snap.n,
        "n_tracer": n_tracer,
        "n_clusters": stats.n_clusters,
        "frac_single": stats.frac_single,
        "frac_in_clusters": stats.frac_in_clusters,
        "mean_cluster_size": stats.mean_cluster_size,
        "largest_cluster": stats.largest_cluster,
        "frac_single_random": float(np.mean([s.frac_single for s in rand])),
        "mean_cluster_size_random": float(np.mean([s.mean_cluster_size for s in rand])),
        "n_clusters_random": float(np.mean([s.n_clusters for s in rand])),
        "lacey": grid.lacey,
        "danckwerts": grid.danckwerts,
    }
    return row, stats, rand, labels, mask


def _view(snap: Snapshot, mask, labels, rng, max_bulk: int = 4000) -> SnapshotView:
    bulk = np.flatnonzero(~mask)
    if bulk.size > max_bulk:
        bulk = np.sort(rng.choice(bulk, size=max_bulk, replace=False))
    return SnapshotView(step=int(snap.step),
                        tracer_positions=snap.positions[mask].astype(np.float32),
                        labels=labels.astype(np.int32), sizes=np.bincount(labels),
                        bulk_positions=snap.positions[bulk].astype(np.float32))


def _time_columns(rows, dt, time_origin):
    steps = np.array([r["step"] for r in rows], dtype=np.int64)
    times = [r.pop("_time") for r in rows]
    notes = []
    if dt is not None:
        origin = steps[0] if time_origin is None else time_origin
        t = (steps - origin) * float(dt)
    elif all(v is not None for v in times):
        tt = np.array(times, dtype=float)
        t = tt - (tt[0] if time_origin is None else time_origin)
    else:
        origin = steps[0] if time_origin is None else time_origin
        t = (steps - origin).astype(float)
        notes.append("no --dt given: t is in timesteps")
    if np.any(t < 0):
        raise ParameterError("the time origin lies after the first snapshot (t < 0)")
    return t, notes


def analyze_particles(files: Iterable[str | os.PathLike], tracer_type, *,
                      dt: float | None = None, contact_factor: float = 1.05,
                      relabels: int = DEFAULT_RELABELS, seed: int = 0,
                      cell: float | None = None, min_cell_count: int = 1,
                      radius: float | None = None, time_origin: float | None = None,
                      strategy: str = "auto", period: float | None = None,
                      lump_size: int | None = None, progress: bool = True) -> ParticleSeries:
    """Measure tracer clusters in every snapshot of ``files`` and build the time series.

    Parameters
    ----------
    files : iterable of path-like
        Dump files, CSV tables, glob patterns or folders (:func:`~.readers.expand_paths`);
        plain or gzip. A folder contributes only its dump files (``ITEM:`` first); the
        others are named in :attr:`ParticleSeries.notes`. Snapshots are ordered by timestep
        (by ``t`` for tables with only t).
    tracer_type : int or sequence of int
        Particle type(s) that are tracers.
    dt : float, optional
        Time per timestep [s]. Without it, t is the file's own time where every snapshot has
        one (``ITEM: TIME``, a table's ``t``), else in timesteps.
    contact_factor : float
        Two particles touch when their centre distance is below ``F (r_i + r_j)``.
    relabels : int
        Random relabellings per snapshot for the random-mixture baseline and the noise
        columns (>= 2; default :data:`~.noise.DEFAULT_RELABELS`, with which the baseline adds
        at most a third of sigma_S, :mod:`~.noise`).
    seed : int
        Seed of the relabellings.
    cell : float, optional
        Grid cell edge for the Lacey and Danckwerts indices [length]; default 3 mean particle
        diameters (:data:`~.indices.CELL_DIAMETERS`).
    min_cell_count : int
        Grid cells with fewer particles are left out of the indices.
    radius : float, optional
        Radius of all particles, for files without a radius or diameter column.
    time_origin : float, optional
        Step (with dt or without a time in the files) or time at which t = 0; default the
        first snapshot, which is then the model's initial state θ = 0.
    strategy : {"auto", "all", "subset"}
        Contact search (:data:`~.clusters.STRATEGIES`); all give the same clusters.
    period : float, optional
        Period of one revolution in the unit of t [s]: adds the column ``revolutions`` = t/period.
    lump_size : int, optional
        Tracers in the initial lump, for the metadata (default: the largest cluster of the
        first snapshot).
    progress : bool
        Show a progress bar over the snapshots on stderr (only on a terminal).

    Returns
    -------
    ParticleSeries

    Notes
    -----
    S, intensity, scale and scale_excess are normalised by the random baseline and by the
    first snapshot; see :data:`COLUMNS`. Their standard deviations ``sigma_*`` are derived in
    :mod:`granmix.particles.noise`. A first snapshot without any cluster of two or more
    tracers (already mixed) leaves scale undefined and is refused.
    """
    tracer_types = _check_options(tracer_type, dt, contact_factor, relabels, cell,
                                  min_cell_count, period, lump_size)
    paths, skipped = _input_files(files)
    measured = _measure_all(paths, tracer_types, dt=dt, contact_factor=contact_factor,
                            relabels=int(relabels), seed=seed, cell=cell,
                            min_cell_count=min_cell_count, radius=radius, strategy=strategy,
                            progress=progress)
    rows, counts, counts_random, views, spreads = _in_time_order(measured, dt)
    has_time = rows_have_time(rows)
    t, notes = _time_columns(rows, dt, time_origin)
    if skipped:
        notes.insert(0, _skipped_note(skipped))
    table = _build_table(rows, t, period)
    var_f = pooled_variance([sp[0] for sp in spreads])
    var_m = pooled_variance([sp[1] for sp in spreads])
    for name, col in sigma_columns(table, var_f, var_m, int(relabels)).items():
        table[name] = col
    share = float(np.max(baseline_share(table["S"].to_numpy(), int(relabels))))
    if share > 1 / 3 + 1e-12:
        notes.append(f"with {int(relabels)} relabellings the random baseline adds up to "
                     f"{share:.2f} of sigma_S (at S = {table['S'].max():.3g}); use --relabels "
                     f"{relabels_needed(max(float(table['S'].max()), S_MAX))} or more to keep it "
                     "below a third")
    first = table.iloc[0]
    metadata = {"format": METADATA_FORMAT, "n_tracer": int(first["n_tracer"]),
                "lump_size": int(lump_size if lump_size is not None
                                 else first["largest_cluster"]),
                "lump_size_from": "--lump-size" if lump_size is not None else
                                  "largest cluster of the first snapshot",
                "dt": dt, "time_unit": "s" if dt is not None or has_time else "timestep",
                "period": period, "relabels": int(relabels),
                "baseline_share_of_sigma_S": share, "var_frac_single_random": var_f,
                "var_mean_cluster_size_random": var_m, "seed": int(seed),
                "contact_factor": float(contact_factor)}
    ds = _distribution(table, counts, counts_random, tracer_types, contact_factor, relabels,
                       seed)
    ds["t"].attrs["units"] = "s" if metadata["time_unit"] == "s" else "1"  # else timesteps
    cf_attributes(ds)
    settings = {"tracer_types": tracer_types, "dt": dt, "contact_factor": contact_factor,
                "relabels": int(relabels), "seed": int(seed), "cell": cell,
                "min_cell_count": int(min_cell_count), "period": period,
                "files": [str(p) for p in paths], "skipped": [str(p) for p in skipped]}
    chosen = _figure_steps(table, views)
    steps = table["step"].to_numpy()
    return ParticleSeries(table=table.reset_index(drop=True), distribution=ds,
                          views={int(steps[k]): views[k] for k in chosen},
                          settings=settings, notes=notes, metadata=metadata)


def rows_have_time(rows) -> bool:
    return bool(rows) and all(r.get("_had_time") for r in rows)


def _check_options(tracer_type, dt, contact_factor, relabels, cell, min_cell_count, period,
                   lump_size) -> list[int]:
    tracer_types = [int(tracer_type)] if np.ndim(tracer_type) == 0 else [
        int(t) for t in tracer_type]
    if not tracer_types:
        raise ParameterError("give at least one tracer type")
    checks = [
        (dt is None or (np.isfinite(dt) and dt > 0), f"dt must be > 0, got {dt!r}"),
        (np.isfinite(contact_factor) and contact_factor > 0,
         f"contact factor must be > 0, got {contact_factor!r}"),
        (int(relabels) == relabels and relabels >= 2,
         f"relabels must be an integer >= 2 (the noise columns need a spread), got {relabels!r}"),
        (cell is None or (np.isfinite(cell) and cell > 0), f"cell must be > 0, got {cell!r}"),
        (min_cell_count >= 1, f"min cell count must be >= 1, got {min_cell_count!r}"),
        (period is None or (np.isfinite(period) and period > 0),
         f"period must be > 0, got {period!r}"),
        (lump_size is None or (int(lump_size) == lump_size and lump_size >= 1),
         f"lump size must be an integer >= 1, got {lump_size!r}"),
    ]
    for ok, message in checks:
        if not ok:
            raise ParameterError(message)
    return tracer_types


def _looks_like_dump(path: Path) -> bool:
    """True if the file (plain or gzip) starts with ``ITEM:``; reads at most 4 kB."""
    import gzip

    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
        if head[:2] == b"\x1f\x8b":
            with gzip.open(path, "rb") as fh:
                head = fh.read(4096)
    except (OSError, EOFError):
        return False
    return is_dump(head)


def _input_files(files) -> tuple[list, list]:
    """Files to read, and the files of folder arguments that are not dumps (skipped)."""
    items, skipped = [], []
    for f in files:
        p = Path(f)
        if not p.is_dir():
            items.append(f)
            continue
        inside = sorted(q for q in p.iterdir() if q.is_file() and not q.name.startswith("."))
        dumps = [q for q in inside if _looks_like_dump(q)]
        skipped += [q for q in inside if q not in dumps]
        if not dumps:
            raise InputFileError(f"{p}: folder holds no dump file (ITEM: TIMESTEP ...)"
                                 + (f"; skipped {', '.join(q.name for q in inside[:5])}"
                                    if inside else ""))
        items.extend(dumps)
    return expand_paths(items), skipped


def _skipped_note(skipped) -> str:
    names = ", ".join(p.name for p in skipped[:8]) + (", ..." if len(skipped) > 8 else "")
    return f"skipped {len(skipped)} file(s) that are not dump files: {names}"


def _measure_all(paths, tracer_types, *, dt, progress, radius, **options) -> list[tuple]:
    """(row, size counts, mean random size counts, view, (spread of frac_single, of mean
    cluster size over the relabellings)) of every snapshot, in file order."""
    from tqdm import tqdm

    out = []
    view_rng = np.random.default_rng(options["seed"])
    bar = tqdm(total=len(paths), unit="snapshot", desc="particles",
               disable=None if progress else True, leave=False)
    kept_points = 0
    try:
        for path in paths:
            snaps = read_snapshots(path, radius=radius)
            if len(snaps) > 1:
                bar.total += len(snaps) - 1
                bar.refresh()
            for snap in snaps:
                if snap.step_is_rank and dt is not None:
                    raise ParameterError(f"{snap.source}: the table has a t column and no step "
                                         "column; --dt applies to steps, drop it")
                row, stats, rand, labels, mask = analyze_snapshot(snap, tracer_types, **options)
                row.update(_time=snap.time, _rank=snap.step_is_rank,
                           _where=(snap.source, snap.line))
                mean_rand = np.zeros(max(s.size_counts.size for s in rand))
                for s in rand:
                    mean_rand[:s.size_counts.size] += s.size_counts
                view = None
                if kept_points < 2_000_000:
                    view = _view(snap, mask, labels, view_rng)
                    kept_points += view.tracer_positions.shape[0] + view.bulk_positions.shape[0]
                spread = (np.array([s.frac_single for s in rand]),
                          np.array([s.mean_cluster_size for s in rand]))
                out.append((row, stats.size_counts, mean_rand / len(rand), view, spread))
                bar.update(1)
    finally:
        bar.close()
    return out


def _in_time_order(measured, dt):
    rows = [m[0] for m in measured]
    order = _time_order(rows, dt)
    cols = [[measured[k][i] for k in order] for i in range(5)]
    rows = cols[0]
    for k, r in enumerate(rows):
        r.pop("_where")
        r["_had_time"] = r["_time"] is not None
        if r.pop("_rank"):
            r["step"] = k
    return tuple(cols)


def _build_table(rows, t, period):
    """The table of :data:`COLUMNS` (and ``revolutions`` with a period), normalised by the
    first snapshot and the random baseline."""
    import pandas as pd

    for r in rows:
        r.pop("_had_time", None)
    table = pd.DataFrame(rows)
    table.insert(1, "t", t)
    first = table.iloc[0]
    if first["n_clusters"] == 0:
        raise GranmixError(f"the first snapshot (step {int(first['step'])}) has no tracer "
                           "cluster of two or more tracers, so the scale of segregation "
                           "cannot be normalised by it; start the series at an unmixed state")
    zero_random = np.nonzero(table["frac_single_random"].to_numpy() == 0)[0]
    if zero_random.size:
        raise GranmixError(f"no random relabelling at step {int(table['step'][zero_random[0]])}"
                           " has a single tracer, so S = frac_single/frac_single_random is "
                           "undefined; use more --relabels (or fewer tracers)")
    table["S"] = table["frac_single"] / table["frac_single_random"]
    table["intensity"] = 1.0 - table["S"]
    table["scale"] = table["mean_cluster_size"] / first["mean_cluster_size"]
    excess0 = first["mean_cluster_size"] - first["mean_cluster_size_random"]
    if not excess0 > 0:
        raise GranmixError(f"the first snapshot (step {int(first['step'])}) is no more "
                           "clustered than a random mixture (mean cluster size "
                           f"{first['mean_cluster_size']:.4g} vs random "
                           f"{first['mean_cluster_size_random']:.4g}); scale_excess is "
                           "undefined")
    table["scale_excess"] = (table["mean_cluster_size"]
                             - table["mean_cluster_size_random"]) / excess0
    table["clusters"] = table["n_clusters"] / table["n_tracer"]
    columns = [c for c in COLUMNS if c not in SIGMA_COLUMNS]
    if period is not None:
        table["revolutions"] = table["t"] / float(period)
        columns.insert(2, "revolutions")
    return table[columns]


def _distribution(table, counts, counts_random, tracer_types, contact_factor, relabels, seed):
    """The cluster size distributions over time, on the sizes that occur."""
    import xarray as xr

    width = max(max(c.size for c in counts), max(c.size for c in counts_random))
    dense = np.zeros((len(counts), width), dtype=np.int64)
    dense_r = np.zeros((len(counts), width))
    for k, (c, cr) in enumerate(zip(counts, counts_random, strict=True)):
        dense[k, :c.size] = c
        dense_r[k, :cr.size] = cr
    occurs = np.flatnonzero((dense.sum(axis=0) > 0) | (dense_r.sum(axis=0) > 0))
    occurs = occurs[occurs >= 1]
    steps = table["step"].to_numpy()
    step_dtype = np.int32 if np.abs(steps).max(initial=0) < 2**31 else np.float64
    return xr.Dataset(
        {"cluster_count": (("step", "size"), dense[:, occurs].astype(np.int32),
                           {"long_name": "number of tracer clusters of each size "
                                         "(size 1: single tracers)"}),
         "cluster_count_random": (("step", "size"), dense_r[:, occurs],
                                  {"long_name": "mean number of clusters of each size over "
                                                "the random relabellings"})},
        coords={"step": ("step", steps.astype(step_dtype), {"long_name": "timestep"}),
                "size": ("size", occurs.astype(np.int32),
                         {"long_name": "tracers per cluster"}),
                "t": ("step", table["t"].to_numpy(), {"long_name": COLUMNS["t"]})},
        attrs={"title": "tracer cluster size distributions (granmix particles)",
               "tracer_types": ",".join(map(str, tracer_types)),
               "contact_factor": float(contact_factor), "relabels": int(relabels),
               "seed": int(seed)})


def _time_order(rows, dt) -> np.ndarray:
    """Order of the snapshots: by their own time when every one has it and no dt is given,
    else by timestep. A repeated step (or time) is an error naming both places."""
    use_time = dt is None and all(r["_time"] is not None for r in rows)
    if any(r["_rank"] for r in rows) and not use_time:
        raise ParameterError("a table with a t column but no step column cannot be combined "
                             "with snapshots that have no time")
    key = np.array([r["_time"] if use_time else r["step"] for r in rows], dtype=float)
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(np.diff(key[order]) == 0)
    if same.size:
        first, second = rows[order[same[0]]], rows[order[same[0] + 1]]
        what = f"time {first['_time']:g}" if use_time else f"step {first['step']}"
        src, line = second["_where"]
        raise InputFileError(f"{src}:{line}: {what} appears twice (also in "
                             f"{first['_where'][0]}:{first['_where'][1]})")
    return order


def _figure_steps(table, views) -> list[int]:
    """Rows whose snapshot the figure draws: the one halfway in S between first and last."""
    S = table["S"].to_numpy()
    target = 0.5 * (S[0] + S[-1])
    avail = [k for k, v in enumerate(views) if v is not None]
    if not avail:
        return []
    best = min(avail, key=lambda k: (abs(S[k] - target), k))
    return [best]


def run_particles(files, tracer_type, *, output=None, netcdf=None, figure=None,
                  **options) -> ParticleSeries:
    """Analyse ``files`` (:func:`analyze_particles`) and write the outputs, all or none.

    Parameters
    ----------
    output : path-like or None
        CSV time series (:data:`COLUMNS`); stdout when None or ``-``.
    netcdf : path-like, optional
        Cluster size distributions over time.
    figure : path-like, optional
        Summary figure (PNG, PDF or SVG by suffix).
    **options
        Passed to :func:`analyze_particles`.
    """
    series = analyze_particles(files, tracer_type, **options)
    csv_text = series.to_csv()
    with contextlib.ExitStack() as stack:
        if output is not None and str(output) != "-":
            tmp_csv = stack.enter_context(io.atomic_path(output))
            tmp_csv.write_text(csv_text)
        if netcdf is not None:
            tmp_nc = stack.enter_context(io.atomic_path(netcdf))
            series.distribution.to_netcdf(tmp_nc, engine="scipy")
        if figure is not None:
            tmp_fig = stack.enter_context(io.atomic_path(figure))
            series.plot(tmp_fig)
    if output is None or str(output) == "-":
        io.emit(csv_text, None)
    return series
