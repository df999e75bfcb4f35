"""``granmix particles``: tracer clusters in DEM snapshots -> the paper's measures over time."""

from __future__ import annotations

import argparse

from ..errors import ParameterError
from ..particles.noise import DEFAULT_RELABELS
from .common import FIGURE_EXTENSIONS, bounded_int, finite_float, output_file, warn

#: Most random relabellings per snapshot (each costs one cluster search).
MAX_RELABELS = 1000

DESCRIPTION = """\
Measure the tracer clusters in particle snapshots (LAMMPS/LIGGGHTS text dumps, plain or .gz,
one or many snapshots per file, or CSV tables with id,type,x,y,z,radius and step or t) and
write the mixing measures of McCoy & Madras (2005) over time as CSV.

Two particles touch when their centre distance is below F (r_i + r_j); a cluster is a
connected group of touching tracers, a single is a tracer touching no other tracer.
Periodic box directions ('pp' in ITEM: BOX BOUNDS) are honoured. Each snapshot is also
measured after randomly relabelling as many particles as there are tracers (the
random-mixture baseline), and Lacey's index and Danckwerts' intensity of segregation are
computed on a grid of cubic cells.

A folder argument reads the dump files in it (first line ITEM:) and names the files it
skipped. The first line of the CSV is a '#' comment with the metadata that `granmix fit`
reads (tracers, initial lump size, dt, period, relabellings), as one JSON object.

Columns: step, t, [revolutions,] n_particles, n_tracer, n_clusters, frac_single, frac_in_clusters,
mean_cluster_size, largest_cluster, frac_single_random, mean_cluster_size_random,
n_clusters_random, lacey, danckwerts, and the model quantities
  S            = frac_single / frac_single_random   (mixing effectiveness, ~1 when mixed)
  intensity    = 1 - S                              (intensity of segregation C1)
  scale        = mean_cluster_size / first value    (Cavg/Cavg_0)
  scale_excess = (mean_cluster_size - random) / (the same in the first snapshot)
  clusters     = n_clusters / n_tracer              (scaled cluster number C0)
and their standard deviations sigma_S, sigma_intensity, sigma_scale, sigma_scale_excess
(the sampling noise of a configuration of this packing plus the baseline's, from the
spread over the relabellings; see granmix.particles.noise), so that
`granmix fit series.csv` fits the model to the output with its noise and its lump size.

example:
  granmix particles post/ --tracer-type 2 --dt 2e-5 --period 1 -o series.csv \\
      --netcdf sizes.nc --figure particles.png
  granmix fit series.csv --quantity S,scale
"""


def _types(text: str) -> list[int]:
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ParameterError(f"--tracer-type must be integers like 2 or 2,3; got {text!r}") \
            from None
    if not out:
        raise ParameterError("--tracer-type needs at least one type")
    if any(abs(t) > 2**62 for t in out):
        raise ParameterError(f"--tracer-type values must be LAMMPS atom types, got {text!r}")
    return out


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "particles", formatter_class=HelpFormatter, description=DESCRIPTION,
        help="measure tracer clusters in DEM snapshots (LIGGGHTS/LAMMPS dumps, CSV) over time")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="dump files, CSV tables, glob patterns (quote them) or folders")
    p.add_argument("--tracer-type", "-T", required=True, metavar="T[,T2...]",
                   default=argparse.SUPPRESS, help="particle type(s) that are tracers")
    g = p.add_argument_group("analysis")
    g.add_argument("--dt", type=finite_float, default=None, metavar="SECONDS",
                   help="time per timestep; t = (step - first step) x dt. None: t is the "
                        "files' own time if they have one (ITEM: TIME, a table's t), else "
                        "in timesteps")
    g.add_argument("--time-origin", type=finite_float, default=None, metavar="STEP",
                   help="step (or time, for files with their own time) at which t = 0; "
                        "None: the first snapshot (the model's initial state)")
    g.add_argument("--contact-factor", "-F", type=finite_float, default=1.05, metavar="F",
                   help="particles touch when their centre distance is below F (r_i + r_j)")
    g.add_argument("--relabels", "-R", type=bounded_int(MAX_RELABELS),
                   default=DEFAULT_RELABELS, metavar="R",
                   help="random relabellings per snapshot for the random-mixture baseline "
                        "and the sigma_* columns (>= 2); the default keeps the baseline's "
                        "share of sigma_S below a third for S <= 1.2 (R >= 8 S^2)")
    g.add_argument("--period", type=finite_float, default=None, metavar="SECONDS",
                   help="period of one drum revolution, in the unit of t: adds the column "
                        "revolutions = t / period")
    g.add_argument("--lump-size", type=int, default=None, metavar="TRACERS",
                   help="tracers in the initial lump, written to the metadata for granmix "
                        "fit (C0_0 = 1/TRACERS); None: the largest cluster of the first "
                        "snapshot")
    g.add_argument("--seed", type=bounded_int(2**63 - 1, low=0), default=0,
                   help="seed of the random relabellings")
    g.add_argument("--cell", type=finite_float, default=None, metavar="SIZE",
                   help="edge of the cubic grid cells for the Lacey and Danckwerts indices "
                        "[length unit of the files]; None: 3 mean particle diameters, "
                        "about 30 particles per cell in a dense bed")
    g.add_argument("--min-cell-count", type=int, default=1, metavar="N",
                   help="leave grid cells with fewer particles out of the indices")
    g.add_argument("--radius", type=finite_float, default=None,
                   help="radius of every particle, for files without a radius or diameter "
                        "column")
    o = p.add_argument_group("output (all files are written, or none)")
    o.add_argument("-o", "--output", metavar="FILE", default=None, type=output_file(stdout=True),
                   help="CSV time series; None: stdout")
    o.add_argument("--netcdf", metavar="FILE", default=None, type=output_file(".nc"),
                   help="cluster size distributions over time, NetCDF: cluster_count(step, "
                        "size) and its random baseline cluster_count_random")
    o.add_argument("--figure", metavar="FILE", default=None,
                   type=output_file(*FIGURE_EXTENSIONS),
                   help="summary figure (.png, .pdf, .svg): measures and baselines against "
                        "time, size distributions, one snapshot coloured by cluster")
    o.add_argument("--no-progress", action="store_true",
                   help="no progress bar (it is shown on a terminal only anyway)")
    return p


def run(args) -> int:
    from ..particles import run_particles

    series = run_particles(
        args.files, _types(args.tracer_type), output=args.output, netcdf=args.netcdf,
        figure=args.figure, dt=args.dt, contact_factor=args.contact_factor,
        relabels=args.relabels, seed=args.seed, cell=args.cell,
        min_cell_count=args.min_cell_count, radius=args.radius,
        time_origin=args.time_origin, period=args.period, lump_size=args.lump_size,
        progress=not args.no_progress)
    for note in series.notes:
        warn(note)
    return 0
