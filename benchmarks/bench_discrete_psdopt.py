"""The discrete solver against PSD_opt's discrete PBE (issue 17), when PSD_opt is installed.

PSD_opt (github pdhs-group/PSD_opt) is not on the package registry: it is installed by hand
in its own virtual environment (numpy < 2, pyarrow 17 for its ray import), at a pinned
commit. Set GRANMIX_PSDOPT to the folder holding its source (``optframework/``) and its
environment (``venv/``); default ``/work/psdopt``. Without it this benchmark is skipped.

Case (a) of the issue: constant-kernel aggregation from monodisperse particles to t = 10 and
1000, against Scott's exact moments, M0 = M0_0/(1 + β0 M0_0 t/2) and
M2 = M2_0 + β0 M1² t (PSD_opt's kernel β0 = CORR_BETA = 1 is granmix's 2α with α = 0.5).
For each error level (1e-2, 3e-3, 1e-3 in M0 and M2) each side's time is that of its
fastest setting meeting it: PSD_opt's geometric grids (ratio S, NS classes; its integrator
is Radau at a fixed rtol 0.1), granmix's accuracy option (3e-3 and looser: the coarse path).
Times are medians of 3 after one warm-up call (PSD_opt compiles its numba kernels on the
first; its two finest grids, which take minutes, are timed once), as wall and CPU seconds
of each process: the ratio is taken on CPU seconds, which the load of a shared machine
inflates less.

Case (b) (the same plus binary breakage at rate 0.01·x, to t = 100) is run for granmix only,
against its own converged solve (64 sections per doubling, rtol 1e-10): PSD_opt's breakage
(BREAKRVAL = 2, BREAKFVAL = 2) did not conserve its mass in our set-up (see BENCHMARKS.md).
granmix's integer clusters there start at 100 particles, so that its breakage (into whole
particles, the free ones apart) approaches the continuous one.

Run: ``.venv/bin/python benchmarks/run_all.py psdopt``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from timing import median_time

import granmix
from granmix.model import MixingModel

PSDOPT = Path(os.environ.get("GRANMIX_PSDOPT", "/work/psdopt"))
LEVELS = (1e-2, 3e-3, 1e-3)
TIMES = (10.0, 1000.0)
#: PSD_opt's grids: (ratio S, classes NS) per end time (the top must hold the aggregates).
GRIDS = {10.0: [(2.0, 16), (1.5, 26), (1.25, 46), (1.1, 110)],
         1000.0: [(2.0, 24), (1.5, 40), (1.25, 70), (1.1, 160)]}

_CHILD = r"""
import json, sys, time, statistics
import numpy as np
from optframework.dpbe import DPBESolver

def run(NS, S, T):
    p = DPBESolver(dim=1, t_vec=np.array([0.0, T]), load_attr=False, disc="geo")
    p.NS, p.S, p.USE_PSD = NS, S, False
    p.R01 = p.R03 = 1e-6
    p.alpha_prim, p.G, p.V_unit = np.ones(1), 1, 1.0
    p.process_type = "agglomeration"
    p.core.calc_R()
    p.core.init_N(reset_N=True, N01=1.0, N03=1.0)
    p.COLEVAL, p.SIZEEVAL, p.CORR_BETA = 3, 1, 1.0
    p.core.calc_F_M(); p.core.calc_B_R(); p.core.calc_int_B_F()
    p.core.solve_PBE()
    mu = p.post.calc_mom_t()
    v0 = p.V[1]
    m0_0, m1, m2_0 = 1.0, v0, v0 * v0
    m0 = m0_0 / (1.0 + 0.5 * T)
    m2 = m2_0 + m1 * m1 * T
    n = mu.shape[2] - 1
    return max(abs(mu[0, 0, n] / m0 - 1), abs(mu[2, 0, n] / m2 - 1))

out = []
jobs = json.loads(sys.argv[1])
run(jobs[0][2], jobs[0][1], jobs[0][0])  # warm-up: numba compiles PSD_opt's kernels
for T, S, NS in jobs:
    walls, cpus, err = [], [], None
    for _ in range(1 if S < 1.2 else 3):
        t0, c0 = time.perf_counter(), time.process_time()
        err = run(NS, S, T)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    out.append({"t": T, "S": S, "NS": NS, "s": statistics.median(walls),
                "cpu": statistics.median(cpus), "err": err})
print(json.dumps(out))
"""


def psdopt_rows() -> list | None:
    python = PSDOPT / "venv" / "bin" / "python"
    if not (python.exists() and (PSDOPT / "optframework").is_dir()):
        return None
    jobs = [[t, s, ns] for t in TIMES for s, ns in GRIDS[t]]
    env = dict(os.environ, PYTHONPATH=str(PSDOPT))
    res = subprocess.run([str(python), "-c", _CHILD, json.dumps(jobs)], capture_output=True,
                         text=True, check=True, env=env, cwd=PSDOPT)
    return json.loads(res.stdout.strip().splitlines()[-1])


def commit() -> str:
    path = PSDOPT / "COMMIT"
    return path.read_text().strip() if path.exists() else "unknown"


#: granmix's accuracy settings tried (3e-3 and looser: the coarse path).
ACCURACIES = (3e-2, 1e-2, 5e-3, 3e-3, 1e-3)


def granmix_rows() -> list:
    m = MixingModel(alpha=0.5, c00=1.0, c10=2.0, detachment=False, attachment=False,
                    breakage=False)
    granmix.solve(m, [0.0, 1.0], method="discrete", accuracy=1e-2)  # numba's cache, scipy
    rows = []
    for t in TIMES:
        for acc in ACCURACIES:
            tm = median_time(lambda t=t, acc=acc: granmix.solve(
                m, [0.0, t], method="discrete", accuracy=acc), 3)
            r = tm.result
            err = max(abs(r.C0[-1] * (1 + 0.5 * t) - 1), abs(r.C2[-1] / (4 + 4 * t) - 1))
            rows.append({"t": t, "accuracy": acc, "s": tm.wall, "cpu": tm.cpu,
                         "err": float(err), "est": r.counters["error_estimate"]})
    return rows


def case_b_rows() -> list:
    """Constant kernel plus binary breakage at 0.01·x (x in initial clusters), to t = 100."""
    n0 = 100
    m = MixingModel(alpha=0.5, beta=0.01 / n0, nu=1.0, daughters=2, c00=1.0, c10=float(n0),
                    detachment=False, attachment=False)
    theta = [0.0, 100.0]
    ref = granmix.solve(m, theta, method="discrete", sections_per_doubling=64, rtol=1e-10,
                        atol=1e-13)
    rows = []
    for acc in ACCURACIES:
        tm = median_time(lambda acc=acc: granmix.solve(m, theta, method="discrete",
                                                       accuracy=acc), 3)
        r = tm.result
        err = max(abs(r.C0[-1] / ref.C0[-1] - 1), abs(r.C2[-1] / ref.C2[-1] - 1))
        rows.append({"accuracy": acc, "s": tm.wall, "cpu": tm.cpu, "err": float(err),
                     "est": r.counters["error_estimate"]})
    return rows


def fastest(rows, t, level):
    ok = [r for r in rows if r.get("t", t) == t and r["err"] <= level]
    return min(ok, key=lambda r: r["cpu"]) if ok else None


def main() -> str:
    head = "## granmix against PSD_opt's discrete PBE (issue 17)\n\n"
    load0 = os.getloadavg()[0]
    theirs = psdopt_rows()
    if theirs is None:
        return head + f"Skipped: no PSD_opt environment at {PSDOPT} (set GRANMIX_PSDOPT).\n"
    ours = granmix_rows()
    case_b = case_b_rows()
    lines = [head.rstrip(), "",
             f"PSD_opt at commit {commit()}; load average {load0:.1f} at the start, "
             f"{os.getloadavg()[0]:.1f} at the end. Case (a), constant-kernel aggregation "
             "from monodisperse particles, errors in M0 and M2 against the exact moments. "
             "CPU seconds (median) of the fastest setting meeting each level, wall seconds "
             "beside.", "",
             "| t | error level | PSD_opt (S, NS) | PSD_opt CPU s (wall) | granmix (accuracy) "
             "| granmix CPU s (wall) | PSD_opt / granmix (CPU) |",
             "|---|---|---|---|---|---|---|"]
    for t in TIMES:
        for level in LEVELS:
            a, b = fastest(theirs, t, level), fastest(ours, t, level)
            ta = (f"({a['S']:g}, {a['NS']}) | {a['cpu']:.4f} ({a['s']:.4f})" if a
                  else "none of the grids | —")
            tb = f"{b['accuracy']:g} | {b['cpu']:.4f} ({b['s']:.4f})" if b else "— | —"
            ratio = f"{a['cpu'] / b['cpu']:.1f}" if a and b else "—"
            lines.append(f"| {t:g} | {level:g} | {ta} | {tb} | {ratio} |")
    lines += ["", "Every PSD_opt setting: " + "; ".join(
        f"t={r['t']:g} S={r['S']:g} NS={r['NS']}: {r['cpu']:.4f} s CPU ({r['s']:.4f} wall), "
        f"error {r['err']:.1e}" for r in theirs) + ".", "Every granmix setting: " + "; ".join(
        f"t={r['t']:g} accuracy={r['accuracy']:g}: {r['cpu']:.4f} s CPU ({r['s']:.4f} wall),"
        f" error {r['err']:.1e} (estimate {r['est']:.1e})" for r in ours) + ".",
        "", "Case (b), granmix only (errors against its converged solve): " + "; ".join(
            f"accuracy={r['accuracy']:g}: {r['cpu']:.4f} s CPU ({r['s']:.4f} wall), error "
            f"{r['err']:.1e} (estimate {r['est']:.1e})" for r in case_b) + "."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(print(main()))
