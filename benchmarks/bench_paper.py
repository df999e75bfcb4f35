"""Benchmark of ``granmix paper`` (issue 3): the whole reproduction must stay under 60 s on
a 2-core machine.

Measured, as medians of repeats in one process: the pure ``run()`` (every figure family,
Table 1 and the claim checks), drawing and saving the figures (PNG + SVG), and the whole
``reproduce()`` into a temporary directory, which is what ``granmix paper`` runs. Wall and
CPU (process) times are both given: the machine is shared, so wall time carries the load.
Baseline, in the same process: one Table 1 column (ν = 1, λ = 0: one moment-ODE solve to
θ = 1e6 at the solver's default rtol, plus the three fits).

Run: ``.venv/bin/python benchmarks/run_all.py paper``.
"""

from __future__ import annotations

import os
import tempfile

from timing import median_time

REPEATS = 3


def _measure(fn, repeats=REPEATS, setup=None):
    t = median_time(fn, repeats, setup)
    return t.wall, t.cpu


def main() -> str:
    from granmix.paper import reproduce
    from granmix.paper.McCoy_Madras_2005 import claims, figures, simulation

    def clear():
        claims._transition_rows.cache_clear()
        claims._fig5_solutions.cache_clear()

    reproduce(tempfile.mkdtemp(), figures=("fig4",), claims=False, progress=False)  # warm-up
    base = _measure(lambda: simulation.measure_table1(1.0, 0.0), repeats=5)
    compute = _measure(simulation.run, setup=clear)
    result = simulation.run()
    with tempfile.TemporaryDirectory() as tmp:
        figs = _measure(lambda: figures.save_figures(result, tmp))
    with tempfile.TemporaryDirectory() as tmp:
        full = _measure(lambda: reproduce(tmp, progress=False), setup=clear)
    load = os.getloadavg()[0]
    rows = [("baseline: one Table 1 column (ν=1, λ=0, moment ODEs to 1e6)", base),
            ("run(): 11 families, Table 1, 7 claim checks", compute),
            ("figures: 6 figures, PNG + SVG", figs),
            ("**reproduce(): the whole `granmix paper` run**", full)]
    lines = ["## granmix paper: the reproduction of McCoy & Madras (2005)", "",
             f"Machine: 2 cores, shared (load average {load:.1f} at the end of the run). "
             "Command: `.venv/bin/python benchmarks/run_all.py paper`; medians of "
             f"{REPEATS} (baseline: 5) after one warm-up call.", "",
             "| step | wall [s] | CPU [s] | wall × baseline |", "|---|---|---|---|"]
    for name, (w, c) in rows:
        lines.append(f"| {name} | {w:.2f} | {c:.2f} | {w / base[0]:.0f} |")
    verdict = "met" if full[0] < 60 else "NOT met"
    lines += ["", f"Target: the whole run under 60 s — {verdict} ({full[0]:.1f} s wall, "
              f"{full[1]:.1f} s CPU)."]
    return "\n".join(lines)
