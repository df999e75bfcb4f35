"""Does the discrete solver's coarse-path estimate cover its error? (issue 17, sixth round)

The coarse path (accuracy 3e-3 or looser) prints Richardson's extrapolation R of C0, C1, C2
from its last two section densities, and its distribution is the finer solve f. For every
coarse accuracy of ``ACCURACIES`` and each case below this prints, as JSON lines, the
largest relative error of R and of f's moments over all rows (C0 above 1e-12 C0_0), the
estimate, and whether both lie within the estimate plus the reference's own estimate.

References: Scott's exact moments of constant-kernel aggregation; otherwise a sectional
solve at 64 sections per doubling (accurate path, rtol 1e-9, atol 1e-13), stored under
``results/refs/`` for reuse. A row whose density is above half the reference's is marked
``independent: false`` (the reference is then no finer than the solve it checks).

Run one family at a time (the references take 2-60 s of CPU each):

    cd benchmarks && PYTHONPATH=../src:. ../.venv/bin/python bench_discrete_estimate.py scott
    ... bench_discrete_estimate.py breakage 1000
    ... bench_discrete_estimate.py mixing 1 1 100 1000     # nu lam particles theta_max
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

import granmix
from granmix.model import MixingModel

ACCURACIES = (8e-2, 5e-2, 3e-2, 1e-2, 3e-3)
REFS = Path(__file__).resolve().parent.parent / "results" / "refs"


def fine_moments(r):
    """C0, C1, C2 of the finer solve: the distribution's (not extrapolated)."""
    d = r.distribution
    x = d["size"].values.astype(float)
    return d.values.sum(axis=1), d.values @ x, d.values @ (x * x)


def largest(values, ref, n, ok) -> float:
    return max(float(np.max(np.abs(a[:n][ok] / b[:n][ok] - 1)))
               for a, b in zip(values, ref, strict=True))


def check(name, model, theta, ref, ref_est, ref_density=None):
    for acc in ACCURACIES:
        c0 = time.process_time()
        r = granmix.solve(model, theta, method="discrete", accuracy=acc)
        cpu = time.process_time() - c0
        n = min(r.theta.size, ref[0].size)
        ok = ref[0][:n] > 1e-12 * ref[0][0]
        err_r = largest((r.C0, r.C1, r.C2), ref, n, ok)
        err_f = largest(fine_moments(r), ref, n, ok)
        est = r.counters["error_estimate"]
        d = r.settings["sections_per_doubling"]
        print(json.dumps({
            "case": name, "accuracy": acc, "sections_per_doubling": d, "rows": int(n),
            "status": r.status, "estimate": est, "error_R": err_r, "error_f": err_f,
            "reference_estimate": ref_est, "R_over_estimate": err_r / est,
            "f_over_estimate": err_f / est,
            "covered": bool(max(err_r, err_f) <= est + ref_est),
            "independent": ref_density is None or 2 * d <= ref_density,
            "cpu": round(cpu, 4)}), flush=True)


def reference(model, theta, density=64):
    key = hashlib.md5(repr((model, list(theta), density)).encode()).hexdigest()[:12]
    path = REFS / f"{key}.npz"
    if path.exists():
        z = np.load(path)
        return (z["C0"], z["C1"], z["C2"]), float(z["est"])
    REFS.mkdir(parents=True, exist_ok=True)
    c0 = time.process_time()
    r = granmix.solve(model, theta, method="discrete", sections_per_doubling=density,
                      rtol=1e-9, atol=1e-13, time_limit=900.0)
    est = r.counters["error_estimate"]
    print(f"# reference at {density} sections per doubling: {time.process_time() - c0:.1f} s "
          f"CPU, estimate {est:.2e}, {r.theta.size} rows", flush=True)
    np.savez(path, C0=r.C0, C1=r.C1, C2=r.C2, est=est)
    return (r.C0, r.C1, r.C2), est


def scott():
    m = MixingModel(alpha=0.5, c00=1.0, c10=2.0, detachment=False, attachment=False,
                    breakage=False)
    for t in (10.0, 100.0, 1000.0):
        th = np.array([0.0, t / 100, t / 10, t])
        exact = (1.0 / (1.0 + 0.5 * th), np.full(th.size, 2.0), 4.0 + 4.0 * th)
        check(f"scott t={t:g}", m, th, exact, 0.0)


def breakage(n0: int):
    """Case (b) of the PSD_opt comparison: constant aggregation and binary breakage at rate
    0.01 x/x0."""
    m = MixingModel(alpha=0.5, beta=0.01 / n0, nu=1.0, daughters=2, c00=1.0, c10=float(n0),
                    detachment=False, attachment=False)
    th = np.array([0.0, 1.0, 10.0, 30.0, 100.0])
    ref, est = reference(m, th)
    check(f"aggregation+breakage x0={n0}", m, th, ref, est, 64)


def mixing(nu: float, lam: float, particles: int, theta_max: float, density: int = 64):
    m = MixingModel(nu=nu, lam=lam, c00=1.0 / particles)
    th = np.concatenate([[0.0], np.geomspace(0.1, theta_max, 7)])
    ref, est = reference(m, th, density)
    check(f"mixing nu={nu:g} lam={lam:g} particles={particles}", m, th, ref, est, density)


if __name__ == "__main__":
    family, *args = sys.argv[1:] or ["scott"]
    if family == "scott":
        scott()
    elif family == "breakage":
        breakage(int(args[0]))
    elif family == "mixing":
        mixing(float(args[0]), float(args[1]), int(args[2]), float(args[3]),
               *(int(a) for a in args[4:5]))
    else:
        sys.exit(f"unknown family {family!r}: scott, breakage or mixing")
