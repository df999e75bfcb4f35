"""Speed of ``granmix particles``: dump parsing, cluster analysis of 10^6 particles, and a
series of 200 snapshots of 2000 particles.

Targets (issue 8): parsing at >= 10^6 rows/s; the cluster analysis of one snapshot of 10^6
particles with one random relabelling in < 2 s (parsing excluded); 200 snapshots of 2000
particles, relabellings included, in < 10 s. Baselines measured in the same process: a
Python loop over lines for parsing, and the other contact-search strategy for clusters.

Run: ``.venv/bin/python benchmarks/run_all.py particles``.
"""

from __future__ import annotations

import io
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from granmix.particles import analyze_particles, grid_indices, parse_dump, parse_table
from granmix.particles.clusters import (
    ContactGraph,
    _components,
    components_scipy,
    random_relabellings,
)

COLUMNS = "id type x y z vx vy vz radius"


#: CPU seconds of this process per repeat, beside the wall-clock times (see main()).
CPU: list[float] = []


def median_time(fn, repeats=3):
    """Median wall-clock time of ``fn()``; the median CPU time goes to :data:`CPU`."""
    times, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    CPU.append(statistics.median(cpu))
    return statistics.median(times)


def cpu() -> str:
    return f"{CPU[-1]:.2f} s"


def lattice(kind: str, target: int, seed=0):
    """Jittered simple cubic (coordination 6) or fcc (12) lattice, nearest distance 1."""
    rng = np.random.default_rng(seed)
    if kind == "sc":
        n = round(target ** (1 / 3))
        g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
        pos = g.astype(float)
    else:
        n = round((target / 4) ** (1 / 3))
        g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
        basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
        pos = (g[:, None, :] + basis[None]).reshape(-1, 3) * np.sqrt(2)
    return pos + rng.normal(0, 0.01, pos.shape)


def dump_bytes(pos, types, step=0, radius=0.5) -> bytes:
    n = len(pos)
    df = pd.DataFrame({"id": np.arange(1, n + 1), "type": types, "x": pos[:, 0],
                       "y": pos[:, 1], "z": pos[:, 2], "vx": 0.0, "vy": 0.0, "vz": 0.0,
                       "radius": radius})
    lo, hi = pos.min(axis=0) - 1, pos.max(axis=0) + 1
    head = (f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS ff ff ff\n"
            + "".join(f"{a:.6g} {b:.6g}\n" for a, b in zip(lo, hi, strict=True))
            + f"ITEM: ATOMS {COLUMNS} \n")
    body = df.to_csv(sep=" ", header=False, index=False, float_format="%.6g",
                     lineterminator=" \n")
    return head.encode() + body.encode()


def python_loop_parse(data: bytes):
    """Baseline: split and convert line by line in Python."""
    lines = io.BytesIO(data).read().decode().split("\n")
    rows = []
    for line in lines[9:]:
        if line.strip():
            tok = line.split()
            rows.append((int(tok[1]), float(tok[2]), float(tok[3]), float(tok[4]),
                         float(tok[8])))
    return np.array(rows)


def bench_parse(out):
    rng = np.random.default_rng(0)
    n = 1_000_000
    pos = lattice("sc", n)
    data = dump_bytes(pos, rng.integers(1, 3, len(pos)))
    rows = len(pos)
    t = median_time(lambda: parse_dump(data, "bench"))
    c = CPU[-1]
    table = pd.DataFrame({"step": np.repeat([0, 100], rows // 2 + 1)[:rows],
                          "id": np.arange(rows), "type": rng.integers(1, 3, rows),
                          "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "radius": 0.5}
                         ).to_csv(index=False, float_format="%.6g").encode()
    tt = median_time(lambda: parse_table(table, "bench.csv"))
    ct = CPU[-1]
    small = dump_bytes(pos[:200_000], rng.integers(1, 3, 200_000))
    tb = median_time(lambda: python_loop_parse(small), repeats=1) * rows / 200_000
    out.append(f"| parse 10^6-row dump ({COLUMNS}, {len(data) / 1e6:.0f} MB) | "
               f"{t:.2f} s | {c:.2f} s | {rows / c / 1e6:.2f} M rows/s | Python loop: "
               f"{tb:.2f} s (x{tb / t:.1f}) |")
    out.append(f"| parse 10^6-row CSV table (step,id,type,x,y,z,radius; 2 snapshots, "
               f"{len(table) / 1e6:.0f} MB) | {tt:.2f} s | {ct:.2f} s | "
               f"{rows / ct / 1e6:.2f} M rows/s | |")


def clusters_once(pos, r, tracer, k, strategy) -> str:
    """Clusters of the tracers and of one random relabelling; returns the strategy used."""
    g = ContactGraph(pos, r, 1.05, strategy=strategy, labelled=2 * k)
    g.clusters(tracer)
    random_relabellings(g, k, 1, np.random.default_rng(2))
    return g.strategy


def bench_clusters(out):
    rng = np.random.default_rng(1)
    for kind, frac in (("sc", 0.2), ("fcc", 0.2), ("fcc", 0.5)):
        pos = lattice(kind, 1_000_000)
        n = len(pos)
        r = np.full(n, 0.5)
        tracer = rng.random(n) < frac
        k = int(tracer.sum())

        args = (pos, r, tracer, k)
        used = clusters_once(*args, "auto")
        t_auto = median_time(lambda a=args: clusters_once(*a, "auto"))
        c = CPU[-1]
        other = "all" if used == "subset" else "subset"
        t_other = median_time(lambda a=args, o=other: clusters_once(*a, o), repeats=1)
        out.append(f"| clusters + 1 relabelling, {n:,} particles ({kind}, "
                   f"{frac:.0%} tracers; auto = {used}) | {t_auto:.2f} s | {c:.2f} s | "
                   f"{n / c / 1e6:.2f} M particles/s | {other}: {t_other:.2f} s "
                   f"(x{t_other / t_auto:.1f}) |")
        if kind == "fcc" and frac == 0.5:
            g = ContactGraph(pos, r, 1.05, strategy="all")
            p = g.pairs[tracer[g.pairs[:, 0]] & tracer[g.pairs[:, 1]]]
            local = np.cumsum(tracer) - 1
            a, b = local[p[:, 0]], local[p[:, 1]]
            edges = (k, a, b)
            t_uf = median_time(lambda e=edges: _components(*e))
            c_uf = CPU[-1]
            t_sp = median_time(lambda e=edges: components_scipy(*e))
            out.append(f"| connected components, {k:,} tracers, {len(a):,} contacts (numba "
                       f"union-find) | {t_uf:.3f} s | {c_uf:.3f} s | | scipy csgraph: "
                       f"{t_sp:.3f} s (x{t_sp / t_uf:.1f}) |")
    pos = lattice("sc", 1_000_000)
    tracer = rng.random(len(pos)) < 0.2
    t = median_time(lambda: grid_indices(pos, tracer, 3.0))
    out.append(f"| Lacey + Danckwerts on the grid, {len(pos):,} particles | {t:.2f} s | "
               f"{cpu()} | {len(pos) / CPU[-1] / 1e6:.2f} M particles/s | |")


def bench_series(out):
    rng = np.random.default_rng(3)
    pos = lattice("sc", 2000)
    n = len(pos)
    with tempfile.TemporaryDirectory() as d:
        for s in range(200):
            types = np.where(rng.random(n) < 0.2, 2, 1)
            jitter = pos + rng.normal(0, 0.01, pos.shape)
            (Path(d) / f"dump{s:04d}.txt").write_bytes(dump_bytes(jitter, types, step=s * 100))
        res = {}
        for relabels in (1, 10):
            res[relabels] = (median_time(lambda r=relabels: analyze_particles(
                [d], 2, dt=1e-5, relabels=r, progress=False, cell=3.0), repeats=3), CPU[-1])
    (t10, c10), (t1, _) = res[10], res[1]
    out.append(f"| 200 snapshots x {n} particles, files read, 10 relabellings | "
               f"{t10:.2f} s | {c10:.2f} s | {200 / c10:.0f} snapshots/s | 1 relabelling: "
               f"{t1:.2f} s |")


def main() -> str:
    out = ["## granmix particles", "",
           "Wall-clock and CPU seconds of this process (medians of 3); on a shared machine"
           " the CPU time is what the code costs, and the rates use it.", "",
           "| measurement | wall | CPU | rate | baseline in the same run (wall) |",
           "|---|---|---|---|---|"]
    bench_parse(out)
    bench_clusters(out)
    bench_series(out)
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(main())
