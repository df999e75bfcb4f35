"""``granmix paper``: reproduce McCoy & Madras (2005) into a directory of figures and report."""

from __future__ import annotations

import sys

from .common import output_directory


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "paper", formatter_class=HelpFormatter,
        help="reproduce Figures 2-6 and Table 1 of McCoy & Madras (2005) with a report",
        description="Recompute every panel of Figures 2-6 and Table 1 of McCoy & Madras,\n"
                    "AIChE J. 51:406 (2005), from granmix's own solvers, check the claims of\n"
                    "the paper's text, and write into DIR:\n"
                    "  fig2..fig6.png/.svg  figures; fig_lam23: lambda = 2/3 (beyond the paper)\n"
                    "  table1.csv/.md       Table 1: theory and measured exponents, rates, limits\n"
                    "  table1_particle_resolved.csv\n"
                    "                       Table 1's laws in the particle-resolved model, with\n"
                    "                       a finite-batch (kmc, P = 1e6) check (with the checks)\n"
                    "  index.html           self-contained report: figures, Table 1, checks,\n"
                    "                       parameters, the printed paper's typos\n"
                    "  summary.json         parameters, package versions, timings, all numbers")
    p.add_argument("--out", metavar="DIR", default="results/paper", type=output_directory,
                   help="output directory (created if missing; files are replaced atomically)")
    p.add_argument("--figures", metavar="KEYS", default=None,
                   help="comma-separated subset of figures to draw, e.g. fig2,fig5 "
                        "(default: all; Table 1 and the checks always run)")
    p.add_argument("--no-checks", action="store_true",
                   help="skip the checks of the claims of the paper's text and the "
                        "particle-resolved Table 1 (most of the run time); figures and "
                        "Table 1 are still made")
    p.add_argument("--no-particle-resolved", action="store_true",
                   help="skip only the particle-resolved Table 1 (discrete model and kmc "
                        "check, about a minute); the checks of the text still run")
    p.add_argument("--dpi", type=int, default=110, help="resolution of the PNG figures")
    p.add_argument("--no-svg", action="store_true", help="write PNG figures only")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no closing line")
    return p


def run(args) -> int:
    from ..paper import reproduce

    figures = None if args.figures is None else [k.strip() for k in args.figures.split(",")
                                                  if k.strip()]
    summary = reproduce(args.out, figures=figures, claims=not args.no_checks, dpi=args.dpi,
                        formats=("png",) if args.no_svg else ("png", "svg"),
                        progress=False if args.quiet else None,
                        particle_resolved=False if args.no_particle_resolved else None)
    if not args.quiet:
        claims = summary["passed"]["claims"]
        table1 = "within tolerance" if summary["passed"]["table1"] else "OUT OF TOLERANCE"
        print(f"granmix paper: wrote {args.out}/index.html in "
              f"{summary['timings_s']['total']:.1f} s; Table 1 {table1}"
              + (f"; claims borne out: {sum(claims.values())} of {len(claims)}" if claims
                 else ""), file=sys.stderr)
    return 0
