"""Start-up time of the ``granmix`` command, as a ratio to ``python -c "import numpy"``.

Each command is a fresh interpreter; medians of interleaved repeats, so a busy machine
slows the baseline and the commands alike.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

REPEATS = 9

COMMANDS = {
    'python -c "import numpy" (baseline)': [sys.executable, "-c", "import numpy"],
    "granmix --help": [sys.executable, "-m", "granmix", "--help"],
    "granmix solve --help": [sys.executable, "-m", "granmix", "solve", "--help"],
    "granmix map --help": [sys.executable, "-m", "granmix", "map", "--help"],
    "granmix solve --theta 0,1,10 --no-second-moment (closed form)":
        [sys.executable, "-m", "granmix", "solve", "--theta", "0,1,10", "--no-second-moment"],
    "granmix solve --theta 0,1,10 (closed form, with C2: the default)":
        [sys.executable, "-m", "granmix", "solve", "--theta", "0,1,10"],
}
#: Target of issues 14 and 18: a start under 0.5 s on a quiet machine, where the baseline
#: takes about 0.16 s, i.e. a ratio of about 3.


def measure(repeats: int = REPEATS) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    times: dict[str, list[float]] = {k: [] for k in COMMANDS}
    for _ in range(repeats):
        for name, argv in COMMANDS.items():
            t0 = time.perf_counter()
            subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, check=True)
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> str:
    load = os.getloadavg()[0]
    med = measure()
    base = med['python -c "import numpy" (baseline)']
    rows = "\n".join(f"| {k} | {v:.3f} | {v / base:.2f} |" for k, v in med.items())
    return ("## CLI start-up\n\n"
            f"Medians of {REPEATS} interleaved runs, each a fresh interpreter; load average "
            f"{load:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores.\n\n"
            "| command | wall s | ratio to import numpy |\n|---|---|---|\n" + rows + "\n")


if __name__ == "__main__":
    print(main())
