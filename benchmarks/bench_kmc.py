"""Exact stochastic simulation (method "kmc"): events per second, against a direct Gillespie.

Baseline: the textbook direct method (Gillespie 1977) compiled with numba as well, so that
the ratio measures the algorithm, not the language. Per event it computes every cluster's
propensities (i^λ for detachment and attachment, β i^ν for breakage), sums them and
finds the cluster by a linear search: O(M) work per event for M clusters. granmix's kernel
chooses by composition-rejection over dyadic size classes: O(1) for λ = ν = 0 and O(number
of classes) ≤ 24 otherwise. Both simulate the same model (same events and rates, same
Dirichlet-multinomial splits); a cross-check compares their ensemble means.

Timings are CPU seconds of this process (time.process_time, which is what "events per second
on one core" means on a shared machine) and wall seconds, medians of repeats.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np
from numba import njit

import granmix
from granmix.solvers import _kmc_numba as K
from granmix.solvers import kmc
from granmix.studies import kmc_scaling

FIG2 = dict(alpha=10.0, beta=0.05, daughters=2, nu=0.0, c00=1e-4, c10=1.0)
THETA = np.concatenate([[0.0], np.geomspace(1e-2, 1e4, 61)])


@njit(cache=True)
def gillespie_direct(cluster_size, clusters, particles, omega, det_on, att_on, alpha, beta,  # noqa: C901 - the baseline hot loop stays one compiled function
                     lam, nu, n_parts, family, q, theta, max_events, seed):
    """Straightforward direct-method Gillespie over a list of clusters (the baseline)."""
    np.random.seed(seed)
    rng = np.array([np.uint64(seed) + np.uint64(k) * np.uint64(0x9E3779B97F4A7C15)
                    for k in range(1, 5)])
    sz = np.empty(particles // 2 + n_parts, dtype=np.int64)
    sz[:clusters] = cluster_size
    m = clusters
    n_free = 0
    parts = np.empty(n_parts, dtype=np.int64)
    probs = np.empty(n_parts)
    suffix = np.empty(n_parts)
    out_m = np.zeros(theta.size, dtype=np.int64)
    out_free = np.zeros(theta.size, dtype=np.int64)
    t = 0.0
    k = 0
    events = 0
    while events < max_events:
        growth = 0.0
        brk = 0.0
        for p in range(m):
            growth += float(sz[p]) ** lam
            brk += float(sz[p]) ** nu
        r_det = det_on * growth
        r_att = att_on * n_free / omega * growth
        r_agg = alpha * m * (m - 1) / omega
        r_brk = beta * brk
        total = r_det + r_att + r_agg + r_brk
        t_next = t + np.random.exponential() / total if total > 0 else np.inf
        while k < theta.size and theta[k] < t_next:
            out_m[k] = m
            out_free[k] = n_free
            k += 1
        if k == theta.size:
            break
        t = t_next
        events += 1
        v = np.random.random() * total
        if v < r_det + r_att:
            target = (v if v < r_det else v - r_det) / (r_det if v < r_det else r_att) * growth
            acc = 0.0
            p = m - 1
            for j in range(m):
                acc += float(sz[j]) ** lam
                if acc > target:
                    p = j
                    break
            if v < r_det:
                if sz[p] == 2:
                    sz[p] = sz[m - 1]
                    m -= 1
                    n_free += 2
                else:
                    sz[p] -= 1
                    n_free += 1
            else:
                sz[p] += 1
                n_free -= 1
        elif v < r_det + r_att + r_agg:
            p1 = int(np.random.random() * m)
            p2 = int(np.random.random() * (m - 1))
            if p2 >= p1:
                p2 += 1
            sz[min(p1, p2)] = sz[p1] + sz[p2]
            sz[max(p1, p2)] = sz[m - 1]
            m -= 1
        else:
            target = (v - r_det - r_att - r_agg) / beta
            acc = 0.0
            p = m - 1
            for j in range(m):
                acc += float(sz[j]) ** nu
                if acc > target:
                    p = j
                    break
            s = sz[p]
            K.draw_split(s, n_parts, family, q, parts, probs, suffix, rng)
            if parts.max() < s:
                sz[p] = sz[m - 1]
                m -= 1
                for j in range(n_parts):
                    if parts[j] == 1:
                        n_free += 1
                    elif parts[j] >= 2:
                        sz[m] = parts[j]
                        m += 1
    return out_m, out_free, events


def baseline_run(spec, theta, seed, max_events=2**62):
    s, sys_ = spec, spec.system
    return gillespie_direct(sys_.cluster_size, sys_.clusters, sys_.particles, sys_.omega,
                            s.det_on, s.att_on, s.alpha, s.beta, s.lam, s.nu, s.n_parts,
                            s.family, s.q, theta, max_events, seed)


def timed(fn, repeats):
    cpu, wall, out = [], [], None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(cpu), statistics.median(wall), out


def kmc_rate(model, particles, theta, repeats=3, seed=1):
    spec = kmc.KernelSpec.of(model, kmc.System.of(model, particles))
    seeds = kmc.run_seeds(seed, repeats)[1]
    kmc.simulate(spec, theta[:2], seeds[0])  # load the compiled kernel

    it = iter(seeds)

    def one():
        _, _, counters = kmc.simulate(spec, theta, next(it))
        return counters

    cpu, wall, counters = timed(one, repeats)
    events = counters[:4].sum()
    proposals = events + counters[5]
    return events, proposals, cpu, wall


def baseline_rate(model, particles, theta, max_events, repeats=3):
    spec = kmc.KernelSpec.of(model, kmc.System.of(model, particles))
    baseline_run(spec, theta[:2], 1, 10)
    cpu, wall, out = timed(lambda: baseline_run(spec, theta, 7, max_events), repeats)
    return out[2], cpu, wall


def speed_table():
    rows = ["| case | P | θ range | events | granmix events/s (CPU) | wall s | "
            "direct Gillespie events/s (CPU) | ratio |", "|---|---|---|---|---|---|---|---|"]
    summary = {}
    for lam, label in ((0.0, "Fig. 2, λ = 0"), (2.0 / 3.0, "Fig. 2 kinetics, λ = 2/3")):
        model = granmix.MixingModel(**FIG2, lam=lam)
        for P in (10**5, 10**6, 10**7):
            events, proposals, cpu, wall = kmc_rate(model, P, THETA,
                                                    repeats=3 if P < 10**7 else 1)
            rate = events / cpu
            # the baseline over the same trajectory, cut at a budget of events where it
            # would take too long; its rate is measured over the events it did
            budget = int(min(events, {10**5: 1e6, 10**6: 3e5, 10**7: 1e5}[P]))
            b_events, b_cpu, _ = baseline_rate(model, P, THETA, budget, repeats=1)
            # granmix over the same first events, for a like-for-like ratio
            spec = kmc.KernelSpec.of(model, kmc.System.of(model, P))
            seed = kmc.run_seeds(1, 1)[1][0]

            def first_events(spec=spec, seed=seed, budget=budget):
                run = kmc.Run(spec, THETA, seed)
                run.advance(max_events=budget)
                return run.counters()

            c_cpu, _, c = timed(first_events, 3)
            same_rate = c[:4].sum() / c_cpu
            base = b_events / b_cpu
            extra = "" if lam == 0 else f" ({proposals / cpu:,.0f} proposals/s)"
            rows.append(f"| {label} | {P:.0e} | 0-1e4 | {events:,.0f} | {rate:,.0f}{extra} | "
                        f"{wall:.2f} | {base:,.0f} (first {b_events:,} events) | "
                        f"{same_rate / base:,.0f} |")
            summary[(lam, P)] = rate
    return "\n".join(rows), summary


def cross_check():
    """Ensemble means of the baseline and of granmix agree (same model, different code)."""
    model = granmix.MixingModel(**{**FIG2, "c00": 1e-2, "nu": 1.0}, lam=2.0 / 3.0)
    theta = np.array([0.0, 5.0, 20.0])
    R, P = 300, 2000
    spec = kmc.KernelSpec.of(model, kmc.System.of(model, P))
    runs = [baseline_run(spec, theta, 1000 + r) for r in range(R)]
    res = granmix.solve(model, theta, method="kmc", particles=P, runs=R, seed=5,
                        progress=False)
    out = []
    for q, base in (("C0", np.array([r[0] for r in runs]) / P),
                    ("C1", (P - np.array([r[1] for r in runs])) / P)):
        z = (base.mean(0) - res.columns()[q])[1:] / np.hypot(
            base.std(0, ddof=1)[1:] / math.sqrt(R), res.extra[f"{q}_sem"][1:])
        out.append(f"{q}: {z[0]:+.2f}, {z[1]:+.2f}")
    return (f"Cross-check (λ = 2/3, ν = 1, P = {P}, {R} runs each): baseline mean minus "
            f"granmix mean at θ = 5, 20, in standard errors: {'; '.join(out)}.")


def ensemble_demo(out_dir):
    model = granmix.MixingModel(**FIG2)
    t0 = time.perf_counter()
    res = granmix.solve(model, THETA, method="kmc", particles=10**6, runs=10, seed=2,
                        trajectories=True, progress=False)
    wall = time.perf_counter() - t0
    disc = None
    try:
        disc = granmix.solve(model, THETA, method="discrete")
    except granmix.GranmixError:
        pass
    from granmix.plotting.kmc import plot_ensemble

    axes = plot_ensemble(res, reference=disc).axes
    path = out_dir / "kmc_ensemble_fig2.png"
    axes[0].figure.savefig(path, dpi=120)
    return (f"`granmix solve --method kmc --particles 1e6 --runs 10 --seed 2 --theta-max 1e4 "
            f"--points 61 --log --theta-min 1e-2`: "
            f"Figure 2 case, 10 runs of 10^6 particles ({res.counters['events']:,} events) "
            f"in {wall:.1f} s wall on {res.settings['workers']} workers; figure "
            f"`{path}`."), res


def scaling(out_dir):
    model = granmix.MixingModel(alpha=2.0, beta=0.05, c00=0.1)
    theta = np.array([0.0, 2.0, 5.0, 10.0, 20.0])
    ref = granmix.solve(model, theta, method="discrete", mode="full", max_size=640,
                        rtol=1e-10)
    t0 = time.perf_counter()
    study = kmc_scaling.size_scaling(model, theta, [500, 1000, 2000, 4000, 8000], 16000, ref,
                             seed=11)
    wall = time.perf_counter() - t0
    from granmix.plotting.kmc import plot_size_scaling

    axes = plot_size_scaling(study, 4).axes
    path = out_dir / "kmc_size_scaling.png"
    axes[0].figure.savefig(path, dpi=120)
    lines = [f"Model α = 2, β = 0.05, N = 2, ν = λ = 0, C0_0 = 0.1 (clusters of 10), "
             f"against `method=\"discrete\", mode=\"full\", max_size=640`; 16000 runs per "
             f"size ({wall:.0f} s wall). Figure `{path}`.", ""]
    for col in (3, 4):
        lines += [study.table(col), ""]
        fits = []
        for q in ("C0", "C1"):
            b, bse = study.exponent("bias", q, col)
            s, _ = study.exponent("spread", q, col)
            fits.append(f"{q}: bias ∝ Ω^({b:.2f} ± {bse:.2f}), spread ∝ Ω^({s:.3f})")
        lines += ["Fitted exponents at θ = %g: " % theta[col] + "; ".join(fits) + ".", ""]
    return "\n".join(lines)


def main() -> str:
    out_dir = Path("results")
    out_dir.mkdir(exist_ok=True)
    table, summary = speed_table()
    demo, _ = ensemble_demo(out_dir)
    lines = [
        "## Stochastic simulation (method `kmc`)",
        "",
        "Command: `.venv/bin/python benchmarks/run_all.py kmc`. Figure 2 case: α = 10, "
        "β = 0.05, N = 2 (random binary), ν = 0, C0_0 = 1e-4 (clusters of 10^4), θ from 0 "
        "to 10^4; one run, one core, medians of 3 repeats (1 at P = 10^7). Events are the "
        "accepted ones (detachment, attachment, aggregation, breakage); for λ > 0 the "
        "proposals include the rejected ones of the class majorants. The baseline is the "
        "direct method over a list of clusters, compiled with numba, timed over the first "
        "events of the same run (its O(M) cost per event grows as M does); the ratio "
        "compares both over those same first events.",
        "",
        table,
        "",
        f"Targets: ≥ 1e7 events/s at λ = 0 (measured {summary[(0.0, 10**6)]:,.0f} at "
        f"P = 10^6, {summary[(0.0, 10**7)]:,.0f} at 10^7); ≥ 2e6 at λ = 2/3 (measured "
        f"{summary[(2 / 3, 10**6)]:,.0f} at 10^6, {summary[(2 / 3, 10**7)]:,.0f} at 10^7).",
        "",
        demo,
        "",
        cross_check(),
        "",
        "### System size: bias ∝ 1/Ω, spread ∝ Ω^-1/2",
        "",
        scaling(out_dir),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
