"""Replicate drum runs of two cohesion levels, then granmix fit and granmix compare.

Usage (LIGGGHTS-PUBLIC 3.8 as ``liggghts`` on PATH, e.g. Debian's package)::

    python examples/drum/run_replicates.py --out results/drum-replicates       # ~2 minutes
    nice -n 10 python examples/drum/run_replicates.py --out results/drum-study \\
        --replicates 3 --nrev 8                          # the study: ~340 s of CPU

For each condition (``--condition NAME=COHESION``, default ``cohesive=6e4`` and ``dry=0``,
cohesion energy density in J/m^3) it runs ``--replicates`` drums (run_drum.simulate:
LIGGGHTS under ``nice -n 10``, then ``granmix particles``) that differ only in the seed with
which the bulk particles are inserted: each replicate settles into its own packing, so the
lump (the particles within 11 mm of one point) holds other particles in another arrangement.
The seeds are the primes above in.drum's, one per replicate, the same for every condition.
It writes into ``--out``::

    NAME/rep1/series.csv ...   each run (dumps, log, sizes.nc, particles.png)
    fit_NAME.json, fit_NAME.txt   granmix fit NAME/rep*/series.csv: the joint replicate
                                  fit (shared rates, an onset and lump per series) and the
                                  noise from the replicates' scatter beside sigma_*
    compare.json, compare.txt, compare.png
                                  granmix compare --group NAME FILES... for the first two
                                  conditions: p_same, ratios of tau, alpha, beta_eff, t50/t90
    timings.json                  wall and CPU seconds of every step
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import run_drum  # noqa: E402

#: in.drum's insertion seed; replicate k uses the k-th prime from here on.
FIRST_SEED = 32452867
DEFAULT_CONDITIONS = ("cohesive=6e4", "dry=0")


def is_prime(n: int) -> bool:
    if n < 2 or n % 2 == 0:
        return n == 2
    k = 3
    while k * k <= n:
        if n % k == 0:
            return False
        k += 2
    return True


def replicate_seeds(count: int, first: int = FIRST_SEED) -> list[int]:
    """The first ``count`` primes from ``first`` on (LIGGGHTS wants a prime above 10000)."""
    seeds, n = [], first
    while len(seeds) < count:
        if is_prime(n):
            seeds.append(n)
        n += 1
    return seeds


def condition(text: str) -> tuple[str, float]:
    """NAME=COHESION, e.g. cohesive=6e4 (J/m^3)."""
    name, sep, value = text.partition("=")
    try:
        if not sep or not name or not name.isidentifier():
            raise ValueError
        cohesion = float(value)
        if not cohesion >= 0:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"a condition is NAME=COHESION with a non-negative cohesion energy density in "
            f"J/m^3, e.g. dry=0; got {text!r}") from None
    return name, cohesion


def child_cpu_seconds() -> float:
    """CPU seconds (user + system) used so far by this process's finished children."""
    t = os.times()
    return t.children_user + t.children_system


def granmix_step(args, out: Path, text: Path) -> float:
    """Run ``python -m granmix ARGS`` in ``out``, its table to ``text`` (and the screen)."""
    cmd = [sys.executable, "-m", "granmix", *map(str, args)]
    print("$", " ".join(cmd[2:]), flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True)
    print(proc.stdout, end="")
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"granmix {args[0]} failed with status {proc.returncode}")
    text.write_text(proc.stdout)
    seconds = time.perf_counter() - t0
    print(f"  ({seconds:.1f} s)", flush=True)
    return seconds


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="results/drum-replicates", help="output folder")
    ap.add_argument("--replicates", type=int, default=2,
                    help="runs per condition (different insertion seeds)")
    ap.add_argument("--nrev", type=float, default=1, help="drum revolutions after marking")
    ap.add_argument("--condition", dest="conditions", type=condition, action="append",
                    metavar="NAME=COHESION",
                    help="a condition and its cohesion energy density in J/m^3 (repeatable; "
                         f"default: {' and '.join(DEFAULT_CONDITIONS)}); compare takes the "
                         "first two")
    ap.add_argument("--relabels", type=int, default=12,
                    help="random relabellings per snapshot (granmix particles -R)")
    ap.add_argument("--quantity", default="S",
                    help="measured quantities to fit (granmix fit --quantity)")
    ap.add_argument("--cases", default="0:0,0:1",
                    help="candidate rate laws of fit and compare (their --cases)")
    ap.add_argument("--bootstrap", type=int, default=200,
                    help="bootstrap resamples of compare's mixing times")
    ap.add_argument("--no-fit", action="store_true",
                    help="only run the drums and granmix particles")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.replicates < 2:
        print("run_replicates.py: error: --replicates must be at least 2 (the scatter "
              "between replicates needs two)", file=sys.stderr)
        return 2
    conditions = args.conditions or [condition(c) for c in DEFAULT_CONDITIONS]
    names = [n for n, _ in conditions]
    if len(set(names)) != len(names) or len(names) < 2:
        print("run_replicates.py: error: give at least two conditions with distinct names",
              file=sys.stderr)
        return 2
    exe = run_drum.find_liggghts()
    if exe is None:
        print("no LIGGGHTS executable (liggghts or lmp_*) on PATH; on Debian/Ubuntu: "
              "apt-get install liggghts", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    seeds = replicate_seeds(args.replicates)
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    series: dict[str, list[str]] = {}
    for name, cohesion in conditions:
        series[name] = []
        for k, seed in enumerate(seeds, start=1):
            t0, c0 = time.perf_counter(), child_cpu_seconds()
            path = run_drum.simulate(exe, out / name / f"rep{k}", nrev=args.nrev,
                                     cohesion=cohesion, seed=seed, relabels=args.relabels)
            timings[f"{name}/rep{k}"] = time.perf_counter() - t0
            cpu[f"{name}/rep{k}"] = child_cpu_seconds() - c0
            series[name].append(str(path.relative_to(out)))
    common = ["--quantity", args.quantity, "--cases", args.cases]
    if not args.no_fit:
        for name in names:
            c0 = child_cpu_seconds()
            timings[f"fit_{name}"] = granmix_step(
                ["fit", *series[name], *common, "--json", f"fit_{name}.json"], out,
                out / f"fit_{name}.txt")
            cpu[f"fit_{name}"] = child_cpu_seconds() - c0
        groups = [a for name in names[:2] for a in ("--group", name, *series[name])]
        c0 = child_cpu_seconds()
        timings["compare"] = granmix_step(
            ["compare", *groups, *common, "--bootstrap", args.bootstrap,
             "--json", "compare.json", "--plot", "compare.png"], out, out / "compare.txt")
        cpu["compare"] = child_cpu_seconds() - c0
    timings["total"] = sum(timings.values())
    cpu["total"] = sum(cpu.values())
    (out / "timings.json").write_text(json.dumps(
        {"replicates": args.replicates, "nrev": args.nrev, "seeds": seeds,
         "conditions": dict(conditions), "seconds": timings, "cpu_seconds": cpu},
        indent=1) + "\n")
    print(f"results in {out} ({timings['total']:.0f} s wall, {cpu['total']:.0f} s CPU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
