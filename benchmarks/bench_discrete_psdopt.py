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

Case (b): the same plus binary breakage at rate 0.01·x (x in units of the initial size x0,
daughters uniform: PSD_opt's BREAKRVAL = 2, BREAKFVAL = 2, granmix's product kernel with
N = 2, q = 1), to t = 100, against the exact answers of the continuous equations: M0 from its
closed Riccati equation dM0/dt = 0.01 M1/x0 - M0²/2, and M2 = 2/sqrt(0.02) x0², that of
the exact steady state n(x) = 0.02 e^(-sqrt(0.02) x/x0) (constant aggregation and constant
fragmentation kernels are in detailed balance there; at t = 100 the transient is below 1e-5:
a converged granmix solve gives the same M2 at t = 100 and 300 to 1.3e-6). PSD_opt puts the
initial particles of ``process_type = "mix"`` in its middle class (not class 1, as for
aggregation): x0 is that class's volume, and ``pl_P1 = 0.01/x0``; M1 then stays 1 to 1e-6.
(The last round read M1 in units of class 1 and saw it "grow" to 2048.) granmix's clusters
start with 10^4 particles, so that its breakage into whole particles is the continuous one
to 3e-5 in M0 (the deviation falls as 1/x0: 2.8e-3 at 100 particles, 2.8e-4 at 1000).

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
#: Case (b): end time, and PSD_opt's grids, the initial size in the middle class (room for
#: fragments 2^-10 x0 below and aggregates 2^8 x0 above it).
T_B = 100.0
GRIDS_B = [(2.0, 31), (2.0, 41), (1.5, 41), (1.5, 61), (1.25, 71), (1.25, 91), (1.1, 181)]
#: Breakage rate of case (b) per unit of x/x0.
RATE_B = 0.01


def exact_b(t):
    """Case (b)'s exact M0 and M2 (x0 = 1, M0_0 = M1 = 1): the Riccati solution and the
    steady state's second moment (see the module doc)."""
    import math

    m0s = math.sqrt(2.0 * RATE_B)
    k = math.sqrt(RATE_B / 2.0)
    th = math.tanh(k * t)
    return m0s * (1.0 + m0s * th) / (m0s + th), 2.0 / m0s

_CHILD = r"""
import json, sys, time, statistics
import numpy as np
from optframework.dpbe import DPBESolver

def run(NS, S, T, rate, exact):
    p = DPBESolver(dim=1, t_vec=np.array([0.0, T]), load_attr=False, disc="geo")
    p.NS, p.S, p.USE_PSD = NS, S, False
    p.R01 = p.R03 = 1e-6
    p.alpha_prim, p.G, p.V_unit = np.ones(1), 1, 1.0
    p.process_type = "mix" if rate else "agglomeration"
    p.core.calc_R()
    p.core.init_N(reset_N=True, N01=1.0, N03=1.0)
    x0 = p.V[int(np.argmax(p.N[:, 0]))]  # class 1, or the middle class for "mix"
    p.COLEVAL, p.SIZEEVAL, p.CORR_BETA = 3, 1, 1.0
    if rate:
        p.BREAKRVAL, p.BREAKFVAL, p.pl_P1 = 2, 2, rate / x0
    p.core.calc_F_M(); p.core.calc_B_R(); p.core.calc_int_B_F()
    p.core.solve_PBE()
    mu = p.post.calc_mom_t()
    n = mu.shape[2] - 1
    if exact is None:  # case (a): Scott's moments
        m0, m2 = 1.0 / (1.0 + 0.5 * T), 1.0 + T
    else:
        m0, m2 = exact
    return (max(abs(mu[0, 0, n] / m0 - 1), abs(mu[2, 0, n] / (m2 * x0 * x0) - 1)),
            float(mu[1, 0, n] / x0))

out = []
jobs = json.loads(sys.argv[1])
run(jobs[0][2], jobs[0][1], jobs[0][0], 0.0, None)  # warm-up: numba compiles the kernels
for T, S, NS, rate, exact in jobs:
    walls, cpus, err = [], [], None
    for _ in range(1 if S < 1.2 else 3):
        t0, c0 = time.perf_counter(), time.process_time()
        err, m1 = run(NS, S, T, rate, exact)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    out.append({"case": "b" if rate else "a", "t": T, "S": S, "NS": NS,
                "s": statistics.median(walls), "cpu": statistics.median(cpus), "err": err,
                "m1": m1})
print(json.dumps(out))
"""


def psdopt_rows() -> list | None:
    python = PSDOPT / "venv" / "bin" / "python"
    if not (python.exists() and (PSDOPT / "optframework").is_dir()):
        return None
    jobs = [[t, s, ns, 0.0, None] for t in TIMES for s, ns in GRIDS[t]]
    jobs += [[T_B, s, ns, RATE_B, exact_b(T_B)] for s, ns in GRIDS_B]
    env = dict(os.environ, PYTHONPATH=str(PSDOPT))
    res = subprocess.run([str(python), "-c", _CHILD, json.dumps(jobs)], capture_output=True,
                         text=True, check=True, env=env, cwd=PSDOPT)
    return json.loads(res.stdout.strip().splitlines()[-1])


def commit() -> str:
    path = PSDOPT / "COMMIT"
    return path.read_text().strip() if path.exists() else "unknown"


#: granmix's accuracy settings tried (3e-3 and looser: the coarse path, whose moments are
#: extrapolated from the last two section densities and whose estimate is their whole
#: difference, so that a loose setting is often much closer than its estimate).
ACCURACIES = (8e-2, 5e-2, 3e-2, 1e-2, 5e-3, 3e-3, 1e-3)


def _first_call_cpu(call) -> float:
    """CPU seconds of one call with the solver's grid and pair caches emptied (as for the
    first solve at a new initial size in a process)."""
    import time

    from granmix.solvers.discrete.grid import make_grid
    from granmix.solvers.discrete.system import _cached_pairs

    make_grid.cache_clear()
    _cached_pairs.cache_clear()
    c0 = time.process_time()
    call()
    return time.process_time() - c0


def _timed_row(case, t, acc, call, err_of) -> dict:
    first = _first_call_cpu(call)
    tm = median_time(call, 3)
    r = tm.result
    return {"case": case, "t": t, "accuracy": acc, "s": tm.wall, "cpu": tm.cpu,
            "first": first, "err": float(err_of(r)), "est": r.counters["error_estimate"]}


def granmix_rows() -> list:
    m = MixingModel(alpha=0.5, c00=1.0, c10=2.0, detachment=False, attachment=False,
                    breakage=False)
    granmix.solve(m, [0.0, 1.0], method="discrete", accuracy=1e-2)  # numba's cache, scipy
    rows = []
    for t in TIMES:
        for acc in ACCURACIES:
            rows.append(_timed_row(
                "a", t, acc, lambda t=t, acc=acc: granmix.solve(
                    m, [0.0, t], method="discrete", accuracy=acc),
                lambda r, t=t: max(abs(r.C0[-1] * (1 + 0.5 * t) - 1),
                                   abs(r.C2[-1] / (4 + 4 * t) - 1))))
    return rows


def case_b_rows() -> list:
    """Case (b) on granmix's side: clusters of 10^4 particles, against the exact answers."""
    n0 = 10_000
    m = MixingModel(alpha=0.5, beta=RATE_B / n0, nu=1.0, daughters=2, c00=1.0,
                    c10=float(n0), detachment=False, attachment=False)
    theta = [0.0, T_B]
    m0, m2 = exact_b(T_B)
    granmix.solve(m, theta, method="discrete", accuracy=1e-2)  # this model's first solve
    return [_timed_row("b", T_B, acc, lambda acc=acc: granmix.solve(
        m, theta, method="discrete", accuracy=acc), lambda r: max(
        abs(r.C0[-1] / m0 - 1), abs(r.C2[-1] / (m2 * n0 * n0) - 1))) for acc in ACCURACIES]


def fastest(rows, t, level, case="a"):
    ok = [r for r in rows if r.get("case", "a") == case and r["t"] == t and r["err"] <= level]
    return min(ok, key=lambda r: r["cpu"]) if ok else None


def _cell(theirs, ours, case, t, level):
    a, b = fastest(theirs, t, level, case), fastest(ours, t, level, case)
    ta = (f"({a['S']:g}, {a['NS']}) | {a['cpu']:.4f} ({a['s']:.4f})" if a
          else "none of the grids | —")
    tb = f"{b['accuracy']:g} | {b['cpu']:.4f} ({b['s']:.4f})" if b else "— | —"
    need = 10.0 if level <= 1e-3 else 3.0
    ratio, met = "—", "no"
    if a and b:
        ratio = f"{a['cpu'] / b['cpu']:.1f}"
        met = "yes" if a["cpu"] >= need * b["cpu"] else "no"
    elif b:
        met = "yes (PSD_opt reaches no grid)"
    return f"| {case} | {t:g} | {level:g} | {ta} | {tb} | {ratio} | {met} (≥ {need:g}×) |"


def main() -> str:
    head = "## granmix against PSD_opt's discrete PBE (issue 17)\n\n"
    load0 = os.getloadavg()[0]
    theirs = psdopt_rows()
    if theirs is None:
        return head + f"Skipped: no PSD_opt environment at {PSDOPT} (set GRANMIX_PSDOPT).\n"
    ours = granmix_rows() + case_b_rows()
    lines = [head.rstrip(), "",
             f"PSD_opt at commit {commit()}; load average {load0:.1f} at the start, "
             f"{os.getloadavg()[0]:.1f} at the end. Case (a): constant-kernel aggregation "
             "from monodisperse particles; case (b): the same plus binary breakage at 0.01·x "
             "to t = 100; errors in M0 and M2 against the exact answers. CPU seconds "
             "(median) of the fastest setting meeting each level, wall seconds beside.", "",
             "| case | t | error level | PSD_opt (S, NS) | PSD_opt CPU s (wall) "
             "| granmix (accuracy) | granmix CPU s (wall) | PSD_opt / granmix (CPU) | met |",
             "|---|---|---|---|---|---|---|---|---|"]
    for case, t in [("a", t) for t in TIMES] + [("b", T_B)]:
        lines += [_cell(theirs, ours, case, t, level) for level in LEVELS]
    lines += ["", "Every PSD_opt setting: " + "; ".join(
        f"({r['case']}) t={r['t']:g} S={r['S']:g} NS={r['NS']}: {r['cpu']:.4f} s CPU "
        f"({r['s']:.4f} wall), error {r['err']:.1e}, M1/M1_0 {r['m1']:.6f}" for r in theirs)
        + ".", "Every granmix setting: " + "; ".join(
        f"({r['case']}) t={r['t']:g} accuracy={r['accuracy']:g}: {r['cpu']:.4f} s CPU "
        f"({r['s']:.4f} wall; first call {r['first']:.4f} CPU), error {r['err']:.1e} "
        f"(estimate {r['est']:.1e}{'' if r['err'] <= r['est'] else ', NOT covered'})"
        for r in ours) + "."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(print(main()))
