"""Documentation: how long each tutorial takes to execute, against an empty notebook.

Each tutorial (docs/tutorials/*.py, jupytext) is executed by nbclient in a fresh kernel, as
the docs build does; the baseline is an empty one-cell notebook in a fresh kernel (the
kernel's start-up and shutdown), measured in the same process. Medians of ``REPEATS``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from timing import median_time  # noqa: E402

REPEATS = int(os.environ.get("GRANMIX_BENCH_REPEATS", "3"))


def _execute(nb):
    from nbclient import NotebookClient

    NotebookClient(nb, timeout=600, kernel_name="python3", allow_errors=False).execute()


def main() -> str:
    import jupytext
    import nbformat

    os.environ.setdefault("PYTHONPATH", str(ROOT / "src"))
    empty = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("1 + 1")])
    base = median_time(lambda: _execute(nbformat.from_dict(empty)), repeats=REPEATS)
    lines = ["## Documentation: tutorial execution", "",
             f"Baseline: an empty notebook in a fresh kernel, {base.wall:.2f} s wall (median "
             f"of {REPEATS}). Command: `python benchmarks/run_all.py docs`.", "",
             "| tutorial | wall [s] | × empty notebook | net of the kernel [s] |",
             "|---|---|---|---|"]
    for path in sorted((ROOT / "docs" / "tutorials").glob("t*.py")):
        text = path.read_text()
        t = median_time(lambda text=text: _execute(jupytext.reads(text, fmt="py:percent")),
                        repeats=REPEATS)
        lines.append(f"| {path.stem} | {t.wall:.2f} | {t.wall / base.wall:.1f} | "
                     f"{t.wall - base.wall:.2f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
