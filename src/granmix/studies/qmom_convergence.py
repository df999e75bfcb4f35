r"""Convergence of the quadrature method of moments in the node count K.

For the case the paper could not solve, λ = 2/3, and ν ∈ {0, 1/3, 2/3, 1}, this solves the
Figure 2 families of McCoy & Madras (2005) (α = 10, N = 2, random binary breakage,
:math:`C^{(0)}_0 = 10^{-4}`, β from the caption) with K = 1 .. K_max nodes and reports

* the horizon: the θ where the solve stopped (mean cluster size below one particle, or
  moments no longer realizable) and which limit it was;
* the relative change of :math:`C^{(1)}` and :math:`C^{avg}` from K to K + 1 at fixed probe
  times inside every run's horizon (the error estimate each result carries);
* the wall time of one solve (no error estimate).

The default node count of :class:`~granmix.solvers.qmom.QMOMSolver` (K = 4) is the smallest
K whose change to K + 1 stays below 5 % for both :math:`C^{(1)}` and :math:`C^{avg}` on every
family at the probe times (measured: 2.7 % and 4.9 %), with one solve well under 100 ms.
Larger K converge further, but only algebraically (:math:`\xi^{2/3}` is not smooth at
ξ = 0, where the continuous model keeps clusters lighter than one particle) and cost more.
From K = 7 the Hankel inversion of these moment sets loses too many digits in double
precision: the solves crawl into the work limit or lose realizability early, so the study
stops at K = 6.

Run ``python -m granmix.studies.qmom_convergence`` to print the tables.
"""

from __future__ import annotations

import time

import numpy as np

from ..model import MixingModel
from ..result import Status
from ..solvers import solve

#: The ν values of the study (λ = 2/3).
NUS = (0.0, 1 / 3, 2 / 3, 1.0)
#: β values taken from the caption of Figure 2 (its smallest, base and largest).
BETAS = (0.01, 0.05, 0.25)
#: Probe times as fractions of the smallest horizon over K (so every run covers them).
PROBE_FRACTIONS = (0.1, 0.5)


def family_model(nu: float, beta: float, lam: float = 2 / 3) -> MixingModel:
    """A Figure 2 family member with exponents ν, λ: α = 10, N = 2, q = 1, C0_0 = 1e-4."""
    return MixingModel(alpha=10.0, beta=beta, daughters=2, nu=nu, lam=lam, kernel="product",
                       q=1.0, c00=1e-4, c10=1.0)


def run_family(nu: float, beta: float, nodes=range(1, 7), theta_max: float = 1e4,
               points: int = 121, lam: float = 2 / 3) -> list[dict]:
    """Solve one family member for each K; one row per K with horizon, probes and time."""
    theta = np.concatenate([[0.0], np.geomspace(1e-2, theta_max, points)])
    model = family_model(nu, beta, lam)
    runs = {}
    for k in nodes:
        t0 = time.perf_counter()
        res = solve(model, theta, method="qmom", nodes=k, error_estimate=False)
        runs[k] = (res, time.perf_counter() - t0)
    stop = min((r.stopped_at if r.stopped_at is not None else theta_max) for r, _ in
               runs.values())
    probes = [f * stop for f in PROBE_FRACTIONS]
    rows = []
    ks = list(nodes)
    for i, k in enumerate(ks):
        res, dt = runs[k]
        row = {"nu": nu, "beta": beta, "K": k, "stop": res.stopped_at,
               "limit": _limit(res), "ms": 1e3 * dt, "probes": probes}
        if i + 1 < len(ks):
            nxt = runs[ks[i + 1]][0]
            row["dC1"] = max(_rel_change(res, nxt, "C1", p) for p in probes)
            row["dCavg"] = max(_rel_change(res, nxt, "Cavg", p) for p in probes)
        rows.append(row)
    return rows


def _limit(res) -> str:
    if res.stopped_at is None:
        return "none"
    return "Cavg<1" if res.status == Status.STOPPED_CAVG else "unrealizable"


def _rel_change(a, b, column: str, theta: float) -> float:
    """|a - b|/|b| of a column interpolated (in log θ, log value) at θ."""
    va = _at(a, column, theta)
    vb = _at(b, column, theta)
    return abs(va - vb) / abs(vb)


def _at(res, column, theta):
    t = res.theta[res.theta > 0]
    y = getattr(res, column)[res.theta > 0]
    if t.size < 2 or not t[0] <= theta <= t[-1]:
        raise ValueError(f"K = {res.settings['nodes']} does not reach the probe theta = {theta:g}")
    return float(np.exp(np.interp(np.log(theta), np.log(t), np.log(y))))


def convergence_study(nus=NUS, betas=BETAS, nodes=range(1, 7)) -> list[dict]:
    """All rows of :func:`run_family` over the ν and β of the study."""
    from tqdm import tqdm

    rows = []
    cases = [(nu, beta) for nu in nus for beta in betas]
    for nu, beta in tqdm(cases, desc="qmom convergence", unit="family", disable=None):
        rows.extend(run_family(nu, beta, nodes))
    return rows


def summary_table(rows: list[dict]) -> str:
    """Markdown: per K, the worst K→K+1 change over all families and the solve times."""
    ks = sorted({r["K"] for r in rows})
    lines = ["| K | max rel. change C1, K→K+1 | max rel. change Cavg, K→K+1 | "
             "horizon θ (median over families) | solve time ms (median / max) |",
             "|---|---|---|---|---|"]
    for k in ks:
        sel = [r for r in rows if r["K"] == k]
        dc1 = [r["dC1"] for r in sel if "dC1" in r]
        dca = [r["dCavg"] for r in sel if "dCavg" in r]
        stops = [r["stop"] for r in sel if r["stop"] is not None]
        ms = [r["ms"] for r in sel]
        lines.append(
            f"| {k} | {max(dc1):.2e} | {max(dca):.2e} | "
            f"{np.median(stops):.4g} ({len(stops)}/{len(sel)} stopped) | "
            f"{np.median(ms):.1f} / {max(ms):.1f} |" if dc1 else
            f"| {k} | – | – | {np.median(stops):.4g} ({len(stops)}/{len(sel)} stopped) | "
            f"{np.median(ms):.1f} / {max(ms):.1f} |")
    return "\n".join(lines)


def family_table(rows: list[dict], k: int = 4) -> str:
    """Markdown: per family at K = k, the horizon, which limit, and the K→K+1 changes."""
    lines = [f"| ν | β | horizon θ (K={k}) | limit | rel. change C1, K→K+1 | "
             "rel. change Cavg | probes θ |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["K"] != k:
            continue
        stop = "–" if r["stop"] is None else f"{r['stop']:.4g}"
        probes = ", ".join(f"{p:.3g}" for p in r["probes"])
        lines.append(f"| {r['nu']:.3g} | {r['beta']:g} | {stop} | {r['limit']} | "
                     f"{r.get('dC1', float('nan')):.2e} | {r.get('dCavg', float('nan')):.2e} "
                     f"| {probes} |")
    return "\n".join(lines)


def main() -> str:
    """Run the study and return both tables as Markdown."""
    rows = convergence_study()
    return ("λ = 2/3, Figure 2 families (α = 10, N = 2, random binary, C0_0 = 1e-4), "
            "θ up to 1e4.\n\n" + summary_table(rows) + "\n\n" + family_table(rows))


if __name__ == "__main__":
    print(main())
