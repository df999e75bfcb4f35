"""Run every benchmark module (benchmarks/bench_*.py) and print their reports.

Each module defines ``main() -> str`` which runs its measurements (ratios against a
baseline measured in the same process, medians of repeats) and returns a Markdown block.
The blocks are also written to results/benchmarks.md; BENCHMARKS.md quotes them.
"""

from __future__ import annotations

import importlib.util
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent


def machine() -> str:
    import os

    return (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{platform.platform()}")


def main(argv=None) -> int:
    names = (argv or sys.argv)[1:]
    mods = sorted(HERE.glob("bench_*.py"))
    if names:
        mods = [m for m in mods if any(n in m.stem for n in names)]
    out = [f"# granmix benchmarks\n\nMachine: {machine()}\n"]
    for path in mods:
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        t0 = time.perf_counter()
        block = mod.main()
        out.append(block.rstrip() + f"\n\n_{path.name} ran in {time.perf_counter() - t0:.1f} s_\n")
        print(out[-1], flush=True)
    res = Path("results")
    res.mkdir(exist_ok=True)
    (res / "benchmarks.md").write_text("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
