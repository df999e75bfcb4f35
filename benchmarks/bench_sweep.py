"""Parameter map throughput: serial against all local cores and a local Dask cluster."""

from __future__ import annotations

import os

from timing import median_time

import granmix
from granmix.sweep import parameter_map


def main() -> str:
    base = granmix.MixingModel(nu=1, lam=0)
    axes = {"beta": [0.01 * 1.5 ** k for k in range(8)], "alpha": [1, 3, 10, 30, 100]}
    n = 40
    rows = []
    times = {}
    for scheduler in ("serial", "processes", "dask"):
        times[scheduler] = median_time(
            lambda s=scheduler: parameter_map(base, axes, scheduler=s, chunk_size=4,
                                              progress=False), 3).wall
        rows.append(f"| {scheduler} | {times[scheduler]:.2f} s | {n / times[scheduler]:.1f} | "
                    f"{times['serial'] / times[scheduler]:.2f} |")
    return "\n".join([
        "## Parameter maps (`granmix map`)",
        "",
        f"Command: `.venv/bin/python benchmarks/run_all.py sweep`; {n} points of the ν = 1, "
        f"λ = 0 moment ODEs (θ to 1e4), chunks of 4, {os.cpu_count()} cores; medians of 3 "
        "(the local Dask time includes starting its cluster).",
        "",
        "| scheduler | wall time | points/s | speed-up over serial |",
        "|---|---|---|---|",
        *rows,
    ])


if __name__ == "__main__":
    print(main())
