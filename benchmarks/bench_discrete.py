"""Speed, memory and accuracy of the discrete (integer-size) solver, method "discrete".

Targets (issue 17): the Figure 5 case (ν = 1, λ = 0, N = 2, α = 10, β = 0.05,
C^avg_0 = 10^4) to θ = 10^4 in under 2 s and 200 MB at the default accuracy (1e-3); the
first solve of a new model at most 2x the second; the fragment operator in O(classes^2);
constant-kernel aggregation from monodisperse clusters (Scott's exact solution:
M0 = M0_0/(1 + α M0_0 t), M2 = M2_0 + 2α M1² t) to t = 10 and 1000 at errors <= 1e-2, 3e-3,
1e-3 in M0 and M2, and a cold ``granmix solve --method discrete`` of that case (spawn to
result) under 1.5 s, with numba's on-disk cache filled and empty.

Baselines, measured in the same process: the previous round's default on the Figure 5 case
(32 sections per doubling checked against 16, rtol 1e-7, atol 1e-12, the late decay
integrated to 1e-30 C0_0); the fragment operator summed over every fragment size (O(classes
x max size)); Scott's case at a fixed 16 sections per doubling without an error estimate.
Wall times on a shared machine are upper bounds: CPU seconds of the process are given too.

Run: ``.venv/bin/python benchmarks/run_all.py discrete``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from timing import median_time

import granmix
from granmix.model import MixingModel

REPEATS = 3
SCOTT = ["--no-detachment", "--no-attachment", "--no-breakage", "--alpha", "0.5", "--c00",
         "1", "--c10", "2"]
#: The previous round's defaults (its fine solve; the half-density solve came with it).
PREVIOUS_DEFAULT = {"sections_per_doubling": 32, "rtol": 1e-7, "atol": 1e-12,
                    "eigenmode": False}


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
def fig5(**kw):
    return MixingModel(nu=1.0, lam=0.0, alpha=10.0, beta=0.05, daughters=2, **kw)
grid = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 100)])
def timed(model, **opts):
    w, c = time.perf_counter(), time.process_time()
    r = granmix.solve(model, grid, method="discrete", **opts)
    return r, time.perf_counter() - w, time.process_time() - c
t1 = time.perf_counter()
r, first, first_cpu = timed(fig5(c00=1e-4))
_, second, second_cpu = timed(fig5(c00=1e-4))
peak = hwm_kb()
# a new model (another lump size) in a process that has solved once: its first and second
_, new_first, new_first_cpu = timed(fig5(c00=1.0 / 12000))
_, new_second, new_second_cpu = timed(fig5(c00=1.0 / 12000))
base, base_wall, base_cpu = timed(fig5(c00=1e-4), **json.loads(sys.argv[1]))
print(json.dumps({"peak_kb": peak, "first": first, "second": second,
                  "first_cpu": first_cpu, "second_cpu": second_cpu,
                  "new_first": new_first, "new_second": new_second,
                  "new_first_cpu": new_first_cpu, "new_second_cpu": new_second_cpu,
                  "imports": t1 - t0, "classes": r.counters["classes"],
                  "est": r.counters["error_estimate"], "status": r.status,
                  "rows": int(r.theta.size), "eigen": r.counters["eigenmode_from"],
                  "density": r.settings["sections_per_doubling"],
                  "base": base_wall, "base_cpu": base_cpu, "base_rows": int(base.theta.size),
                  "base_status": base.status,
                  "diff": float(np.max(np.abs(r.C2[:base.theta.size] / base.C2 - 1)))}))
"""


def fig5_child() -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(PREVIOUS_DEFAULT)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def every_size_fragments(pivots, marginals):
    """The previous build: every fragment size of every parent (O(classes x max size))."""
    from granmix.kernels import part_counts
    from granmix.numerics.fixed_pivot import fixed_pivot_split

    K = pivots.size
    lo, hi, w = fixed_pivot_split(pivots, np.arange(2, int(pivots[-1]) + 1))
    F = np.zeros((K, K))
    for k, i in enumerate(pivots):
        pj = part_counts(int(i), *marginals)[2:]
        n = pj.size
        F[:, k] = (np.bincount(lo[:n], pj * w[:n], minlength=K)
                   + np.bincount(hi[:n], pj * (1.0 - w[:n]), minlength=K))
    return F


def fragment_rows() -> list:
    from granmix import rates
    from granmix.solvers.discrete.fragments import fragment_matrix_numpy
    from granmix.solvers.discrete.grid import auto_top, make_grid

    rows = []
    for n0 in (10**4, 10**5, 10**6):
        m = MixingModel(nu=1.0, lam=0.0, daughters=2, c00=1.0 / n0)
        marg = tuple(float(v) for v in rates.part_marginals(rates.rates_of(m)))
        spec = {"mode": "sectional", "exact_max": 32, "sections_per_doubling": 16}
        g = make_grid(n0, max_size=auto_top(n0, 8 * n0, **spec), **spec)
        new = median_time(lambda g=g, marg=marg: fragment_matrix_numpy(g.pivots, marg),
                          REPEATS)
        row = {"n0": n0, "classes": g.size, "top": int(g.pivots[-1]), "s": new.cpu}
        if n0 <= 10**5:
            old = median_time(lambda g=g, marg=marg: every_size_fragments(g.pivots, marg), 1)
            row.update(base_s=old.cpu,
                       diff=float(np.max(np.abs(new.result[0] - old.result))))
        rows.append(row)
    return rows


def cli_cold_s(theta: str, cache_dir: str | None, *extra: str) -> tuple[float, float]:
    """Spawn to result of one ``granmix solve --method discrete`` (wall s, children's CPU s)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    c0 = os.times()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "granmix", "solve", "--method", "discrete", *SCOTT,
                    "--theta", theta, *extra], capture_output=True, check=True, env=env)
    wall = time.perf_counter() - t0
    c1 = os.times()
    return wall, (c1.children_user - c0.children_user) + (c1.children_system
                                                           - c0.children_system)


def measure() -> dict:
    res = {"load_start": os.getloadavg()[0], "fig5": fig5_child(),
           "fragments": fragment_rows()}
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
            rows.append({"t": t, "accuracy": acc, "s": tm.wall, "cpu": tm.cpu,
                         "base_s": base.wall, "err": scott_errors(r, t),
                         "est": r.counters["error_estimate"],
                         "classes": r.counters["classes"],
                         "density": r.settings["sections_per_doubling"]})
    res["scott"] = rows
    cold = {}
    with tempfile.TemporaryDirectory() as empty:
        for acc in ("0.001", "0.01"):
            for label, cache in (("cache filled", None), ("cache empty", empty)):
                runs = []
                for _ in range(3):
                    if cache is not None:  # empty it before every run
                        for f in os.listdir(cache):
                            subprocess.run(["rm", "-rf", os.path.join(cache, f)], check=True)
                    runs.append(cli_cold_s("0,1000", cache, "--accuracy", acc))
                cold[f"accuracy {acc}, numba {label}"] = [
                    float(np.median([w for w, _ in runs])), float(np.median([c for _, c in runs]))]
    res["cli_cold"] = cold
    res["load_end"] = os.getloadavg()[0]
    return res


def main() -> str:
    r = measure()
    f5 = r["fig5"]
    lines = [
        "## Discrete size distribution (method `discrete`, issue 17, fourth round)",
        "",
        "Command: `.venv/bin/python benchmarks/run_all.py discrete`. Medians of 3. Load "
        f"average {r['load_start']:.1f} at the start, {r['load_end']:.1f} at the end (2 "
        "cores): wall times are upper bounds, CPU seconds of the process are given beside.",
        "",
        f"- **Figure 5 case** (C^avg_0 = 10^4, θ = 0 and 100 log-spaced points to 10^4), "
        f"default accuracy 1e-3, fresh process: first solve **{f5['first']:.2f} s** wall, "
        f"{f5['first_cpu']:.2f} s CPU; second {f5['second']:.2f} s wall, "
        f"{f5['second_cpu']:.2f} s CPU. {f5['classes']} classes at {f5['density']} sections "
        f"per doubling, error estimate {f5['est']:.1e}, status {f5['status']}, "
        f"{f5['rows']}/101 rows (eigenmode from θ = {f5['eigen']:.0f}); peak RSS "
        f"**{f5['peak_kb'] / 1024:.0f} MB** (VmHWM); imports {f5['imports']:.2f} s.",
        f"- Baseline in the same process, the previous default (32 sections checked "
        f"against 16, rtol 1e-7, atol 1e-12, the decay integrated): {f5['base']:.2f} s wall, "
        f"{f5['base_cpu']:.2f} s CPU ({f5['base_rows']}/101 rows, {f5['base_status']}): "
        f"now **{f5['second_cpu'] / f5['base_cpu']:.2f}×** its CPU time; largest "
        f"relative difference of C2 over the common rows {f5['diff']:.1e}.",
        f"- **First against second solve**: a new model (C^avg_0 = 12000) in the same "
        f"process, {f5['new_first']:.2f} s / {f5['new_second']:.2f} s wall, "
        f"{f5['new_first_cpu']:.2f} / {f5['new_second_cpu']:.2f} s CPU (ratio "
        f"**{f5['new_first_cpu'] / f5['new_second_cpu']:.2f}**); the very first solve of "
        f"the process (with the lazy imports of scipy.integrate and xarray): CPU ratio "
        f"{f5['first_cpu'] / f5['second_cpu']:.2f}.",
    ]
    for label, (wall, cpu) in r["cli_cold"].items():
        lines.append(f"- **Cold CLI**, {label}: `granmix solve --method discrete` on "
                     f"Scott's case to θ = 1000 (spawn to result) **{wall:.2f} s** wall, "
                     f"{cpu:.2f} s CPU.")
    lines += [
        "",
        "Fragment operator (ν = 1, N = 2, q = 1, 16 sections per doubling, top 8 × the lump):"
        " CPU seconds of the O(classes²) build against the previous sum over every fragment "
        "size, and the largest absolute difference of their entries.",
        "",
        "| C^avg_0 | classes | top | O(classes²) s | every size s | ratio | max diff |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in r["fragments"]:
        if "base_s" in row:
            lines.append(f"| {row['n0']:.0e} | {row['classes']} | {row['top']} | "
                         f"{row['s']:.3f} | {row['base_s']:.3f} | "
                         f"{row['s'] / row['base_s']:.3f} | {row['diff']:.1e} |")
        else:
            lines.append(f"| {row['n0']:.0e} | {row['classes']} | {row['top']} | "
                         f"{row['s']:.3f} | (not run: ~18 s) | | |")
    lines += [
        "",
        "Scott's constant-kernel case (α = 0.5, clusters of 2, C0_0 = 1): the error is the "
        "largest relative error of M0 and M2 against the exact solution; the baseline is "
        "a fixed 16 sections per doubling without an error estimate.",
        "",
        "| θ | accuracy | sections/doubling | classes | error | estimate | median s | CPU s | "
        "× baseline |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in r["scott"]:
        lines.append(f"| {row['t']:g} | {row['accuracy']:g} | {row['density']} | "
                     f"{row['classes']} | {row['err']:.1e} | {row['est']:.1e} | "
                     f"{row['s']:.3f} | {row['cpu']:.3f} | {row['s'] / row['base_s']:.2f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
