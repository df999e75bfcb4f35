"""``granmix solve``: solve the model on a θ grid and write CSV or JSON."""

from __future__ import annotations

from .. import io, physical
from ..metrics import polydispersity_note
from ..solvers import METHODS, solve
from .common import (
    add_model_arguments,
    add_theta_arguments,
    model_from_args,
    output_file,
    theta_from_args,
    warn,
)

#: Method-specific options: (flag, option name passed to the solver, type, help).
METHOD_OPTIONS: list[tuple[str, str, type, str]] = [
    ("--rtol", "rtol", float, "moments/qmom/discrete: relative tolerance of the ODE "
                               "integration"),
    ("--nodes", "nodes", int, "qmom: number K of quadrature nodes (2K moments tracked; "
                              "default 4); the result also carries the K vs K+1 difference "
                              "as C0_err, C1_err"),
    ("--particles", "particles", float, "kmc: tracer particles P of the simulated batch "
                                        "(default 1e6); system size Omega = P/C1_0, and P must "
                                        "be a multiple of the initial cluster size C1_0/C0_0"),
    ("--runs", "runs", int, "kmc: independent runs R of the ensemble (default 10); the columns "
                            "are ensemble means, with _lo/_hi (2.5/97.5 %% quantiles across "
                            "runs) and _sem (standard error of the mean) beside each"),
    ("--seed", "seed", int, "kmc: seed of the ensemble; the same seed gives the same numbers "
                            "(default: fresh entropy, shown in the JSON metadata)"),
    ("--workers", "workers", int, "kmc: processes to spread the runs over (default: one per "
                                  "core)"),
    ("--trajectories", "trajectories", output_file(), "kmc: also write each run's trajectory to "
                                                     "this "
                                            "file (.nc: NetCDF, else CSV with columns run, "
                                            "theta, C0, C1, S, Cavg, Cavg_norm)"),
    ("--mode", "mode", str, "discrete: 'sectional' (default: exact integer classes up to "
                            "--exact-max, geometric sections above) or 'full' (one class per "
                            "integer size up to --max-size; the reference, slow above ~2000)"),
    ("--exact-max", "exact_max", int, "discrete: largest cluster size resolved exactly in "
                                      "sectional mode (default 32)"),
    ("--sections-per-doubling", "sections_per_doubling", int,
     "discrete: section pivots per factor of two in size above --exact-max (default 16; "
     "the error falls as its power 1 to 2)"),
    ("--max-size", "max_size", int, "discrete: largest cluster size on the grid (default: "
                                    "sectional 8 x the initial size C1_0/C0_0, extended 8-fold "
                                    "up to twice while mass reaches the top; full 4 x)"),
]


def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser(
        "solve", formatter_class=HelpFormatter,
        help="solve the mixing model and print C0, C1, S, Cavg, ... against theta",
        description="Solve the cluster-kinetics model of McCoy & Madras (2005) on a grid of\n"
                    "dimensionless times and write the moments and mixing measures.\n"
                    "Columns: theta, C0 (scaled cluster number), C1 (intensity of segregation),\n"
                    "S (mixing effectiveness), Cavg (scale of segregation, particles per\n"
                    "cluster), Cavg_norm (Cavg/Cavg_0), and C2 where it is defined.")
    add_model_arguments(p)
    add_theta_arguments(p)
    g = p.add_argument_group("method")
    g.add_argument("--method", choices=("auto", *METHODS), default="auto",
                   help="auto: closed form where it exists (nu=0, lam in {0,1}), else the "
                        "moment ODEs (nu, lam in {0,1}), else qmom")
    for flag, dest, typ, text in METHOD_OPTIONS:
        g.add_argument(flag, dest=f"opt_{dest}", metavar=dest.upper(), type=typ, default=None,
                       help=text)
    physical.add_cli_arguments(p)
    p.set_defaults(_defaults={a.dest: a.default for a in p._actions})
    o = p.add_argument_group("output")
    o.add_argument("--format", choices=("csv", "json"), default="csv",
                   help="csv: one row per theta at full precision; json: columns and metadata")
    o.add_argument("-o", "--output", metavar="FILE", default=None, type=output_file(stdout=True),
                   help="write to FILE (atomically) instead of stdout")
    return p


def run(args) -> int:
    options = {dest: getattr(args, f"opt_{dest}") for _, dest, _, _ in METHOD_OPTIONS
               if getattr(args, f"opt_{dest}") is not None}
    if args.physical:
        result, columns = physical.solve_from_cli_args(args, options, warn)
    else:
        physical.refuse_si_without_physical(args)
        result = solve(model_from_args(args), theta_from_args(args), method=args.method,
                       **options)
        columns = result.columns()
    if args.format == "csv":
        text = io.table_to_csv(columns)
    else:
        text = io.to_json({"metadata": result.metadata(json_safe=True), "columns": columns})
    io.emit(text, args.output)
    report_limits(result)
    return 0


def report_limits(result) -> None:
    """Warn on stderr about a validity horizon, a dispersal or an early stop."""
    if result.stopped_at is not None:
        n_req = len(result.theta_requested) if result.theta_requested is not None else 0
        warn(f"{result.status} at theta = {result.stopped_at:.6g}; "
             f"{n_req - len(result.theta)} row(s) past it omitted. {result.message}".strip())
    extinct = result.counters.get("extinct_runs", 0)
    if extinct:
        runs = result.settings.get("runs", "?")
        warn(f"{extinct} of {runs} run(s) lost their last cluster within the grid: their "
             "C0 and C1 are 0 afterwards (counted as zeros in the means)")
    if result.C2 is not None and (note := polydispersity_note(result.polydispersity,
                                                               result.theta)):
        warn(note)
    if result.dispersal_time is not None:
        warn(f"all cluster mass dispersed at theta = {result.dispersal_time:.10g} "
             "(continuous model, lam = 0, C1_0 < 1); C1 = 0 after it")
    if result.horizon is not None and result.theta[-1] > result.horizon:
        warn(f"validity horizon at theta = {result.horizon:.6g}: the mean cluster size Cavg "
             "falls below one particle there, and later rows describe clusters lighter than "
             "one particle")
