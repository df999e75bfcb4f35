"""``granmix compare``: do two conditions mix at different rates? Replicates of each, fitted."""

from __future__ import annotations

from .common import FIGURE_EXTENSIONS, output_file

DESCRIPTION = """\
Compare two conditions (e.g. a cohesive and a dry drum), each given as one or more
replicate series of `granmix particles`: does the same rate law with the same rates
describe both, and if not, by how much do they differ?

Each group is fitted with the candidates (jointly over its replicates: shared tau, alpha,
beta_eff, an onset and a lump size per series; by default the four integer moment cases,
then the discrete case of the best one's nu, lam). The rate law of lowest
AIC summed over the groups is then fitted to all series with shared rates, and a test of
"same rates" gives p_same. Where the series carry sigma columns and the lump size is known
(their metadata, or --lump-size), it uses the finite batch's own kinetic covariance: 2000
kmc runs of the lump at the shared-rates fit say how much one run scatters and how long
that lasts; generalised least squares in that covariance (plus the columns' noise) fits
shared rates, each group's and each series', the replicates' scatter checking the model's
(a scale on the test where they scatter more), and the same with tau alone free to differ
("same tau alone?"); it needs fixed onsets (--onset).
Beside it, or where it cannot run, the replicates as the unit: the groups' delta chi2
against the within-group delta chi2 (joint fit against each series alone), an F test whose
degrees of freedom carry the Greenhouse-Geisser sphericity correction, with sigma the
replicates' scatter pooled over both groups (one value per quantity, at least the sigma
columns). Without replicates it is the points' test (its chi2 scaled by the fit's
covariance scale). It prints the ratios of tau, alpha and beta_eff
(first group over second) with 95 % intervals, and the model-free mixing times t50 and t90
(S reaches 0.5 and 0.9) of each group and their difference; with replicates these
intervals come from the scatter between the replicates (t intervals), with one series from
a bootstrap of its points. Warnings (unidentified parameters, fits outside
their noise, mixing times beyond the data) go to stderr and the JSON; a line per stage
shows progress on a terminal.

examples:
  granmix compare --group cohesive A1.csv A2.csv A3.csv --group dry B1.csv B2.csv B3.csv
  granmix compare --group wet W*.csv --group dry D*.csv --cases 0:0,1:0 --json cmp.json \\
      --plot cmp.png
"""


def add_parser(sub):
    from . import HelpFormatter
    from .fit import add_data_options

    p = sub.add_parser("compare", formatter_class=HelpFormatter, description=DESCRIPTION,
                       help="compare two conditions' replicate series: same rates?")
    p.add_argument("--group", nargs="+", action="append", required=True,
                   metavar=("NAME", "FILE"),
                   help="a condition: its name, then its series (CSV files of granmix "
                        "particles); give --group twice")
    add_data_options(p)
    m = p.add_argument_group("model")
    m.add_argument("--cases", default=None, metavar="[m|d]NU:LAM[,...]",
                   help="candidates, as for granmix fit (m or none: the moment model; d: "
                        "the discrete model); exactly these are fitted [default: the four "
                        "integer moment cases, then, for series of granmix particles, the "
                        "discrete case at the (nu, lam) of the best of them, warm-started; "
                        "give all eight to rank every discrete case, at about four times "
                        "the CPU]")
    c = m.add_mutually_exclusive_group()
    c.add_argument("--c00", type=float, default=None,
                   help="C0_0 for every series [default: each series' lump from its "
                        "metadata]")
    c.add_argument("--lump-size", type=float, default=None, metavar="PARTICLES",
                   help="tracer particles in the initial lump, for every series")
    m.add_argument("--onset", default=None, metavar="fit|0|SECONDS",
                   help="delay t0 before the model starts, one per series [default: fit "
                        "for series of granmix particles, 0 otherwise]")
    m.add_argument("--rtol", type=float, default=1e-9,
                   help="tolerance of the moment ODEs / QMOM during the fits")
    m.add_argument("--bootstrap", type=int, default=400, metavar="N",
                   help="bootstrap resamples of the mixing times t50 and t90 (their "
                        "intervals for a group of one series; the bootstrap is kept in the "
                        "JSON for groups of replicates, whose intervals are t intervals)")
    m.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    m.add_argument("--noise", choices=("replicates", "columns"), default="replicates",
                   help="sigma of the fits and the test: replicates = the scatter between "
                        "each group's replicates (aligned on their onsets), pooled over all "
                        "times and both groups into one value per quantity, at least the "
                        "sigma columns, where every group has two or more series (else the "
                        "columns, said so); columns = the "
                        "sigma_* columns alone (one configuration's sampling noise, which "
                        "understates the run-to-run scatter)")
    o = p.add_argument_group("output")
    o.add_argument("--json", metavar="FILE", default=None, type=output_file(),
                   help="write p_same, ratios, mixing_times and each group's fit as JSON")
    o.add_argument("--plot", metavar="FILE", default=None,
                   type=output_file(*FIGURE_EXTENSIONS),
                   help="figure: both groups' curves with their fits, and the parameters' "
                        "95 %% intervals side by side")
    o.add_argument("--quiet", action="store_true", help="do not print the table")
    return p


def run(args) -> int:
    from ..errors import ParameterError
    from ..fit.compare import run as compare_run
    from .fit import _show, data_keywords

    if args.bootstrap < 20:
        raise ParameterError(f"--bootstrap must be at least 20, got {args.bootstrap}")
    report = compare_run([(g[0], g[1:]) for g in args.group], n_boot=args.bootstrap,
                         seed=args.seed, noise=args.noise, plot_path=args.plot,
                         **data_keywords(args))
    return _show(report, args.quiet)
