"""Speed and memory of the discrete (integer-size) solver, method "discrete".

Target (issue 5): the Figure 5 case (ν = 1, λ = 0, N = 2, α = 10, β = 0.05,
C^avg_0 = 10^4) to θ = 10^4 in under 2 s and 200 MB, in the default sectional mode. Baseline,
measured in the same process: the fully discrete mode (one class per integer size) at
C^avg_0 = 10^3, against the sectional mode on the same truncated grid (max size 2000) and with
its defaults.

Run: ``.venv/bin/python benchmarks/run_all.py discrete``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import tracemalloc

import numpy as np
from timing import median_time

import granmix
from granmix.model import MixingModel

GRID = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 100)])
REPEATS = 5


def fig5(cavg0: float) -> MixingModel:
    return MixingModel(nu=1.0, lam=0.0, alpha=10.0, beta=0.05, daughters=2, c00=1.0 / cavg0)


def _median_s(fn, repeats=REPEATS):
    """Median wall time of ``repeats`` calls after one warm-up call (numba's cached code and
    the fragment operator's cache), and the last result."""
    fn()
    timing = median_time(fn, repeats)
    return timing.wall, timing.result


def _cold_s(fn):
    from granmix.solvers import discrete

    discrete._fragments_cached.cache_clear()
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


_CHILD = """
import json, sys


def hwm_kb():  # peak resident set of this process (VmHWM; reset by exec, unlike ru_maxrss)
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])


import numpy as np
import granmix
from granmix.model import MixingModel
before = hwm_kb()
if sys.argv[1] == "solve":
    m = MixingModel(nu=1.0, lam=0.0, alpha=10.0, beta=0.05, daughters=2, c00=1e-4)
    grid = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 100)])
    granmix.solve(m, grid, method="discrete", compiled=sys.argv[2] == "numba")
print(json.dumps({"imports_kb": before, "peak_kb": hwm_kb()}))
"""


def _child_rss(kind: str, engine: str = "numba") -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, kind, engine], capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure() -> dict:
    res = {}
    m4 = fig5(1e4)
    solve4 = lambda: granmix.solve(m4, GRID, method="discrete")  # noqa: E731
    res["fig5_cold"] = _cold_s(solve4)
    res["fig5"], r4 = _median_s(solve4)
    res["fig5_classes"] = r4.counters["classes"]
    res["fig5_steps"] = r4.counters["nfev"]
    res["fig5_defect"] = r4.counters["mass_defect"]
    tracemalloc.start()
    solve4()
    res["fig5_traced_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    rss = _child_rss("solve", "numpy")
    res["fig5_rss_mb"] = rss["peak_kb"] / 1024
    res["imports_rss_mb"] = rss["imports_kb"] / 1024
    res["fig5_rss_numba_mb"] = _child_rss("solve", "numba")["peak_kb"] / 1024
    numba4 = lambda: granmix.solve(m4, GRID, method="discrete", compiled=True)  # noqa: E731
    res["fig5_numba"], _ = _median_s(numba4, repeats=3)
    # 10^6 particles in a few hundred classes
    big = lambda: granmix.solve(m4, GRID, method="discrete", max_size=10**6)  # noqa: E731
    res["big"], rb = _median_s(big, repeats=3)
    res["big_classes"] = rb.counters["classes"]
    # baseline: the fully discrete mode at C^avg_0 = 10^3
    m3 = fig5(1e3)
    full = lambda: granmix.solve(m3, GRID, method="discrete", mode="full",  # noqa: E731
                                 max_size=2000)
    same = lambda: granmix.solve(m3, GRID, method="discrete", max_size=2000)  # noqa: E731
    dflt = lambda: granmix.solve(m3, GRID, method="discrete")  # noqa: E731
    res["full3"], rf = _median_s(full, repeats=1)
    res["full3_classes"] = rf.counters["classes"]
    res["same3"], rs = _median_s(same, repeats=3)
    res["same3_classes"] = rs.counters["classes"]
    res["dflt3"], rd = _median_s(dflt, repeats=3)
    res["dflt3_classes"] = rd.counters["classes"]
    res["dflt3_max"] = rd.settings["max_size"]
    sig = rf.C1 > 1e-6
    res["same3_err"] = float(max(np.max(np.abs(rs.C0[sig] / rf.C0[sig] - 1)),
                                 np.max(np.abs(rs.C1[sig] / rf.C1[sig] - 1))))
    return res


def main() -> str:
    r = measure()
    lines = [
        "## Discrete size distribution (discrete)",
        "",
        "Command: `.venv/bin/python benchmarks/run_all.py discrete`. Grid: θ = 0 and 100",
        "log-spaced points in [1e-3, 1e4]. Medians of 5 (3 for the 10^6 and sectional 10^3 "
        "rows, 1 for the full mode) after one warm-up call. Memory: peak resident set of a "
        "fresh process that imports granmix and solves once (VmHWM), and the peak of "
        "Python/numpy allocations during one solve (tracemalloc).",
        "",
        "| solve | classes | median s | × full mode at 10^3 | note |",
        "|---|---|---|---|---|",
        f"| **Fig. 5 case, C^avg_0 = 10^4, sectional defaults** | {r['fig5_classes']} | "
        f"**{r['fig5']:.2f}** | {r['fig5'] / r['full3']:.3f} | first call in a process "
        f"{r['fig5_cold']:.2f} s (builds the fragment operator); {r['fig5_steps']} RHS calls; "
        f"mass defect {r['fig5_defect']:.1e} |",
        f"| same, numba loops (`compiled=True`) | {r['fig5_classes']} | "
        f"{r['fig5_numba']:.2f} | {r['fig5_numba'] / r['full3']:.3f} | peak RSS "
        f"{r['fig5_rss_numba_mb']:.0f} MB |",
        f"| same, max size 10^6 | {r['big_classes']} | {r['big']:.2f} | "
        f"{r['big'] / r['full3']:.3f} | clusters up to 10^6 particles |",
        f"| baseline: full mode, C^avg_0 = 10^3, sizes 2..2000 | {r['full3_classes']} | "
        f"{r['full3']:.2f} | 1 | dense Jacobian, one BLAS thread |",
        f"| sectional, C^avg_0 = 10^3, same max size 2000 | {r['same3_classes']} | "
        f"{r['same3']:.2f} | {r['same3'] / r['full3']:.3f} | max rel. difference of C0, C1 "
        f"from full mode {r['same3_err']:.1e} (while C1 > 1e-6) |",
        f"| sectional, C^avg_0 = 10^3, defaults (max size {r['dflt3_max']}) | "
        f"{r['dflt3_classes']} | "
        f"{r['dflt3']:.2f} | {r['dflt3'] / r['full3']:.3f} | |",
        "",
        f"Memory of the Fig. 5 solve (defaults): peak RSS **{r['fig5_rss_mb']:.0f} MB** for "
        f"the whole process ({r['imports_rss_mb']:.0f} MB of it after importing granmix, "
        f"numpy, scipy and xarray), {r['fig5_rss_numba_mb']:.0f} MB with the numba loops "
        f"(numba's runtime and LLVM); {r['fig5_traced_mb']:.1f} MB allocated by the solve "
        f"itself (tracemalloc).",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
