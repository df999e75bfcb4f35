"""granmix compare's default run on the shipped replicate drums, and the moment ODEs'
right side with its rates built once (issue 12).

Run alone: ``cd benchmarks && PYTHONPATH=../src:. python run_all.py compare`` (about
1-2 minutes on a quiet machine). The CPU time of the default ``granmix compare`` (the four
integer moment cases, then the discrete twin of the best) on the example's
``drum-replicates`` is quoted against the single case ``--cases 0:1`` in the same process;
the moment solve against the same solve with the rates record rebuilt on every call.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from timing import median_time

from granmix import example_data, solve
from granmix.fit.compare import run as compare_run
from granmix.model import MixingModel
from granmix.solvers import moments


def _groups(folder: Path) -> list:
    files = sorted((folder / "replicates").glob("*.csv"))
    return [(g, [str(p) for p in files if p.name.startswith(g)]) for g in ("cohesive", "dry")]


def compare_speed() -> list[str]:
    with tempfile.TemporaryDirectory() as tmp:
        example_data.copy("drum-replicates", tmp)
        groups = _groups(Path(tmp))
        one = median_time(lambda: compare_run(groups, cases="0:1", progress=False), repeats=1)
        default = median_time(lambda: compare_run(groups, progress=False), repeats=1)
    r = default.result
    return [
        "| run | CPU s | wall s | compared case | p_same |",
        "|---|---|---|---|---|",
        f"| `--cases 0:1` | {one.cpu:.1f} | {one.wall:.1f} | {one.result.case} | "
        f"{one.result.p_same_text} |",
        f"| default (4 moment cases + discrete twin) | {default.cpu:.1f} | {default.wall:.1f} | "
        f"{r.case} | {r.p_same_text} |",
        "",
        f"default / single case, CPU: {default.cpu / one.cpu:.1f}x; target: default under "
        "~30 s of CPU",
    ]


def moments_speed(repeats: int = 21) -> list[str]:
    theta = np.linspace(0.0, 50.0, 200)
    rows = ["| case | cached ms | rebuilt ms | ratio |", "|---|---|---|---|"]
    fixed = moments._FixedModel
    for nu, lam in ((0, 0), (0, 1), (1, 0)):
        m = MixingModel(nu=nu, lam=lam, alpha=10.0, beta=0.05, c00=1e-3)
        cached = median_time(lambda m=m: solve(m, theta, method="moments"), repeats)
        moments._FixedModel = lambda model: model  # the model itself: rates on every call
        try:
            rebuilt = median_time(lambda m=m: solve(m, theta, method="moments"), repeats)
        finally:
            moments._FixedModel = fixed
        assert np.array_equal(cached.result.C1, rebuilt.result.C1)
        rows.append(f"| {nu}:{lam} | {1e3 * cached.cpu:.1f} | {1e3 * rebuilt.cpu:.1f} | "
                    f"{rebuilt.cpu / cached.cpu:.2f} |")
    return rows


def main() -> str:
    out = ["## granmix compare (issue 12, fifth round)", "",
           "Default compare on the shipped drum-replicates (2 + 2 series, S):", ""]
    out += compare_speed()
    out += ["", "Moment ODE solve, 200 points, medians of 21 (CPU):", ""]
    out += moments_speed()
    return "\n".join(out) + "\n"
