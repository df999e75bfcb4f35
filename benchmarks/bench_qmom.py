"""Speed of the quadrature method of moments (method "qmom") and its convergence study.

Target (issue 4): one solve of a fractional case to θ = 1e4 or its horizon in under 100 ms,
not counting the K + 1 error estimate, i.e. as fast as the integer cases. The baseline,
measured in the same process, is the moment-ODE solver (method "moments") on the integer
case ν = 0, λ = 1 with the same grid.

Run: ``.venv/bin/python benchmarks/run_all.py qmom``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

import granmix
from granmix.model import MixingModel

GRID = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 100)])
REPEATS = 7


def _median_ms(fn, repeats=REPEATS) -> float:
    fn()  # warm-up: numba's cached machine code is loaded on first call
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def timings() -> list[tuple[str, float, str]]:
    """(label, median ms, note) rows."""
    rows = []
    integer = MixingModel(nu=0.0, lam=1.0)
    base = _median_ms(lambda: granmix.solve(integer, GRID, method="moments"))
    rows.append(("baseline: moments, ν=0, λ=1", base, "integer case, LSODA rtol 1e-12"))
    r = granmix.solve(integer, GRID, method="qmom", error_estimate=False)
    rows.append(("qmom K=4, ν=0, λ=1 (no error estimate)",
                 _median_ms(lambda: granmix.solve(integer, GRID, method="qmom",
                                                  error_estimate=False)),
                 f"stops at θ={r.stopped_at:.4g} ({r.status.split(':')[1].strip()})"))
    frac = MixingModel(nu=0.5, lam=2 / 3)
    r = granmix.solve(frac, GRID, method="qmom", error_estimate=False)
    rows.append(("**qmom K=4, ν=0.5, λ=2/3 (default case, no error estimate)**",
                 _median_ms(lambda: granmix.solve(frac, GRID, method="qmom",
                                                  error_estimate=False)),
                 f"stops at θ={r.stopped_at:.4g}; {r.counters['steps']} steps, "
                 f"{r.counters['nfev']} RHS calls"))
    rows.append(("qmom K=4, ν=0.5, λ=2/3 with K+1 error estimate (default options)",
                 _median_ms(lambda: granmix.solve(frac, GRID, method="qmom")),
                 "two solves (K=4 and K=5)"))
    for k in (1, 2, 3, 5, 6):
        rows.append((f"qmom K={k}, ν=0.5, λ=2/3 (no error estimate)",
                     _median_ms(lambda k=k: granmix.solve(frac, GRID, method="qmom", nodes=k,
                                                          error_estimate=False), repeats=5),
                     ""))
    for nu in (0.0, 1 / 3, 2 / 3, 1.0):
        m = MixingModel(nu=nu, lam=2 / 3)
        rows.append((f"qmom K=4, ν={nu:.3g}, λ=2/3 (Fig. 2 base, β=0.05)",
                     _median_ms(lambda m=m: granmix.solve(m, GRID, method="qmom",
                                                          error_estimate=False), repeats=5),
                     ""))
    return rows


def main() -> str:
    from granmix.studies.qmom_convergence import main as study

    rows = timings()
    base = rows[0][1]
    lines = ["## Quadrature method of moments (qmom)", "",
             "Command: `.venv/bin/python benchmarks/run_all.py qmom`. Grid: θ = 0 and 100 "
             "log-spaced points in [1e-3, 1e4]; each solve runs to θ = 1e4 or its horizon. "
             f"Medians of {REPEATS} (or 5) runs after a warm-up call.", "",
             "| solve | median ms | × baseline | note |", "|---|---|---|---|"]
    for label, ms, note in rows:
        lines.append(f"| {label} | {ms:.1f} | {ms / base:.2f} | {note} |")
    lines += ["", "### Convergence in the node count K", "", study()]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
