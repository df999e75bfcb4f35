"""``granmix map``: mixing behaviour over a grid of parameters, locally or on Dask."""

from __future__ import annotations

from .. import io
from ..errors import ParameterError
from ..sweep import MEASURES, parameter_map, parse_axis
from .common import FIGURE_EXTENSIONS, add_model_arguments, model_from_args, output_file


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "map", formatter_class=HelpFormatter,
        help="map mixing time, horizon and tail slope over a grid of parameters",
        description="Solve the model at every point of a parameter grid and record, per point:\n"
                    + ", ".join(MEASURES) + ".\n"
                    "Axes: NAME=v1,v2,... or NAME=start:stop:count[:log], e.g.\n"
                    "  granmix map --axis beta=0.01:0.25:8:log --axis alpha=1:1000:7:log "
                    "-o map.nc --plot map.png\n"
                    "Parameters not swept take the model options below.")
    p.add_argument("--axis", action="append", required=True, metavar="NAME=SPEC",
                   help="a swept parameter (repeat for a 2-D map): alpha, beta, daughters (N), "
                        "nu, lam, q, c00, c10")
    add_model_arguments(p)
    g = p.add_argument_group("solution")
    g.add_argument("--theta-max", type=float, default=1e4,
                   help="each solve runs on a log grid up to this theta")
    g.add_argument("--points", type=int, default=200, help="points of each solve's grid")
    g.add_argument("--method", default="auto",
                   help="solver method (auto, analytic, moments, qmom)")
    g.add_argument("--target-s", type=float, default=0.99,
                   help="mixing effectiveness S that defines the mixing time")
    x = p.add_argument_group("execution")
    x.add_argument("--scheduler", default="processes",
                   help="serial, processes (all local cores), dask (a local Dask cluster), or "
                        "the address of a Dask scheduler (tcp://host:8786) for many machines")
    x.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: all cores)")
    x.add_argument("--chunk-size", type=int, default=16, help="grid points per task")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", default=None, metavar="FILE",
                   type=output_file(".nc", ".csv", stdout=True),
                   help="NetCDF (.nc) or CSV (.csv) file; CSV to stdout if omitted")
    o.add_argument("--plot", default=None, metavar="FILE", type=output_file(*FIGURE_EXTENSIONS),
                   help="write a figure (PNG or SVG)")
    return p


def run(args) -> int:
    axes = dict(parse_axis(a) for a in args.axis)
    if len(axes) != len(args.axis):
        raise ParameterError("each parameter may be swept by one --axis only")
    ds = parameter_map(model_from_args(args), axes, theta_max=args.theta_max,
                       points=args.points, method=args.method, target_S=args.target_s,
                       scheduler=args.scheduler, workers=args.workers,
                       chunk_size=args.chunk_size)
    if args.output is not None and str(args.output).endswith(".nc"):
        with io.atomic_path(args.output) as tmp:
            ds.to_netcdf(tmp, engine="scipy")
    else:
        df = ds.to_dataframe().reset_index()
        io.emit(io.table_to_csv({c: df[c].to_numpy() for c in df.columns}), args.output)
    if args.plot:
        from ..plotting.sweep import plot_map

        if len(axes) > 2:
            raise ParameterError("--plot draws maps over one or two parameters")
        plot_map(ds, path=args.plot)
    return 0
