"""``granmix distribution``: the whole cluster size distribution, to NetCDF and a figure."""

from __future__ import annotations

from .common import (
    FIGURE_EXTENSIONS,
    add_model_arguments,
    add_theta_arguments,
    bounded_int,
    model_from_args,
    output_file,
    theta_from_args,
)


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "distribution", formatter_class=HelpFormatter,
        help="solve the particle-resolved (integer-size) model and write the cluster size "
             "distribution",
        description="Solve the integer-size population balance of the McCoy & Madras (2005)\n"
                    "model (clusters of i >= 2 whole particles, free particles apart) and\n"
                    "write the size distribution C_i(theta) to NetCDF, with the moments and\n"
                    "mixing measures, and a figure of how it evolves.\n\n"
                    "C1_0/C0_0 (the initial cluster size) must be a whole number.\n"
                    "Example (Figure 5 case):\n"
                    "  granmix distribution --nu 1 --lam 0 --theta-max 1e4 --log --points 60 \\\n"
                    "      -o fig5.nc --figure fig5.png")
    add_model_arguments(p)
    add_theta_arguments(p, default_max=1e4, max_points=10**4)  # rows of a (theta, size) array
    p.set_defaults(_theta_default=1e4)
    g = p.add_argument_group("discretisation")
    g.add_argument("--mode", choices=("sectional", "full"), default="sectional",
                   help="sectional: exact classes up to --exact-max, geometric sections above; "
                        "full: one class per integer size up to --max-size (the reference)")
    g.add_argument("--exact-max", type=bounded_int(5000), default=32,
                   help="largest cluster size resolved exactly (sectional mode)")
    g.add_argument("--sections-per-doubling", type=int, default=16,
                   help="section pivots per factor of two in size above --exact-max")
    g.add_argument("--max-size", type=bounded_int(2**50), default=None,
                   help="largest cluster size on the grid (default: sectional 8 x the initial "
                        "size, extended 8-fold up to twice while mass reaches the top; full 4 x)")
    g.add_argument("--rtol", type=float, default=1e-7,
                   help="relative tolerance of the stiff (BDF) integration")
    g.add_argument("--numba", action="store_true",
                   help="use the compiled (numba) loops instead of numpy: same numbers, about "
                        "2x faster, about 100 MB more memory")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", metavar="FILE.nc", default="distribution.nc",
                   type=output_file(".nc"),
                   help="NetCDF file with the distribution (dims theta, size), moments and "
                        "metadata")
    o.add_argument("--figure", metavar="FILE.png", default=None,
                   type=output_file(*FIGURE_EXTENSIONS),
                   help="also draw the distribution's evolution to this file (.png, .pdf, .svg)")
    return p


def run(args) -> int:
    from ..distribution import write_distribution

    model = model_from_args(args)
    result = write_distribution(
        model, theta_from_args(args), output=args.output, figure=args.figure,
        mode=args.mode, exact_max=args.exact_max,
        sections_per_doubling=args.sections_per_doubling, max_size=args.max_size,
        rtol=args.rtol, progress=True, compiled=args.numba)
    import sys

    print(f"granmix distribution: {result.message}; wrote {args.output}"
          + (f" and {args.figure}" if args.figure else ""), file=sys.stderr)
    return 0
