"""Speed, memory and accuracy of the discrete (integer-size) solver, method "discrete".

Targets (issue 17): the Figure 5 case (ν = 1, λ = 0, N = 2, α = 10, β = 0.05,
C^avg_0 = 10^4) to θ = 10^4 in under 2 s and 200 MB at the default accuracy (1e-3); the
first solve of a new model at most 2x the second; constant-kernel aggregation from
monodisperse clusters (Scott's exact solution: M0 = M0_0/(1 + α M0_0 t), M2 = M2_0 + 2α M1² t)
to t = 10 and 1000 at errors <= 1e-2, 3e-3, 1e-3 in M0 and M2, and a cold
``granmix solve --method discrete`` of that case (spawn to result) under 1.5 s. Baseline,
measured in the same process: the sectional mode at the first round's fixed density (16
sections per doubling, no error estimate) on the same case.

Run: ``.venv/bin/python benchmarks/run_all.py discrete``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
from timing import median_time

import granmix
from granmix.model import MixingModel

GRID = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 100)])
REPEATS = 3
SCOTT = ["--no-detachment", "--no-attachment", "--no-breakage", "--alpha", "0.5", "--c00",
         "1", "--c10", "2"]


def fig5(cavg0: float = 1e4, **kw) -> MixingModel:
    return MixingModel(nu=1.0, lam=0.0, alpha=10.0, beta=0.05, daughters=2, c00=1.0 / cavg0,
                       **kw)


def scott() -> MixingModel:
    return MixingModel(alpha=0.5, c00=1.0, c10=2.0, detachment=False, attachment=False,
                       breakage=False)


def scott_errors(r, t):
    """Largest relative error of M0 and M2 against Scott's exact solution at θ = t."""
    m0 = 1.0 / (1.0 + 0.5 * t)
    m2 = 4.0 + 2 * 0.5 * 4.0 * t
    return float(max(abs(r.C0[-1] / m0 - 1), abs(r.C2[-1] / m2 - 1)))


_CHILD = """
import json, sys, time
t0 = time.perf_counter()
def hwm_kb():
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
import numpy as np
import granmix
from granmix.model import MixingModel
m = MixingModel(nu=1.0, lam=0.0, alpha=10.0, beta=0.05, daughters=2, c00=1e-4)
grid = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 100)])
t1 = time.perf_counter()
r = granmix.solve(m, grid, method="discrete")
t2 = time.perf_counter()
r2 = granmix.solve(m, grid, method="discrete")
t3 = time.perf_counter()
print(json.dumps({"peak_kb": hwm_kb(), "first": t2 - t1, "second": t3 - t2,
                  "imports": t1 - t0, "classes": r.counters["classes"],
                  "est": r.counters["error_estimate"], "density":
                  r.settings["sections_per_doubling"]}))
"""


def fig5_child() -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def cli_cold_s(theta: str) -> float:
    env = dict(os.environ)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "granmix", "solve", "--method", "discrete", *SCOTT,
                    "--theta", theta], capture_output=True, check=True, env=env)
    return time.perf_counter() - t0


def measure() -> dict:
    res = {"fig5": fig5_child()}
    m = scott()
    rows = []
    for t in (10.0, 1000.0):
        theta = [0.0, t]
        base = median_time(lambda theta=theta: granmix.solve(
            m, theta, method="discrete", sections_per_doubling=16), REPEATS)
        for acc in (1e-2, 3e-3, 1e-3):
            tm = median_time(lambda theta=theta, acc=acc: granmix.solve(
                m, theta, method="discrete", accuracy=acc), REPEATS)
            r = tm.result
            rows.append({"t": t, "accuracy": acc, "s": tm.wall, "base_s": base.wall,
                         "err": scott_errors(r, t), "est": r.counters["error_estimate"],
                         "classes": r.counters["classes"],
                         "density": r.settings["sections_per_doubling"]})
    res["scott"] = rows
    res["cli_cold"] = float(np.median([cli_cold_s("0,1000") for _ in range(3)]))
    return res


def main() -> str:
    r = measure()
    f5 = r["fig5"]
    lines = [
        "## Discrete size distribution (method `discrete`, issue 17)",
        "",
        "Command: `.venv/bin/python benchmarks/run_all.py discrete`. Medians of 3.",
        "",
        f"- **Figure 5 case** (C^avg_0 = 10^4, θ = 0 and 100 log-spaced points to 10^4), "
        f"default accuracy 1e-3, in a fresh process: first solve **{f5['first']:.2f} s**, "
        f"second {f5['second']:.2f} s (first/second = {f5['first'] / f5['second']:.2f}); "
        f"{f5['classes']} classes at {f5['density']} sections per doubling, error "
        f"estimate {f5['est']:.1e}; peak RSS **{f5['peak_kb'] / 1024:.0f} MB** (VmHWM); "
        f"imports {f5['imports']:.2f} s.",
        f"- **Cold CLI**, `granmix solve --method discrete` on Scott's case to θ = 1000 (spawn "
        f"to result): {r['cli_cold']:.2f} s.",
        "",
        "Scott's constant-kernel case (α = 0.5, clusters of 2, C0_0 = 1): the error is the "
        "largest relative error of M0 and M2 against the exact solution; the baseline is "
        "the first round's fixed 16 sections per doubling without an error estimate.",
        "",
        "| θ | accuracy | sections/doubling | classes | error | estimate | median s | "
        "× baseline |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in r["scott"]:
        lines.append(f"| {row['t']:g} | {row['accuracy']:g} | {row['density']} | "
                     f"{row['classes']} | {row['err']:.1e} | {row['est']:.1e} | "
                     f"{row['s']:.3f} | {row['s'] / row['base_s']:.2f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
