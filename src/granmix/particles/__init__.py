r"""From particle snapshots to the mixing measures of McCoy & Madras (2005).

A DEM run (LIGGGHTS, LAMMPS granular, or any code that writes a particle table) marks some
particles as tracers. For every snapshot, granmix finds the tracer *clusters* -- the
connected components of the tracer-tracer contact graph, where two particles touch when
their centre distance is below :math:`F (r_i + r_j)` -- and turns their size distribution
into the paper's measures (Eqs. 7, 15, 16, 22):

* mixing effectiveness :math:`S = m^{(0)}/m_f^{(0)}`: single tracers over all tracers,
* intensity of segregation :math:`C^{(1)} = 1 - S`: tracers in clusters over all tracers,
* scaled cluster number :math:`C^{(0)}`: clusters (size >= 2) per tracer,
* scale of segregation :math:`C^{avg} = C^{(1)}/C^{(0)}`: tracers per cluster of two or
  more.

A perfectly random mixture still has clusters (at 20 % tracers in a dense bed about a third
of the tracers are single and the mean cluster size is 3-4), so each snapshot is also
measured after randomly relabelling as many particles as there are tracers, and the model
quantities are taken relative to that baseline. Lacey's index and Danckwerts' intensity of
segregation on a grid of cells are reported beside them.

Columns of the time series (:data:`~granmix.particles.series.COLUMNS`)
--------------------------------------------------------------------------

========================== ==========================================================
step                       timestep of the snapshot (tables with only ``t``: the index)
t                          time since the first snapshot, (step - step_0) dt [s], or
                           the files' own time; in timesteps without ``--dt``
n_particles                particles in the snapshot
n_tracer                   tracer particles
n_clusters                 tracer clusters of two or more tracers
frac_single                single tracers / tracers (mixing effectiveness, raw)
frac_in_clusters           1 - frac_single (intensity of segregation :math:`C^{(1)}`, raw)
mean_cluster_size          tracers per cluster of >= 2, singles excluded
                           (:math:`C^{avg}`; 0 once no cluster is left)
largest_cluster            tracers in the largest cluster
frac_single_random         frac_single of random relabellings (mean)
mean_cluster_size_random   mean_cluster_size of random relabellings (mean)
n_clusters_random          n_clusters of random relabellings (mean)
lacey                      Lacey's mixing index on the grid (0 segregated, ~1 random)
danckwerts                 Danckwerts' intensity of segregation (1 segregated, ~0 random)
S                          frac_single / frac_single_random: about 1 at full mixing
intensity                  1 - S
scale                      mean_cluster_size / mean_cluster_size of the first snapshot
scale_excess               (mean_cluster_size - mean_cluster_size_random) / (the same in
                           the first snapshot): tends to 0 at full mixing
clusters                   n_clusters / n_tracer (:math:`C^{(0)}`)
sigma_S, sigma_intensity   standard deviations of S and of the intensity
sigma_scale                standard deviation of scale
sigma_scale_excess         standard deviation of scale_excess (:mod:`.noise`)
========================== ==========================================================

With ``period``, a column ``revolutions`` = t/period follows ``t``. The first line of the CSV
is ``# granmix particles metadata: {...}``: the tracer count, the initial lump size, dt, the
period and the relabellings, as JSON, which ``granmix fit`` reads (C^(0)_0 = 1/lump size,
the onset fitted by default).

Mapping onto ``granmix fit --quantity``: column ``S`` is the model's S (``result.S``),
``intensity`` its :math:`C^{(1)}`, ``scale`` its :math:`C^{avg}/C^{avg}_0`
(``Cavg_norm``) and ``clusters`` its :math:`C^{(0)}`; so ``granmix fit series.csv
--quantity S,scale`` fits the model to the CSV directly, with the ``sigma_*`` columns as the
noise of each point. ``scale_excess`` (which may dip
slightly below 0) is the better image of the model's scale of segregation, which decays to
0, and can be fitted with ``--quantity S,scale=scale_excess`` while it stays positive.

Notes
-----
The model's :math:`C^{avg}` tends to 0 while a real random mixture keeps clusters of a few
particles; the random baseline and ``scale_excess`` account for this. :math:`C^{(0)}` is
per tracer here (clusters per tracer particle, the model's :math:`m_f` being the number of
tracers), not normalised by the first snapshot.

Modules: :mod:`.readers` (dumps and tables), :mod:`.clusters` (contact graph, clusters,
random relabelling), :mod:`.indices` (Lacey, Danckwerts), :mod:`.noise` (the standard
deviations), :mod:`.series` (the driver).
"""

import importlib

#: Where each public name lives; a module is imported when one of its names is first used,
#: so that ``granmix --help`` (which reads only constants of :mod:`.noise`) loads no pandas,
#: scipy or numba.
_EXPORTS = {
    **dict.fromkeys(("ContactGraph", "contact_pairs", "ClusterStatistics", "tracer_clusters",
                     "random_relabellings"), "clusters"),
    **dict.fromkeys(("GridIndices", "grid_indices", "default_cell"), "indices"),
    **dict.fromkeys(("Snapshot", "read_snapshots", "iter_snapshots", "expand_paths",
                     "parse_dump", "parse_table"), "readers"),
    **dict.fromkeys(("COLUMNS", "ParticleSeries", "analyze_particles", "analyze_snapshot",
                     "run_particles"), "series"),
}

__all__ = ["Snapshot", "read_snapshots", "iter_snapshots", "expand_paths", "parse_dump",
           "parse_table", "ContactGraph", "contact_pairs", "ClusterStatistics",
           "tracer_clusters", "random_relabellings", "GridIndices", "grid_indices",
           "default_cell", "COLUMNS", "ParticleSeries", "analyze_particles", "analyze_snapshot",
           "run_particles"]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
