"""``granmix distribution``: the whole cluster size distribution, to NetCDF or CSV and a figure."""

from __future__ import annotations

from .common import (
    FIGURE_EXTENSIONS,
    add_model_arguments,
    add_strict_argument,
    add_theta_arguments,
    bounded_int,
    model_from_args,
    output_file,
    theta_from_args,
)

#: Output formats by file suffix.
FORMATS = {".nc": "NetCDF", ".csv": "CSV"}


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "distribution", formatter_class=HelpFormatter,
        help="solve the particle-resolved (integer-size) model and write the cluster size "
             "distribution",
        description="Solve the integer-size population balance of the McCoy & Madras (2005)\n"
                    "model (clusters of i >= 2 whole particles, free particles apart) and\n"
                    "write the size distribution C_i(theta), with the moments and mixing\n"
                    "measures, and a figure of how it evolves.\n\n"
                    "C1_0/C0_0 (the initial cluster size) must be a whole number.\n"
                    "Example (Figure 5 case):\n"
                    "  granmix distribution --nu 1 --lam 0 --theta-max 1e4 --log --points 60 \\\n"
                    "      -o fig5.nc --figure fig5.png")
    add_model_arguments(p)
    add_theta_arguments(p, default_max=1e4, max_points=10**4)  # rows of a (theta, size) array
    p.set_defaults(_theta_default=1e4)
    g = p.add_argument_group("discretisation (defaults: those of the discrete solver)")
    g.add_argument("--mode", choices=("sectional", "full"), default=None,
                   help="sectional (default): exact classes up to --exact-max, geometric "
                        "sections above; full: one class per integer size (the reference)")
    g.add_argument("--accuracy", type=float, default=None,
                   help="relative accuracy of C0, C1, C2 (default 1e-3): the section density "
                        "is doubled until the difference from half of it meets it; at 3e-3 "
                        "or looser the moments are extrapolated from the last two densities "
                        "and the distribution is the finer one's (both within the estimate)")
    g.add_argument("--exact-max", type=bounded_int(5000), default=None,
                   help="largest cluster size resolved exactly (sectional mode; default 32)")
    g.add_argument("--sections-per-doubling", type=int, default=None,
                   help="fix the section pivots per factor of two in size above --exact-max "
                        "instead of choosing them from --accuracy (at most 1024)")
    g.add_argument("--max-size", type=bounded_int(2**50), default=None,
                   help="fix the largest cluster size on the grid (default: it starts at 8 x "
                        "the initial size and grows during the integration as mass "
                        "approaches it); a fixed top that the mass reaches is a warning")
    g.add_argument("--rtol", type=float, default=None,
                   help="relative tolerance of the stiff (BDF) integration (default "
                        "accuracy/1e3)")
    g.add_argument("--max-steps", type=int, default=None,
                   help="most integration steps (default 200000)")
    g.add_argument("--time-limit", type=float, default=None,
                   help="most seconds of integration (default 600)")
    g.add_argument("--numba", action="store_true",
                   help="use the compiled (numba) loops instead of numpy: same numbers, "
                        "faster for large grids, about 100 MB more memory")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", metavar="FILE", default="distribution.nc",
                   type=output_file(*FORMATS),
                   help="distribution file: .nc (NetCDF: dims theta, size, with the moments "
                        "and metadata) or .csv (one row per theta and size: theta, size, "
                        "width, C)")
    o.add_argument("--figure", metavar="FILE.png", default=None,
                   type=output_file(*FIGURE_EXTENSIONS),
                   help="also draw the distribution's evolution to this file (.png, .pdf, .svg)")
    add_strict_argument(o, "the files are")
    return p


def run(args) -> int:
    import sys
    from pathlib import Path

    from ..distribution import write_distribution
    from ..errors import ParameterError
    from .solve import exit_status, report_limits

    suffix = Path(args.output).suffix.lower()
    if suffix not in FORMATS:
        raise ParameterError(f"--output {args.output}: choose a .nc (NetCDF) or .csv file")
    model = model_from_args(args)
    options = {"mode": args.mode, "accuracy": args.accuracy, "exact_max": args.exact_max,
               "sections_per_doubling": args.sections_per_doubling,
               "max_size": args.max_size, "rtol": args.rtol, "max_steps": args.max_steps,
               "time_limit": args.time_limit}
    result = write_distribution(
        model, theta_from_args(args, model=model), output=args.output, figure=args.figure,
        progress=True, compiled=args.numba,
        **{k: v for k, v in options.items() if v is not None})
    report_limits(result)
    print(f"granmix distribution: {result.message.split('; warning:')[0]}; wrote "
          f"{args.output} ({FORMATS[suffix]})"
          + (f" and {args.figure}" if args.figure else ""), file=sys.stderr)
    return exit_status(result, args.strict)
