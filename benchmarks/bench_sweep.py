"""Parameter maps: the batch solver against a loop of solve_ivp, a four-case map, 1 vs 2 workers.

Environment knobs (for a loaded machine): GRANMIX_BENCH_LOOP (points of the solve_ivp loop,
default 10^4), GRANMIX_BENCH_MAP (points of the four-case map, default 10^6).
"""

from __future__ import annotations

import os
import time

import numpy as np
from timing import median_time

import granmix
from granmix.solvers.batch import solve_batch
from granmix.sweep import parameter_map

THETA_MAX = 1e4


def nu1_models(n, seed=0):
    rng = np.random.default_rng(seed)
    return [granmix.MixingModel(nu=1.0, lam=float(rng.integers(0, 2)),
                                alpha=float(10 ** rng.uniform(-1, 2)),
                                beta=float(10 ** rng.uniform(-2, 0)),
                                daughters=int(rng.integers(2, 11)),
                                c00=float(10 ** rng.uniform(-5, -3))) for _ in range(n)]


def raw_loop(models, theta, rtol=1e-8):
    """The baseline: solve_ivp (LSODA) on the raw Eqs. 23-24, C0 and C1, one point at a time."""
    from scipy.integrate import solve_ivp

    out = np.empty((len(models), theta.size))
    for k, m in enumerate(models):
        b, a, lam = m.beta_eff, m.alpha_eff, m.lam

        def rhs(t, y, b=b, a=a, lam=lam):
            c0, c1 = y
            return [b * c1 - a * c0 * c0, -(c1 * c1 if lam == 1 else c0 * c1)]

        sol = solve_ivp(rhs, (0, theta[-1]), [m.c00, m.c10], method="LSODA", rtol=rtol,
                        atol=1e-300, t_eval=theta)
        out[k] = sol.y[1] if sol.success else np.nan
    return out


def accuracy(c1, ref):
    """Median, 99th percentile and largest (worst) over points of the largest relative error
    of C1 over θ."""
    err = np.nanmax(np.abs(c1 / ref - 1), axis=1)
    return float(np.median(err)), float(np.quantile(err, 0.99)), float(err.max())


#: Batch tolerances tried for the equal-accuracy comparison, tightest first.
BATCH_RTOLS = (1e-8, 1e-7, 1e-6, 2e-6, 3e-6, 5e-6, 1e-5)


def bench_batch_vs_loop():
    """The batch solver against a loop of LSODA at rtol 1e-8 on the raw equations, one core.

    Both sides' accuracy is measured against the scalar moment ODEs at rtol 3e-14 on every
    50th point; the batch runs at each of BATCH_RTOLS, and the loosest whose median and
    worst error are both no worse than the loop's is the equal-accuracy comparison (rtol 1e-8,
    the loop's own, is the equal-tolerance one)."""
    import numba

    n_loop = int(os.environ.get("GRANMIX_BENCH_LOOP", 10_000))
    n = 10_000
    models = nu1_models(n)
    theta = np.geomspace(1e-4, THETA_MAX, 50)
    theta = np.concatenate([[0.0], theta])
    numba.set_num_threads(1)
    t0 = time.perf_counter()
    solve_batch(models[:2], theta)
    first = time.perf_counter() - t0
    idx = np.arange(0, n, 50)
    ref = np.array([granmix.solve(models[i], theta).C1 for i in idx])
    loop = median_time(lambda: raw_loop(models[:n_loop], theta), 1)
    loop_acc = accuracy(raw_loop([models[i] for i in idx], theta), ref)
    batch = {}
    for rtol in BATCH_RTOLS:
        t = median_time(lambda rtol=rtol: solve_batch(models, theta, rtol=rtol), 3)
        batch[rtol] = (t.wall / n, t.cpu / n, accuracy(t.result["C1"].values[idx], ref),
                       float(t.result["steps"].mean()), float(t.result["rejected_steps"].mean()))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    equal = max((r for r, (*_, acc, _s, _r) in batch.items()
                 if acc[0] <= loop_acc[0] and acc[2] <= loop_acc[2]), default=None)
    return {"loop": (loop.wall / n_loop, loop.cpu / n_loop, loop_acc), "batch": batch,
            "equal": equal, "first": first, "n_loop": n_loop, "n_ref": idx.size}


def nu0_models(n, seed=0):
    """Random ν = 0 points (λ ∈ {0, 1}) over the ranges of :func:`nu1_models`."""
    return [m.with_(nu=0.0) for m in nu1_models(n, seed)]


def bench_closed_forms():
    """The ν = 0 closed forms over a batch against a loop of scalar closed-form solves.

    The batch (``solve_batch``, no C2) gives the grid rows and every measure; the loop only
    the rows (``granmix.solve(method="analytic", second_moment=False)``), so the ratio is a
    lower bound of what the batch saves against a loop that also found the measures."""
    n, n_loop = 10_000, int(os.environ.get("GRANMIX_BENCH_LOOP", 10_000)) // 4 or 1
    models = nu0_models(n)
    theta = np.concatenate([[0.0], np.geomspace(1e-4, THETA_MAX, 200)])
    solve_batch(models[:2], theta, second_moment=False)
    batch = median_time(lambda: solve_batch(models, theta, second_moment=False), 3)
    loop = median_time(lambda: [granmix.solve(m, theta, method="analytic", second_moment=False)
                                for m in models[:n_loop]], 1)
    return {"batch": (batch.wall / n, batch.cpu / n), "loop": (loop.wall / n_loop,
                                                                 loop.cpu / n_loop),
            "n": n, "n_loop": n_loop}


def four_case_axes(n):
    """About n/4 points per (nu, lam) case over alpha, beta, N, C0_0."""
    side = max(2, round((n / 4 / 9) ** (1 / 3)))
    return {"alpha": np.geomspace(0.1, 100, side), "beta": np.geomspace(0.01, 1, side),
            "daughters": [2, 3, 4, 5, 6, 8, 10, 12, 16], "c00": np.geomspace(1e-5, 1e-3, side)}


def bench_map():
    """The four-case map on 2 local processes (wall time), and serially on one thread (CPU
    time, which a loaded machine does not inflate)."""
    import numba

    n = int(os.environ.get("GRANMIX_BENCH_MAP", 1_000_000))
    axes = four_case_axes(n)
    total, cpu_total, points, status = 0.0, 0.0, 0, {}
    for nu in (0.0, 1.0):
        for lam in (0.0, 1.0):
            base = granmix.MixingModel(nu=nu, lam=lam)
            t0 = time.perf_counter()
            ds = parameter_map(base, axes, scheduler="processes", workers=2, progress=False,
                               chunk_size=2048)
            dt = time.perf_counter() - t0
            numba.set_num_threads(1)
            c0 = time.process_time()
            serial = parameter_map(base, axes, scheduler="serial", progress=False,
                                   chunk_size=2048)
            cpu = time.process_time() - c0
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
            for name in ds.data_vars:
                np.testing.assert_array_equal(ds[name].values, serial[name].values)
            total += dt
            cpu_total += cpu
            points += ds["mixing_time"].size
            status[(nu, lam)] = (dt, cpu, ds["mixing_time"].size)
    return total, cpu_total, points, status


def bench_workers():
    axes = {"beta": np.geomspace(0.01, 1, 100), "alpha": np.geomspace(1, 100, 100)}
    base = granmix.MixingModel(nu=1)
    times = {}
    for w in (1, 2):
        times[w] = median_time(lambda w=w: parameter_map(base, axes, scheduler="processes",
                                                         workers=w, progress=False), 3).wall
    return times


def _batch_table(b) -> list[str]:
    wall_loop, cpu_loop, (l_med, l_99, l_max) = b["loop"]
    rows = ["| | wall per point | CPU per point | ratio (wall, CPU) | C1 error (median) | "
            "C1 error (99 %) | C1 error (worst) | steps per point (mean, of them rejected) |",
            "|---|---|---|---|---|---|---|---|",
            f"| loop of solve_ivp (LSODA, rtol 1e-8) | {wall_loop * 1e3:.3f} ms | "
            f"{cpu_loop * 1e3:.3f} ms | 1 | {l_med:.1e} | {l_99:.1e} | {l_max:.1e} | |"]
    for rtol, (wall, cpu, (med, q99, worst), steps, rejected) in b["batch"].items():
        mark = " (equal accuracy)" if rtol == b["equal"] else ""
        mark += " (equal rtol)" if rtol == 1e-8 else ""
        rows.append(f"| solve_batch (rtol {rtol:g}){mark} | {wall * 1e3:.4f} ms | "
                    f"{cpu * 1e3:.4f} ms | {wall_loop / wall:.0f}×, {cpu_loop / cpu:.0f}× | "
                    f"{med:.1e} | {q99:.1e} | {worst:.1e} | {steps:.1f} ({rejected:.1f}) |")
    return rows


def main() -> str:
    b = bench_batch_vs_loop()
    closed = bench_closed_forms()
    total, cpu_total, points, status = bench_map()
    workers = bench_workers()
    full = total / points * 1e6
    full_cpu = cpu_total / points * 1e6 / 2
    load = os.getloadavg()[0]
    rows = [f"| ν = {nu:g}, λ = {lam:g} | {n} | {dt:.1f} s | {n / dt:,.0f} | "
            f"{cpu / n * 1e3:.3f} ms |" for (nu, lam), (dt, cpu, n) in status.items()]
    return "\n".join([
        "## Parameter maps at scale (`solve_batch`, `granmix map`, issue 14)",
        "",
        "Command: `.venv/bin/python benchmarks/run_all.py sweep` (environment "
        f"GRANMIX_BENCH_LOOP={b['n_loop']}, GRANMIX_BENCH_MAP={points} in this run); "
        f"{os.cpu_count()} cores, load average {load:.1f} at the end; medians of 3 unless "
        "said. Wall times grow with the load; CPU times of one thread much less so.",
        "",
        "**Batch solver against a loop of `solve_ivp`** (10^4 random ν = 1 points, λ ∈ {0, 1}, "
        "θ to 1e4 on 51 points, one core: numba threads = 1). The loop runs LSODA at rtol 1e-8 "
        f"on the raw C0, C1 equations over {b['n_loop']} of the points (one run). Accuracy: "
        "the largest relative error of C1 over θ, median and 99th percentile over "
        f"{b['n_ref']} points, against the scalar moment ODEs at rtol 3e-14, for both sides; "
        "equal accuracy: the loosest batch rtol whose median and worst error are no worse "
        "than the loop's.",
        "",
        *_batch_table(b),
        "",
        f"First call (compilation, or loading numba's on-disk cache): {b['first']:.1f} s, not "
        "included above.",
        "",
        f"**ν = 0 closed forms over a batch** ({closed['n']} random ν = 0 points, θ to 1e4 on "
        "201 points, rows and every measure) against a loop of scalar closed-form solves "
        f"(rows only, {closed['n_loop']} of the points): "
        f"{closed['batch'][1] * 1e3:.4f} ms against {closed['loop'][1] * 1e3:.3f} ms of CPU "
        f"per point, {closed['loop'][1] / closed['batch'][1]:.0f}× (wall "
        f"{closed['loop'][0] / closed['batch'][0]:.0f}×).",
        "",
        f"**Four-case map**: {points} points (α, β, N, C0_0; each of the four integer (ν, λ) "
        "cases) on local processes, 2 workers, chunks of 2048: "
        f"{total:.1f} s, so {full / 60:.1f} min per 10^6 points by proportion at this load. "
        f"Serially on one thread the same map takes {cpu_total:.1f} s of CPU, so "
        f"{full_cpu / 60:.1f} min per 10^6 points on 2 free cores. Both runs give identical "
        "numbers (checked).",
        "",
        "| case | points | wall time (2 processes) | points/s | CPU per point (1 thread) |",
        "|---|---|---|---|---|",
        *rows,
        "",
        "**1 against 2 local workers** (10^4 ν = 1 points, `--scheduler processes`): "
        f"{workers[1]:.2f} s against {workers[2]:.2f} s, a speed-up of "
        f"{workers[1] / workers[2]:.2f}×.",
    ])


if __name__ == "__main__":
    print(main())
