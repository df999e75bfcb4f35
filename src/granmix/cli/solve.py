"""``granmix solve``: solve the model on a θ grid and write CSV or JSON.

The method options are not listed here: each becomes a flag from the solvers' own
declarations (:class:`~granmix.solvers.base.Option`), so that a new solver's options appear
without touching this module.
"""

from __future__ import annotations

import argparse

from .. import io, physical
from ..errors import GranmixError, ParameterError
from ..metrics import polydispersity_note
from ..solvers import METHODS, get_solver, solve
from .common import (
    add_model_arguments,
    add_strict_argument,
    add_theta_arguments,
    literal_value,
    model_from_args,
    output_file,
    theta_from_args,
    warn,
)

#: Help of a flag that several methods share.
SHARED_HELP = {"rtol": "relative tolerance of the method's integration"}


def _number(text: str):
    """A CLI number: integers stay exact (seeds beyond 2^53), others are floats (1e6 too)."""
    value = literal_value(text)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise argparse.ArgumentTypeError(f"not a number: {text!r}")
    return value


def method_flags() -> dict[str, dict]:
    """Every solver option offered on the command line: ``{name: {methods, options}}``.

    Options come from each registered method's declarations (``Solver.options``): those
    declared with ``cli=True`` and a help text. A name shared by several methods (``rtol``)
    is one flag.
    """
    flags: dict[str, dict] = {}
    for method in METHODS:
        try:
            solver = get_solver(method)
        except GranmixError:  # a method not available in this build
            continue
        for name, opt in solver.options.items():
            if not (opt.cli and opt.help):
                continue
            entry = flags.setdefault(name, {"methods": [], "options": []})
            entry["methods"].append(method)
            entry["options"].append(opt)
    return flags


def _flag_help(name: str, entry: dict) -> str:
    opts = entry["options"]
    text = next(o.help for o in opts if o.help)
    if len(opts) > 1 and name in SHARED_HELP:
        text = SHARED_HELP[name]
    parts = []
    for method, opt in zip(entry["methods"], opts, strict=True):
        if opt.default is not None and opt.kind != "output":
            rng = f" in {opt.range_text}" if opt.range_text else ""
            parts.append(f"{method} {opt.default:g}{rng}" if isinstance(opt.default, float)
                         else f"{method} {opt.default}")
    default = f" (default: {', '.join(parts)})" if parts else ""
    return f"{'/'.join(entry['methods'])}: {text}{default}".replace("%", "%%")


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
    g = p.add_argument_group("method (each option applies to the methods named in its help)")
    g.add_argument("--method", choices=("auto", *METHODS), default="auto",
                   help="auto: closed form where it exists (nu=0, lam in {0,1}), else the "
                        "moment ODEs (nu, lam in {0,1}), else qmom")
    for name, entry in method_flags().items():
        kinds = {o.kind for o in entry["options"]}
        kw = dict(dest=f"opt_{name}", default=None, help=_flag_help(name, entry))
        flag = "--" + name.replace("_", "-")
        if kinds == {"bool"}:
            g.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
            continue
        choices = sorted({c for o in entry["options"] for c in o.choices})
        if choices:
            kw["choices"] = choices
        elif kinds <= {"float", "int", "seed"}:
            kw["type"] = _number
        elif kinds == {"output"}:  # a file to write: checked before the solve
            kw["type"] = output_file()
        g.add_argument(flag, metavar=name.upper(), **kw)
    physical.add_cli_arguments(p)
    p.set_defaults(_defaults={a.dest: a.default for a in p._actions})
    o = p.add_argument_group("output")
    o.add_argument("--format", choices=("csv", "json", "netcdf"), default=None,
                   help="csv: one row per theta at full precision; json: columns and metadata; "
                        "netcdf: a netCDF file with CF units and long names (needs -o) "
                        "(default: netcdf for -o FILE.nc, else csv)")
    o.add_argument("-o", "--output", metavar="FILE", default=None, type=output_file(stdout=True),
                   help="write to FILE (atomically) instead of stdout")
    o.add_argument("--target-s", type=float, default=0.99, metavar="S",
                   help="mixing effectiveness S that defines the mixing time of the json "
                        "metadata (found by root finding on the solver, as in granmix map)")
    add_strict_argument(o, "the output is")
    return p



def output_format(args) -> str:
    """--format, or netcdf for an output file ending in .nc (never CSV in a .nc file)."""
    to_file = args.output is not None and str(args.output) != "-"
    fmt = args.format or ("netcdf" if to_file and str(args.output).lower().endswith(".nc")
                          else "csv")
    if fmt == "netcdf" and not to_file:
        raise ParameterError("--format netcdf writes a file: give -o FILE.nc")
    return fmt


def run(args) -> int:
    options = {key[len("opt_"):]: value for key, value in vars(args).items()
               if key.startswith("opt_") and value is not None}
    fmt = output_format(args)
    if args.physical:
        result, columns = physical.solve_from_cli_args(args, options, warn)
    else:
        physical.refuse_si_without_physical(args)
        model = model_from_args(args)
        theta = theta_from_args(args, model=model)
        result = solve(model, theta, method=args.method, **options)
        columns = result.columns()
    if result.status == "failed":
        raise GranmixError(result.message)
    if fmt == "netcdf":
        result.to_netcdf(args.output)
        report_limits(result)
        return exit_status(result, args.strict)
    if fmt == "csv":
        text = io.table_to_csv(columns, missing="")  # never nan or inf: an empty field
    else:
        metadata = result.metadata(json_safe=True)
        if not args.physical:
            from ..solvers.batch import cli_measures

            metadata.update(cli_measures(model, theta, result, args.target_s, options))
        text = io.to_json({"metadata": metadata, "columns": columns})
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
    if result.validity_horizon is not None and result.theta[-1] > result.validity_horizon:
        warn(f"validity horizon at theta = {result.validity_horizon:.6g}: the mean cluster "
             "size Cavg falls below one particle there, and later rows describe clusters "
             "lighter than one particle")
