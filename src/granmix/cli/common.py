"""Options shared by several sub-commands: the model's parameters and the θ grid."""

from __future__ import annotations

import sys

from ..errors import ParameterError
from ..kernels import KERNELS
from ..model import PROCESSES, MixingModel


def add_model_arguments(parser, *, exponents: bool = True) -> None:
    """The dimensionless parameters of :class:`~granmix.model.MixingModel` as options."""
    g = parser.add_argument_group("model (dimensionless, Eq. 22)")
    if exponents:
        g.add_argument("--nu", type=float, default=0.0,
                       help="mass exponent of the breakage rate, k_b ∝ x^nu (>= 0)")
        g.add_argument("--lam", type=float, default=0.0,
                       help="mass exponent of attachment/detachment, k_d ∝ x^lam (>= 0; "
                            "2/3 = detachment at the cluster surface)")
    g.add_argument("--alpha", type=float, default=10.0,
                   help="aggregation rate relative to detachment, alpha = k_a/(kappa_g x_m^lam)")
    g.add_argument("--beta", type=float, default=0.05,
                   help="breakage rate relative to detachment, beta = kappa_b x_m^(nu-lam)/kappa_d")
    g.add_argument("--daughters", "-N", type=int, default=2, metavar="N",
                   help="fragments per breakage event (integer >= 2)")
    g.add_argument("--kernel", choices=KERNELS, default="product",
                   help="fragmentation kernel: power-law product (Eq. 5a), power-law sum "
                        "(Eq. 5b), random-binary (N=2, q=1) or equal (N equal fragments)")
    g.add_argument("--q", type=float, default=1.0,
                   help="kernel shape q > 0 (larger q: more equal fragments)")
    g.add_argument("--c00", type=float, default=1e-4,
                   help="initial scaled cluster number C0_0 = 1/(particles per lump "
                        "relative to m_f)")
    g.add_argument("--c10", type=float, default=1.0,
                   help="initial scaled cluster mass C1_0 (1 in the paper)")
    for p in PROCESSES:
        g.add_argument(f"--no-{p}", dest=f"no_{p}", action="store_true",
                       help=f"switch {p} off (for benchmarks)")


def model_from_args(args, **overrides) -> MixingModel:
    """Build the validated model from parsed options."""
    kw = dict(alpha=args.alpha, beta=args.beta, daughters=args.daughters, kernel=args.kernel,
              q=args.q, c00=args.c00, c10=args.c10)
    if hasattr(args, "nu"):
        kw.update(nu=args.nu, lam=args.lam)
    for p in PROCESSES:
        kw[p] = not getattr(args, f"no_{p}", False)
    if args.kernel in ("random-binary", "equal") and args.q == 1.0:
        kw.pop("q")
    kw.update(overrides)
    return MixingModel(**kw)


def add_theta_arguments(parser, *, default_max: float | None = None) -> None:
    """The θ grid: an explicit list, or --theta-max/--points [--log [--theta-min]]."""
    g = parser.add_argument_group("time grid (dimensionless theta = t kappa_d x_m^lam)")
    g.add_argument("--theta", metavar="T1,T2,...",
                   help="explicit comma-separated, increasing list of theta values")
    g.add_argument("--theta-max", type=float, default=default_max,
                   help="last theta of a generated grid")
    g.add_argument("--points", type=int, default=101,
                   help="number of grid points (with --log: besides theta = 0)")
    g.add_argument("--log", action="store_true",
                   help="geometric grid from --theta-min to --theta-max, plus theta = 0")
    g.add_argument("--theta-min", type=float, default=None,
                   help="first positive theta of a --log grid (default: a hundredth of the "
                        "fastest initial time scale of the model, at most 1e-4 x theta-max)")


def theta_from_args(args, model: MixingModel | None = None):
    """The θ grid of the parsed options (a ``--log`` grid's default start from ``model``)."""
    from ..solvers import theta_grid

    if args.theta is not None:
        if args.theta_max is not None and args.theta_max != getattr(args, "_theta_default", None):
            raise ParameterError("give either --theta or --theta-max, not both")
        try:
            return [float(v) for v in args.theta.split(",") if v.strip()]
        except ValueError:
            raise ParameterError(f"--theta must be comma-separated numbers, got {args.theta!r}") \
                from None
    if args.theta_max is None:
        raise ParameterError("give --theta T1,T2,... or --theta-max T")
    return theta_grid(args.theta_max, args.points, log=args.log, theta_min=args.theta_min,
                      model=model)


def warn(message: str) -> None:
    """One warning line on stderr."""
    print(f"granmix: warning: {message}", file=sys.stderr)
