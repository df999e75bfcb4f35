"""``granmix map``: mixing behaviour over a grid of parameters, locally or on Dask."""

from __future__ import annotations

import sys
import textwrap

from .. import io
from ..errors import ParameterError
from ..solvers import METHODS
from ..sweep import MEASURES, parameter_map, parse_axis
from .common import (
    FIGURE_EXTENSIONS,
    add_model_arguments,
    add_solver_options,
    model_from_args,
    output_file,
    solver_options_from_args,
)


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "map", formatter_class=HelpFormatter,
        help="map mixing time, horizon and tail law over a grid of parameters",
        description="Solve the model at every point of a parameter grid and record, per point:\n"
                    + textwrap.fill(", ".join(MEASURES) + ",", 78) + "\n"
                    "and why a mixing time is missing (mixing_status). Measures come from the\n"
                    "solution (root finding, maximisation), not from the theta grid.\n"
                    "Axes: NAME=v1,v2,... or NAME=start:stop:count[:log], e.g.\n"
                    "  granmix map --axis beta=0.01:0.25:8:log --axis alpha=1:1000:7:log "
                    "-o map.zarr --plot map.png\n"
                    "Parameters not swept take the model options below.")
    p.add_argument("--axis", action="append", required=True, metavar="NAME=SPEC",
                   help="a swept parameter (repeat for a 2-D map): alpha, beta, daughters (N), "
                        "nu, lam, q, c00, c10")
    add_model_arguments(p)
    g = p.add_argument_group("solution")
    g.add_argument("--theta-max", type=float, default=1e4,
                   help="each solve runs to this theta")
    g.add_argument("--theta-min", type=float, default=None,
                   help="first theta of each solve's log grid (default: a twentieth of the "
                        "fastest initial time scale, e.g. 1e-4 for nu = 1 at the base values)")
    g.add_argument("--points", type=int, default=200, help="points of each solve's grid")
    g.add_argument("--method", default="auto",
                   help="auto (compiled moment ODEs for nu = 1, closed forms for nu = 0, "
                        "QMOM otherwise), analytic, moments, qmom or discrete")
    g.add_argument("--rtol", type=float, default=1e-8,
                   help="relative tolerance of the batch moment integrator")
    g.add_argument("--target-s", type=float, default=0.99,
                   help="mixing effectiveness S that defines the mixing time")
    add_solver_options(g, tuple(METHODS), applies=" of the points that an ordinary solver "
                       "solves (QMOM, discrete, ...; not the compiled batch or closed forms)")
    x = p.add_argument_group("execution")
    x.add_argument("--scheduler", default="processes",
                   help="serial, processes (local cores), dask (a local Dask cluster), or "
                        "the address of a Dask scheduler (tcp://host:8786) for many machines")
    x.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: all cores)")
    x.add_argument("--chunk-size", type=int, default=None,
                   help="grid points per task (default: about 4 tasks per worker, <= 4096)")
    x.add_argument("--retries", type=int, default=3,
                   help="times Dask reruns a chunk whose worker died")
    x.add_argument("--progress", choices=("auto", "bar", "lines", "none"), default="auto",
                   help="progress on stderr: a bar, a line every 15 s (chunks and points "
                        "done, time so far and left), or none; auto: a bar on a terminal, "
                        "lines otherwise (a log file, a pipe)")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", default=None, metavar="FILE",
                   help="Zarr store (.zarr, written chunk by chunk, resumable), NetCDF (.nc) "
                        "or CSV (.csv) file; CSV to stdout if omitted")
    o.add_argument("--resume", action="store_true",
                   help="complete the interrupted Zarr store given by -o, skipping the chunks "
                        "it already holds")
    o.add_argument("--plot", default=None, metavar="FILE", type=output_file(*FIGURE_EXTENSIONS),
                   help="write a figure (PNG or SVG)")
    return p


_PROGRESS = {"auto": None, "bar": True, "lines": "lines", "none": False}


def _say(message: str) -> None:
    print(f"granmix map: {message}", file=sys.stderr)


def run(args) -> int:
    axes = dict(parse_axis(a) for a in args.axis)
    if len(axes) != len(args.axis):
        raise ParameterError("each parameter may be swept by one --axis only")
    if args.plot and len(axes) > 2:
        raise ParameterError("--plot draws maps over one or two parameters")
    out = None if args.output is None else str(args.output)
    zarr_out = out is not None and out.rstrip("/").endswith(".zarr")
    if args.resume and not zarr_out:
        raise ParameterError("--resume completes a Zarr store: give it with -o map.zarr")
    if out is not None and not zarr_out and not out.endswith((".nc", ".csv")):
        raise ParameterError(f"output {out}: choose a .zarr, .nc or .csv file")
    ds = parameter_map(model_from_args(args), axes, theta_max=args.theta_max,
                       theta_min=args.theta_min, points=args.points, method=args.method,
                       target_S=args.target_s, rtol=args.rtol, scheduler=args.scheduler,
                       workers=args.workers, chunk_size=args.chunk_size, retries=args.retries,
                       output=out if zarr_out else None, resume=args.resume, report=_say,
                       progress=_PROGRESS[args.progress],
                       options=solver_options_from_args(args, args.method))
    if out is not None and out.endswith(".nc"):
        with io.atomic_path(out) as tmp:
            ds.to_netcdf(tmp, engine="scipy")
    elif not zarr_out:
        df = ds.to_dataframe().reset_index()
        io.emit(io.table_to_csv({c: df[c].to_numpy() for c in df.columns}), out)
    _summary(ds)
    if args.plot:
        from ..plotting.sweep import plot_map

        plot_map(ds, path=args.plot)
    return 0


def _summary(ds) -> None:
    """One stderr line counting the cells by mixing status, when any missed the target."""
    import numpy as np

    from ..sweep import CODES

    codes = ds["mixing_status"].values.ravel()
    counts = {m: int(np.count_nonzero(codes == k)) for k, m in enumerate(CODES["mixing_status"])}
    if any(n for m, n in counts.items() if m != "reached"):
        _say("mixing time: " + ", ".join(f"{n} {m}" for m, n in counts.items() if n))
