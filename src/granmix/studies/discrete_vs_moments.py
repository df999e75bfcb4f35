r"""Where the particle-resolved (discrete) model and the moment equations part.

For the four integer cases ν, λ ∈ {0, 1} of Table 1 at the paper's base parameters
(α = 10, β = 0.05, N = 2, random binary breakage, :math:`C^{(1)}_0 = 1`) and initial cluster
sizes :math:`C^{avg}_0 = 10^2, 10^3, 10^4`, this solves the integer-size population balance
(:mod:`granmix.solvers.discrete`, sectional mode) and the moment ODEs (Eqs. 23-27) and reports

* the early agreement: the largest relative difference of :math:`C^{(0)}` and
  :math:`C^{(1)}` while each initial cluster has broken at most 0.1 times on average,
  :math:`\theta\beta (C^{avg}_0)^\nu \le 0.1`. It falls as :math:`1/C^{avg}_0`;
* the parting time: the first θ where the cluster numbers differ by 1 % (and by a factor 2),
  with both models' mean cluster size there, and the moment model's validity horizon
  (:math:`C^{avg} < 1`);
* why they part. On the same (discrete) state the two models' :math:`dC^{(0)}/d\theta`
  differ by exactly two terms, reported as shares of the difference at the parting time:

  - *breakage*: a break of i particles adds :math:`\sum_{j\ge2}p_j(i) - 1` clusters, not
    N − 1, since parts that are empty or hold a single particle are not clusters; the
    deficit :math:`\beta\sum_i i^\nu (p_0(i) + p_1(i))\,C_i` (for random binary breakage
    :math:`p_0 + p_1 = 4/(i+1)`) is large for small clusters, which random breakage keeps
    producing (its fragments are uniform in size);
  - *dissolution*: a cluster of two particles that loses one is gone (rate
    :math:`2^\lambda C_2`), while detachment never changes the continuous model's cluster
    number. At λ = 0 a pair dissolves as fast as a large cluster loses one particle.

Run ``python -m granmix.studies.discrete_vs_moments [--figure FILE.png]`` for the table (and
figure); ``--help`` lists the options (cases, sizes, θ grid).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..model import MixingModel
from ..solvers import solve
from ..solvers.discrete import SizeGrid, fragment_operator

CASES = ((0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0))
CAVG0 = (1e2, 1e3, 1e4)
#: Relative difference of C0 that counts as "parted".
PARTING = 0.01


def base_model(nu: float, lam: float, cavg0: float) -> MixingModel:
    """The paper's base case (α = 10, β = 0.05, N = 2, q = 1) with C1_0 = 1, C0_0 = 1/cavg0."""
    return MixingModel(alpha=10.0, beta=0.05, daughters=2, nu=nu, lam=lam, kernel="product",
                       q=1.0, c00=1.0 / cavg0, c10=1.0)


def _first_crossing(theta, y, level):
    """First θ where y >= level, interpolated in log θ; None if never."""
    hit = np.nonzero(y >= level)[0]
    if hit.size == 0:
        return None
    k = int(hit[0])
    if k == 0 or theta[k - 1] <= 0:
        return float(theta[k])
    w = (level - y[k - 1]) / (y[k] - y[k - 1])
    return float(np.exp(np.log(theta[k - 1]) + w * (np.log(theta[k]) - np.log(theta[k - 1]))))


def _at(theta, y, t):
    """y at θ = t, interpolated linearly in log θ between the neighbouring grid points."""
    k = int(np.searchsorted(theta, t))
    if k == 0 or theta[k] == t or theta[k - 1] <= 0:
        return float(y[k])
    w = (np.log(t) - np.log(theta[k - 1])) / (np.log(theta[k]) - np.log(theta[k - 1]))
    return float(y[k - 1] + w * (y[k] - y[k - 1]))


def cluster_number_deficit(result) -> tuple[np.ndarray, np.ndarray]:
    """The two terms by which the discrete dC0/dθ falls short of the moment model's (Eq. 23)
    on the discrete state: (breakage into empty/single parts, dissolution of pairs)."""
    m = result.model
    dist = result.distribution
    sizes = dist["size"].values.astype(np.int64)
    grid = SizeGrid(sizes, int(dist.attrs["exact_classes"]))
    C = dist.values
    x = sizes.astype(float)
    if m.breakage and m.beta > 0:
        F, _ = fragment_operator(grid, m)
        not_clusters = m.daughters - F.sum(axis=0)  # p0 + p1 per break at each pivot
        breakage = C @ (m.beta * x ** m.nu * not_clusters)
    else:
        breakage = np.zeros(C.shape[0])
    dissolution = (2.0 ** m.lam) * C[:, 0] if m.detachment else np.zeros(C.shape[0])
    return breakage, dissolution


def compare(nu: float, lam: float, cavg0: float, theta_max: float = 1e4,
            points: int = 121) -> dict:
    """Solve one case with both models; the curves and the measures of the module docstring."""
    model = base_model(nu, lam, cavg0)
    theta = np.concatenate([[0.0], np.geomspace(1e-3 / (model.beta * cavg0 ** nu), theta_max,
                                                points)])
    t0 = time.perf_counter()
    disc = solve(model, theta, method="discrete")
    seconds = time.perf_counter() - t0
    mom = solve(model, theta, method="moments")
    # the discrete run omits the rows past its decay floor (1e-30 C0_0): compare the rest
    n = min(disc.theta.size, mom.theta.size)
    theta = theta[:n]
    disc_c, mom_c = ({k: getattr(r, k)[:n] for k in ("C0", "C1", "Cavg")} for r in (disc, mom))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel0 = np.abs(disc_c["C0"] / mom_c["C0"] - 1.0)
        rel1 = np.abs(disc_c["C1"] / mom_c["C1"] - 1.0)
        ratio = np.where(disc_c["C0"] > 0, mom_c["C0"] / disc_c["C0"], np.inf)
    early = theta * model.beta * cavg0 ** nu <= 0.1
    parting = _first_crossing(theta, rel0, PARTING)
    factor2 = _first_crossing(theta, ratio, 2.0)
    brk, dis = (v[:n] for v in cluster_number_deficit(disc))
    out = {"nu": nu, "lam": lam, "cavg0": cavg0, "theta": theta, "seconds": seconds,
           "discrete": disc_c, "moments": mom_c,
           "early_difference": float(max(rel0[early].max(), rel1[early].max())),
           "parting_theta": parting, "factor2_theta": factor2,
           "moment_horizon": mom.horizon, "classes": disc.counters["classes"]}
    # every measure at the interpolated crossing, not at the next grid point
    if parting is not None:
        b, d = _at(theta, brk, parting), _at(theta, dis, parting)
        out.update(cavg_discrete=_at(theta, disc_c["Cavg"], parting),
                   cavg_moments=_at(theta, mom_c["Cavg"], parting),
                   share_breakage=b / (b + d) if b + d > 0 else 0.0,
                   share_dissolution=d / (b + d) if b + d > 0 else 0.0)
    if factor2 is not None:
        out.update(cavg_moments_factor2=_at(theta, mom_c["Cavg"], factor2),
                   cavg_discrete_factor2=_at(theta, disc_c["Cavg"], factor2))
    out["discrete_plateau"] = float(disc_c["Cavg"][-1])
    out["error_estimate"] = disc.counters["error_estimate"]
    return out


def run(cases=CASES, cavg0s=CAVG0, progress: bool = False, **kw) -> list[dict]:
    """:func:`compare` for every case and initial cluster size (a tqdm bar on request)."""
    jobs = [(nu, lam, c) for nu, lam in cases for c in cavg0s]
    if progress:
        from tqdm import tqdm

        jobs = tqdm(jobs, desc="discrete vs moments", unit="case", disable=None)
    return [compare(nu, lam, c, **kw) for nu, lam, c in jobs]


def table(rows: list[dict]) -> str:
    """The study as a Markdown table."""
    def f(v, fmt=".3g"):
        return "-" if v is None else format(v, fmt)

    lines = ["| ν | λ | C^avg_0 | early diff. | θ parting (1 % in C0) | C^avg there, "
             "discrete / moments | θ where C0 halves vs moments | C^avg there, discrete / "
             "moments | moment horizon | share of the C0 deficit: breakage / dissolution | "
             "discrete C^avg at the last θ | classes | s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['nu']:g} | {r['lam']:g} | {r['cavg0']:.0e} | {r['early_difference']:.1e} | "
            f"{f(r['parting_theta'])} | {f(r.get('cavg_discrete'), '.1f')} / "
            f"{f(r.get('cavg_moments'), '.1f')} | {f(r['factor2_theta'])} | "
            f"{f(r.get('cavg_discrete_factor2'), '.1f')} / "
            f"{f(r.get('cavg_moments_factor2'), '.1f')} | "
            f"{f(r['moment_horizon'])} | {f(r.get('share_breakage'), '.2f')} / "
            f"{f(r.get('share_dissolution'), '.2f')} | {f(r.get('discrete_plateau'), '.4g')} | "
            f"{r['classes']} | {r['seconds']:.1f} |")
    return "\n".join(lines)


def _case(text: str) -> tuple[float, float]:
    try:
        nu, lam = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"a case is NU,LAM, got {text!r}") from None
    return nu, lam


def build_parser() -> argparse.ArgumentParser:
    """The study's command line (``python -m granmix.studies.discrete_vs_moments``)."""
    p = argparse.ArgumentParser(
        prog="python -m granmix.studies.discrete_vs_moments",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Where the particle-resolved (discrete) model and the moment equations "
                    "part, for the paper's base case (alpha = 10, beta = 0.05, N = 2): a "
                    "Markdown table on stdout, a progress bar on stderr.")
    p.add_argument("--case", dest="cases", type=_case, action="append", metavar="NU,LAM",
                   help="a case to run (repeatable; default: the four integer cases)")
    p.add_argument("--cavg0", type=float, action="append", metavar="SIZE",
                   help="initial cluster size C^avg_0 (repeatable; default: 1e2, 1e3, 1e4)")
    p.add_argument("--theta-max", type=float, default=1e4, help="last theta")
    p.add_argument("--points", type=int, default=121, help="theta points (geometric)")
    p.add_argument("--figure", metavar="FILE.png", default=None,
                   help="also draw the curves of every case to this file")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    rows = run(cases=args.cases or CASES, cavg0s=args.cavg0 or CAVG0, progress=True,
               theta_max=args.theta_max, points=args.points)
    print(table(rows))
    if args.figure:
        from ..plotting.distribution import plot_discrete_vs_moments

        plot_discrete_vs_moments(rows, path=args.figure)
        print(f"figure written to {args.figure}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
