"""Costs of the redesign's structure (issue 13): the solver contract, the rate record, the
light import. Ratios against baselines measured in the same run; medians of repeats."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from timing import median_time

import granmix
from granmix.numerics.quadrature import qmom_rates
from granmix.rates import as_array
from granmix.solvers.analytic import AnalyticSolver
from granmix.solvers.qmom import QMOMSystem


def _import_seconds(module: str, repeats: int = 5) -> float:
    code = f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"
    runs = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 check=True).stdout) for _ in range(repeats)]
    return float(np.median(runs))


def main() -> str:
    rows = []
    model = granmix.MixingModel()
    theta = np.concatenate([[0.0], np.geomspace(1.0, 3e3, 40)])
    solver = AnalyticSolver()
    opts = {**solver.defaults(), "second_moment": False}
    full = median_time(lambda: granmix.solve(model, theta, second_moment=False), repeats=21)
    bare = median_time(lambda: solver._solve(model, theta, **opts), repeats=21)
    rows.append(("solve(): options validated, result built (closed forms C0, C1, 41 points)",
                 f"{full.wall * 1e3:.2f} ms", f"{bare.wall * 1e3:.2f} ms (the method's own "
                 "_solve)", full.wall / bare.wall))
    system = QMOMSystem(granmix.MixingModel(nu=0.5, lam=2 / 3), 4, 1e-10)
    y = system.initial_state()
    record, array = system.rates, as_array(system.rates)
    qmom_rates(y, 4, array, system.delta, 1, system.breakage, system.binom)
    n = 20000

    def calls(r):
        return lambda: [qmom_rates(y, 4, r, system.delta, 1, system.breakage, system.binom)
                        for _ in range(n)]

    # the same kernel compiled for the record (from_array accepts both: a[i] on a tuple)
    qmom_rates(y, 4, record, system.delta, 1, system.breakage, system.binom)
    with_record = median_time(calls(record), repeats=5).wall / n
    with_array = median_time(calls(array), repeats=5).wall / n
    rows.append(("QMOM right side per call, rate record passed as an array",
                 f"{with_array * 1e6:.2f} µs", "as the Rates named tuple: "
                 f"{with_record * 1e6:.2f} µs", with_array / with_record))
    t_granmix = _import_seconds("granmix")
    t_before = _import_seconds("numpy, scipy.special, scipy.stats")
    rows.append(("`import granmix` (fresh interpreter; scipy.stats now imported where used)",
                 f"{t_granmix * 1e3:.0f} ms", "`import numpy, scipy.special, scipy.stats` "
                 f"(what it imported before): {t_before * 1e3:.0f} ms", t_granmix / t_before))
    lines = ["## Redesign (issue 13): what the structure costs", "",
             "| what | granmix | baseline | ratio |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {r:.2f} |" for a, b, c, r in rows]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
