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
    ("--accuracy", "accuracy", float, "discrete: relative accuracy of C0, C1, C2 (default "
                                      "1e-3): the section density is doubled until the "
                                      "difference from half of it, given as C0_err, C1_err, "
                                      "C2_err, meets it"),
    ("--sections-per-doubling", "sections_per_doubling", int,
     "discrete: fix the section pivots per factor of two in size above --exact-max instead "
     "of choosing them from --accuracy (C0_err, ... then from half this density)"),
    ("--max-size", "max_size", int, "discrete: fix the largest cluster size on the grid "
                                    "(default: it starts at 8 x the initial size C1_0/C0_0 "
                                    "and grows during the integration as mass approaches "
                                    "it); a fixed top that the mass reaches is a warning"),
    ("--max-steps", "max_steps", int, "discrete: most integration steps (default 200000); "
                                      "the rows past the step reached are omitted"),
    ("--time-limit", "time_limit", float, "discrete: most seconds of integration (default "
                                          "600); the rows past it are omitted"),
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
    o.add_argument("--strict", action="store_true",
                   help="exit with status 1 when the result is not a success (a truncated "
                        "grid, an early stop); the output is still written")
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
    return exit_status(result, args.strict)


def exit_status(result, strict: bool) -> int:
    """0, or 1 with ``--strict`` when the result's status is not a success."""
    return 1 if strict and not result.success else 0


def report_limits(result) -> None:
    """Warn on stderr about a validity horizon, a dispersal, an early stop or a solver's
    own warnings (``counters["warnings"]``, one per line)."""
    for text in filter(None, str(result.counters.get("warnings") or "").splitlines()):
        if result.stopped_at is None or "later rows are omitted" not in text:
            warn(f"{result.method}: {text}")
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
