"""granmix compare's default run on the shipped replicate drums (issue 12).

Run alone: ``cd benchmarks && PYTHONPATH=../src:. python run_all.py compare`` (about
1-2 minutes on a quiet machine). The CPU time of the default ``granmix compare`` (the four
integer moment cases, then the discrete twin of the best) on the example's
``drum-replicates`` is quoted against the single case ``--cases 0:1`` in the same process.
(The fifth round's comparison of the moment solve with its rates rebuilt on every call is
gone with the solver's proxy of the model: the model now keeps its rates itself.)
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from timing import median_time

from granmix import example_data
from granmix.fit.compare import run as compare_run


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


def main() -> str:
    out = ["## granmix compare (issue 12, sixth round)", "",
           "Default compare on the shipped drum-replicates (2 + 2 series, S):", ""]
    out += compare_speed()
    return "\n".join(out) + "\n"
