"""Benchmark of ``granmix fit``: speed per case, noise-free recovery, model selection and the
50-trial coverage study of the standard errors (issue 7).

Speed targets: one moment-model case (nu = 1) on 100 points under 2 s; one QMOM case under
30 s. The baseline is one solve of the same case with the fit's solver options (rtol 1e-9;
closed forms without C2) on the same grid, measured in the same process: the ratio says how
many solves a fit costs.

Run: ``.venv/bin/python benchmarks/run_all.py fit`` (``GRANMIX_BENCH_QUICK=1`` for 10 trials
instead of 50; ``GRANMIX_BENCH_ONLY=likelihood`` for the issue-11 speed table alone;
``GRANMIX_BENCH_ONLY=drum`` for the example drum's default fit against the code of commit
:data:`DRUM_BASELINE_COMMIT`; ``GRANMIX_BENCH_ONLY=discrete`` for the issue-12 discrete
candidates' table alone).
"""

from __future__ import annotations

import os
import statistics

import numpy as np
from timing import median_time

import granmix
from granmix import fit as gf
from granmix.fit.cases import solver_options
from granmix.fit.synthetic import BASE_TIMES, BASE_TRUTH, coverage_study, synthetic_series

CASES = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]
REPEATS = 3


def _median_time(fn, repeats=REPEATS):
    return median_time(fn, repeats).wall


def speed() -> list[str]:
    rows = ["| case | method | quantities | times | fit [s] | one solve [s] | ratio |",
            "|---|---|---|---|---|---|---|"]
    designs = [((1.0, 0.0), ("S",)), ((1.0, 1.0), ("S",)), ((1.0, 0.0), ("S", "scale")),
               ((1.0, 1.0), ("S", "scale")), ((0.0, 0.0), ("S", "scale")),
               ((0.0, 1.0), ("S", "scale"))]
    if gf.qmom_available():
        designs += [((0.5, 2 / 3), ("S", "scale")), ((0.0, 2 / 3), ("S", "scale"))]
    for case, qs in designs:
        s = synthetic_series(*case, t=BASE_TIMES, quantities=qs, noise=0.05, seed=1,
                             **BASE_TRUTH)
        f = gf.fit_case(s, *case, c00=BASE_TRUTH["c00"])  # warm-up (numba, imports)
        t_fit = _median_time(lambda s=s, case=case: gf.fit_case(s, *case, c00=1e-4))
        model = granmix.MixingModel(nu=case[0], lam=case[1], alpha=10, beta=0.05, c00=1e-4)
        method = f.method
        opts = solver_options(method, 1e-9)
        t_solve = _median_time(lambda m=model, method=method, opts=opts: granmix.solve(
            m, BASE_TIMES / 2.0, method=method, **opts), repeats=5)
        rows.append(f"| {case[0]:g}:{case[1]:.3g} | {method} | {','.join(qs)} | "
                    f"{len(BASE_TIMES)} | {t_fit:.2f} | {t_solve:.4f} | {t_fit / t_solve:.0f} |")
    return rows


def recovery() -> list[str]:
    rows = ["| case | quantities | max relative error (noise-free) |", "|---|---|---|"]
    for case in CASES:
        s = synthetic_series(*case, t=BASE_TIMES, quantities=("intensity", "scale"),
                             **BASE_TRUTH)
        f = gf.fit_case(s, *case, c00=1e-4)
        err = max(abs(e.value / BASE_TRUTH[n] - 1) for n, e in f.params.items())
        rows.append(f"| {case[0]:g}:{case[1]:g} | intensity,scale | {err:.1e} |")
    return rows


def selection(trials: int) -> list[str]:
    rows = ["| generating case | trials | generating case best | best with dAIC > 10 over all "
            "others | median smallest dAIC |", "|---|---|---|---|---|"]
    for case in CASES:
        wins = clear = 0
        margins = []
        for k in range(trials):
            s = synthetic_series(*case, t=BASE_TIMES, quantities=("S", "scale"), noise=0.05,
                                 seed=100 + k, **BASE_TRUTH)
            r = gf.fit(s, CASES, c00=1e-4, progress=False)
            others = [r.delta_aic(c) for c in r.cases if c is not r.best]
            if (r.best.nu, r.best.lam) == case:
                wins += 1
                clear += min(others) > 10
                margins.append(min(others))
        med = f"{statistics.median(margins):.0f}" if margins else "-"
        rows.append(f"| {case[0]:g}:{case[1]:g} | {trials} | {wins} | {clear} | {med} |")
    # S alone, lambda = 1: identical predictions
    s = synthetic_series(0.0, 1.0, t=BASE_TIMES, quantities=("S",), noise=0.05, seed=3,
                         **BASE_TRUTH)
    r = gf.fit(s, CASES, c00=1e-4, progress=False)
    ind = ", ".join(f"{d['nu']:g}:{d['lam']:g}"
                    + (" (identical)" if d["identical_predictions"] else "")
                    for d in r.indistinguishable)
    rows.append("")
    rows.append(f"S alone from 0:1: best {r.best.label}, indistinguishable: {ind or 'none'}")
    return rows


def coverage(trials: int) -> list[str]:
    rows = ["| case | trials | within 2 se: tau | alpha | beta_eff | sd of z (tau, alpha, "
            "beta_eff) | time [s] |", "|---|---|---|---|---|---|---|"]
    for case in CASES:
        r = coverage_study(*case, trials=trials)
        c = r["coverage"]
        sd = ", ".join(f"{np.std(r['z_scores'][n]):.2f}" for n in ("tau", "alpha", "beta_eff"))
        rows.append(f"| {case[0]:g}:{case[1]:g} | {trials} | {c['tau']:.2f} | {c['alpha']:.2f} "
                    f"| {c['beta_eff']:.2f} | {sd} | {r['seconds']:.0f} |")
    return rows


def likelihood_speed() -> list[str]:
    """Issue 11: the likelihood fit (linear objective with sigma, goodness of fit, profile
    intervals of tau and t0) against the earlier log-space fit of the same data in the same
    process, on a drum-like design (81 times over 4 s, S and scale, the drum's noise at a lump
    of 400)."""
    from granmix.fit.synthetic import DRUM_NOISE

    times = np.linspace(0.0, 4.0, 81)
    rows = ["| case | method | onset | likelihood fit [s] | log-space fit [s] | ratio |",
            "|---|---|---|---|---|---|"]
    for case in CASES:
        truth = {"tau": 0.5, "alpha": 10.0 if case[0] == 0 else 2.0, "beta_eff": 0.05,
                 "c00": 1 / 400}
        s = synthetic_series(*case, t=times, quantities=("S", "scale"), seed=1,
                             sigma=DRUM_NOISE["sigma"], rho=DRUM_NOISE["rho"], **truth)
        s_log = s.with_objective("log")
        for onset in (0.0, "fit"):
            f = gf.fit_case(s, *case, c00=1 / 400, onset=onset)  # warm-up
            t_lin = _median_time(lambda s=s, case=case, onset=onset: gf.fit_case(
                s, *case, c00=1 / 400, onset=onset))
            t_log = _median_time(lambda s=s_log, case=case, onset=onset: gf.fit_case(
                s, *case, c00=1 / 400, onset=onset))
            rows.append(f"| {case[0]:g}:{case[1]:g} | {f.method} | {onset} | {t_lin:.2f} | "
                        f"{t_log:.2f} | {t_lin / t_log:.2f} |")
    return rows


def discrete_speed() -> list[str]:
    """Issue 12: one discrete (particle-resolved) case on 200 points at a lump of 400 (S and
    scale, the drum's noise, the onset fitted), against one solve of the same case in the same
    process (the ratio counts the solves a fit costs). The fit starts from the moment fit of
    the same (nu, lam), timed apart; both on one core (single-threaded BLAS and numba)."""
    from granmix.fit.discrete_case import fit_discrete_case, predict_discrete, warm_start
    from granmix.fit.synthetic import DRUM_NOISE, ar1_noise

    times = np.linspace(0.0, 60.0, 200)
    truth = {"tau": 2.0, "alpha": 10.0, "beta_eff": 0.05, "t0": 3.0}
    rows = ["| case | moment warm start [s] | discrete fit: wall [s] | CPU [s] | one solve: "
            "wall [s] | CPU [s] | ratio (CPU) | nfev |", "|---|---|---|---|---|---|---|---|"]
    rng = np.random.default_rng(1)
    for case in CASES:
        p = predict_discrete(*case, truth, np.maximum(times - truth["t0"], 0.0),
                             ["S", "scale"], 400)
        sig = DRUM_NOISE["sigma"]
        values = {"S": 1 - p.z["S"] - sig["S"] * ar1_noise(rng, times.size, DRUM_NOISE["rho"]),
                  "scale": p.z["scale"] + sig["scale"] * ar1_noise(rng, times.size,
                                                                   DRUM_NOISE["rho"])}
        s = gf.series_from_arrays(times, values, {q: np.full(times.size, sig[q])
                                                  for q in values})
        m = median_time(lambda s=s, case=case: gf.fit_case(s, *case, c00=1 / 400,
                                                           onset="fit"), 1)
        start = warm_start(m.result, s, "fit")
        d = median_time(lambda s=s, case=case, start=start: fit_discrete_case(
            s, *case, n0=400, onset="fit", start=start), 1)
        one = median_time(lambda case=case: predict_discrete(
            *case, truth, times, ["S", "scale"], 400), 3)
        rows.append(f"| d{case[0]:g}:{case[1]:g} | {m.wall:.2f} | {d.wall:.2f} | {d.cpu:.2f} | "
                    f"{one.wall:.3f} | {one.cpu:.3f} | {d.cpu / one.cpu:.0f} | "
                    f"{d.result.nfev} |")
    return rows


#: The fit at the start of the fourth round (main bb0d4c1: profile refits of stiff sets
#: by scipy's solve_ivp; the third round's baseline was 3a9b2da, before the batch).
DRUM_BASELINE_COMMIT = "bb0d4c1"
_DRUM_SCRIPT = """
import json, os, sys, time
import granmix.example_data as e
from granmix.fit import fit, read_series
s = read_series(e.path("drum-series"), "S")
t, c = time.perf_counter(), time.process_time()
r = fit(s, progress=False)
print(json.dumps({"wall": time.perf_counter() - t, "cpu": time.process_time() - c,
                  "load": os.getloadavg()[0], "best": r.best.label,
                  "verdict": r.verdict, "file": __import__("granmix").__file__}))
"""


def _baseline_source() -> str:
    """The src/ tree of :data:`DRUM_BASELINE_COMMIT`, extracted under results/."""
    import subprocess
    import tarfile
    from io import BytesIO
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    dest = root / "results" / f"bench_fit_baseline_{DRUM_BASELINE_COMMIT}"
    if not (dest / "src" / "granmix").is_dir():
        tar = subprocess.run(["git", "-C", str(root), "archive", DRUM_BASELINE_COMMIT, "src"],
                             check=True, capture_output=True).stdout
        dest.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=BytesIO(tar)) as tf:
            tf.extractall(dest, filter="data")
    return str(dest / "src")


def drum_speed(repeats: int = 3) -> list[str]:
    """``granmix fit`` with its defaults on the example drum series (what the explorer's Fit
    button runs), this code against :data:`DRUM_BASELINE_COMMIT`: each run a fresh process
    (imports and numba's cached code load excluded from the timed fit, which includes the
    first batch call), the two alternating so that they share the load."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    src_new = str(Path(__file__).resolve().parent.parent / "src")
    src_old = _baseline_source()
    runs = {"new": [], "baseline": []}
    cpu = {"new": [], "baseline": []}
    loads = []
    for _ in range(repeats):
        for name, src in (("new", src_new), ("baseline", src_old)):
            env = dict(os.environ, PYTHONPATH=src)
            out = subprocess.run([sys.executable, "-c", _DRUM_SCRIPT], env=env, check=True,
                                 capture_output=True, text=True).stdout
            rec = json.loads(out.strip().splitlines()[-1])
            runs[name].append(rec["wall"])
            cpu[name].append(rec["cpu"])
            loads.append(rec["load"])
            print(f"drum fit, {name}: {rec['wall']:.1f} s wall, {rec['cpu']:.1f} s CPU at "
                  f"load {rec['load']:.1f}; best {rec['best']}", file=sys.stderr, flush=True)
    med = {k: statistics.median(v) for k, v in runs.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    return ["| fit | median wall [s] | median CPU [s] | runs, wall [s] |", "|---|---|---|---|",
            f"| this code | {med['new']:.2f} | {med_cpu['new']:.2f} | "
            f"{', '.join(f'{v:.1f}' for v in runs['new'])} |",
            f"| baseline {DRUM_BASELINE_COMMIT} | {med['baseline']:.2f} | "
            f"{med_cpu['baseline']:.2f} | {', '.join(f'{v:.1f}' for v in runs['baseline'])} |",
            "", f"ratio this/baseline: wall {med['new'] / med['baseline']:.3f}, CPU "
            f"{med_cpu['new'] / med_cpu['baseline']:.3f}; load average during the runs "
            f"{min(loads):.1f}-{max(loads):.1f}"]


def main() -> str:
    if os.environ.get("GRANMIX_BENCH_ONLY") == "discrete":
        return "\n".join(["## granmix fit: discrete candidates (issue 12)", ""]
                         + discrete_speed()) + "\n"
    if os.environ.get("GRANMIX_BENCH_ONLY") == "drum":
        repeats = int(os.environ.get("GRANMIX_BENCH_REPEATS", "3"))
        return "\n".join(["## granmix fit: the example drum, default options", ""]
                          + drum_speed(repeats)) + "\n"
    if os.environ.get("GRANMIX_BENCH_ONLY") == "likelihood":
        return "\n".join(["## granmix fit: the likelihood (issue 11)", ""]
                         + likelihood_speed()) + "\n"
    quick = os.environ.get("GRANMIX_BENCH_QUICK") == "1"
    trials = 10 if quick else 50
    out = ["## granmix fit (issue 7)", "",
           "Design: the paper's base case (alpha = 10, (N-1) beta = 0.05, C0_0 = 1e-4) with "
           "tau = 2, 100 times geometric in t = 1..1000 (theta = 0.5..500, before the validity "
           "horizon), 5 % log-normal noise on 1 - S and on the scale; fits at rtol 1e-9. "
           "Medians of 3 runs.", "", "### Speed", ""]
    out += speed()
    out += ["", "### Noise-free recovery", ""] + recovery()
    out += ["", f"### Model selection ({trials // 5 if not quick else 2} seeded trials per "
            "case, S and scale, all four cases fitted)", ""]
    out += selection(max(trials // 5, 2))
    out += ["", f"### Coverage of the standard errors ({trials} seeded trials per case)", ""]
    out += coverage(trials)
    out += ["", "### The likelihood (issue 11)", ""] + likelihood_speed()
    out += ["", "### Discrete candidates (issue 12)", ""] + discrete_speed()
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(main())
