"""``granmix fit``: fit the model to a measured mixing curve and rank the rate laws."""

from __future__ import annotations

import sys

from .common import FIGURE_EXTENSIONS, add_solver_options, output_file

DESCRIPTION = """\
Fit the cluster-kinetics model of McCoy & Madras (2005) to a measured mixing curve and
tell which mass dependence of the rates fits (the paper's Table 1 cases by default).

For each candidate nu:lam it fits the time scale tau (t = t0 + tau * theta), alpha,
beta_eff = (N-1) beta and the onset t0, with C0_0 fixed from --c00, --lump-size or the
metadata of `granmix particles` (or fitted with --fit-c00). It ranks the candidates by AIC,
with AIC weights, in one table with the exponential mixing curve
M(t) = 1 - (1 - M0) exp(-k t) and its delayed form, and prints estimates with standard
errors and 95 % intervals (profile likelihood for tau and t0), chi2/dof with its p-value,
the residuals' lag-1 correlation and runs test, what the data cannot identify, the tail
slope of the data above their noise against Table 1, and one verdict line: does the best
candidate describe the data within their noise?

DATA.csv has a header row; '#' lines are comments; extra columns are ignored, so the
output of `granmix particles` works directly. Quantities (one column each, named like the
quantity, or QUANTITY=COLUMN):
  S          mixing effectiveness (0 -> 1)
  intensity  intensity of segregation 1 - S
  scale      normalized scale of segregation Cavg/Cavg_0 (1 -> 0)
  clusters   scaled cluster number C0 (tracer clusters per tracer particle)
Quantities measured on the same run are fitted jointly (--quantity S,scale). Each is
fitted in its own space with its standard deviation: the sigma_<column> columns when the
file has them (granmix particles writes them), or --sigma-column; without any, one noise
level per quantity is estimated from the residuals and no goodness-of-fit test is possible.
S slightly above 1 is noise around full mixing and is fitted as such. S outside
[-0.2, 1.2] (by more than 5 sigma), NaN and negative times are refused.
--objective log keeps the earlier log-space fit (curves over many decades), where S above
1 is censored.

examples:
  granmix fit series.csv                      # output of granmix particles: no option
  granmix fit series.csv --quantity S,scale --json fit.json --plot fit.png
  granmix fit curve.csv --lump-size 1000 --onset 0
  granmix fit curve.csv --sigma-column dS --cases 0:0,0:1,0.5:0.667
  granmix fit series.csv --cases 1:0,d1:0      # moment and discrete model, same (nu, lam)
  granmix fit A1.csv A2.csv A3.csv --cases 0:0,1:0   # replicates, fitted jointly
"""



def add_data_options(p):
    """The options that read a measured series (shared by ``granmix fit`` and ``compare``)."""
    from ..fit.data import OBJECTIVES

    g = p.add_argument_group("data")
    g.add_argument("--quantity", default="S", metavar="Q[,Q...]",
                   help="measured quantities, comma-separated, from S, intensity, scale, "
                        "clusters; Q=COLUMN reads Q from another column")
    g.add_argument("--time-column", default="t", metavar="NAME",
                   help="name of the time column (any unit; tau is in the same unit)")
    g.add_argument("--sigma-column", default=None, metavar="NAME[,NAME...]",
                   help="absolute standard deviation of each measured value: one column per "
                        "quantity, in the order of --quantity (default: the columns "
                        "sigma_<column> if the file has them, else each quantity's noise "
                        "level is estimated from the residuals)")
    g.add_argument("--objective", choices=OBJECTIVES, default="linear",
                   help="linear: Gaussian in each quantity's own space with its sigma; log: "
                        "the earlier log-space fit, for curves over many decades")
    return g

def add_parser(sub):
    from . import HelpFormatter

    p = sub.add_parser("fit", formatter_class=HelpFormatter, description=DESCRIPTION,
                       help="fit measured mixing curves and rank the rate laws (nu, lam)")
    p.add_argument("data", metavar="DATA.csv", nargs="+",
                   help="CSV file with the measured series; several files are replicate runs "
                        "of one condition, fitted jointly (shared tau, alpha, beta_eff; an "
                        "onset and a lump size per series), with the noise estimated from "
                        "their scatter beside the sigma columns'")
    add_data_options(p)
    m = p.add_argument_group("model")
    m.add_argument("--cases", default=None, metavar="[m|d]NU:LAM[,...]",
                   help="candidate exponents nu:lam (breakage ~ x^nu, attachment/detachment "
                        "~ x^lam) with a model prefix: m (or none) the moment model, whose "
                        "fractional cases use the QMOM solver; d the discrete integer-size "
                        "model at the data's lump (--lump-size or the metadata), e.g. "
                        "0:1,d0:1,d0.5:0.667 [default: the four integer cases 0:0,0:1,1:0,1:1 "
                        "of both models for a series of granmix particles, of the moment "
                        "model otherwise]")
    c = m.add_mutually_exclusive_group()
    c.add_argument("--c00", type=float, default=None,
                   help="initial scaled cluster number C0_0 = 1/(tracer particles in the "
                        "initial lump) [default: 1/lump_size from the metadata of granmix "
                        "particles, else 1e-4, the paper's value, with a warning]")
    c.add_argument("--lump-size", type=float, default=None, metavar="PARTICLES",
                   help="tracer particles in the initial lump (sets C0_0 = 1/PARTICLES)")
    m.add_argument("--fit-c00", action="store_true",
                   help="fit C0_0 too, starting from the --c00/--lump-size value; from S "
                        "and scale alone every integer case is then exactly degenerate (a "
                        "one-parameter family of equal fits), which the report names with "
                        "the combinations that stay identified")
    m.add_argument("--onset", default=None, metavar="fit|0|SECONDS",
                   help="delay t0 before the model starts (t = t0 + tau theta), for the time "
                        "the lump takes to reach the active layer: fit it, 0 (none) or a "
                        "fixed time in the unit of t [default: fit for a series of granmix "
                        "particles (it has metadata), 0 otherwise]")
    m.add_argument("--rtol", type=float, default=1e-9,
                   help="tolerance of the moment ODEs / QMOM during the fit")
    from ..fit import OPTION_METHODS

    add_solver_options(m, OPTION_METHODS, applies=" of each candidate's method (closed forms "
                       "for nu = 0, moment ODEs, QMOM for fractional exponents; the discrete "
                       "solver's grid and integration for d cases)")
    o = p.add_argument_group("output")
    o.add_argument("--json", metavar="FILE", default=None, type=output_file(),
                   help="write everything (best, indistinguishable, cases, baseline, "
                        "predictions, residuals) as JSON, atomically")
    o.add_argument("--plot", metavar="FILE", default=None,
                   type=output_file(*FIGURE_EXTENSIONS),
                   help="figure of data, fits and residuals (format from the extension: "
                        ".png, .pdf, .svg)")
    o.add_argument("--quiet", action="store_true", help="do not print the table")
    return p


def data_keywords(args) -> dict:
    """The keywords that fit, replicate fits and compare all take from the data and model
    options (:func:`add_data_options` and the model group)."""
    return dict(quantity=args.quantity, time_column=args.time_column,
                sigma_columns=args.sigma_column, cases=args.cases, c00=args.c00,
                lump_size=args.lump_size, onset=args.onset, objective=args.objective,
                rtol=args.rtol, json_path=args.json)


def run(args) -> int:
    from ..fit import OPTION_METHODS
    from ..fit import run as fit_run
    from .common import solver_options_from_args

    if len(args.data) > 1:
        return _run_replicates(args)
    report = fit_run(args.data[0], fit_c00=args.fit_c00, plot_path=args.plot,
                     options=solver_options_from_args(args, OPTION_METHODS),
                     **data_keywords(args))
    return _show(report, args.quiet)


def _run_replicates(args) -> int:
    from ..errors import ParameterError
    from ..fit import OPTION_METHODS
    from ..fit.replicates import run as replicates_run
    from .common import solver_options_from_args

    if args.plot is not None or args.fit_c00:
        raise ParameterError("--plot and --fit-c00 take one series; for replicates use "
                             "granmix compare's figure")
    report = replicates_run(args.data, options=solver_options_from_args(args, OPTION_METHODS),
                            **data_keywords(args))
    return _show(report, args.quiet)


def _show(report, quiet: bool) -> int:
    """The report's warnings on stderr, then its table on stdout unless ``quiet``."""
    from .common import warn

    for w in report.user_warnings:
        warn(w)
    if not quiet:
        sys.stdout.write(report.to_text())
    return 0
