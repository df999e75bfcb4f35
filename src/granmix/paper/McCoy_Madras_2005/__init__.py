"""McCoy & Madras (2005), AIChE J. 51:406-414: Figures 2-6 and Table 1, reproduced.

The layout follows PySDM's paper examples:

* :mod:`.settings` — the figure families, Table 1 windows, claim parameters and the typo
  list, as named data;
* :mod:`.simulation` — a pure :func:`run` computing every number;
* :mod:`.claims` — the checks of the claims of the text;
* :mod:`.figures` — the figures (matplotlib imported there, inside functions);
* :mod:`.report` — table1.csv, table1.md, index.html and summary.json.

:func:`reproduce` wires them together; ``granmix paper --out DIR`` calls it.
"""

from __future__ import annotations

import time
from pathlib import Path

from ... import io
from ...errors import GranmixError
from . import settings
from .simulation import PaperRun, check_figures, run, steps

__all__ = ["reproduce", "run", "steps", "settings", "PaperRun"]


def reproduce(out="results/paper", *, figures=None, claims: bool = True, dpi: int = 110,
              formats=("png", "svg"), progress: bool | None = None) -> dict:
    """Recompute the paper and write its figures, Table 1 and the report into ``out``.

    Parameters
    ----------
    out : path
        Output directory, created if missing. Written: ``<figure>.png`` and ``.svg`` per
        figure, ``table1.csv``, ``table1.md``, ``index.html`` (self-contained) and
        ``summary.json``. Each file is written atomically.
    figures : iterable of str, optional
        Keys of :data:`.settings.FIGURES` (default: all).
    claims : bool
        Check the claims of the paper's text (:mod:`.claims`; most of the compute time).
    dpi : int
        Resolution of the PNG files.
    formats : tuple of str
        Figure formats; "png" is required (the report embeds it).
    progress : bool or None
        Show a tqdm progress bar on stderr: True always, False never, None when stderr is
        a terminal.

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    from tqdm import tqdm

    from ...model import check_int
    from . import figures as figures_mod
    from . import report

    keys = check_figures(figures)
    dpi = check_int("dpi", dpi, minimum=20)
    formats = tuple(formats)
    if "png" not in formats or not set(formats) <= {"png", "svg", "pdf"}:
        raise GranmixError(f"formats must include png (the report embeds it) and be among "
                           f"png, svg, pdf; got {', '.join(formats)}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise GranmixError(f"output directory {out} exists and is not a directory")
    try:
        io.make_directory(out)  # removed again if the run fails or is interrupted
    except OSError as exc:
        raise GranmixError(f"cannot create output directory {out}: {exc.strerror}") from None
    total = steps(keys, claims=claims) + len(keys) + 1
    disable = None if progress is None else not progress
    timings = {}
    t_start = time.perf_counter()
    with tqdm(total=total, desc="granmix paper", unit="step", disable=disable,
              leave=False) as bar:
        def tick(name):
            bar.set_postfix_str(str(name), refresh=False)
            bar.update(1)

        t0 = time.perf_counter()
        result = run(keys, claims=claims, progress=tick)
        timings["compute"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        files = figures_mod.save_figures(result, out, dpi=dpi, formats=formats, tick=tick)
        timings["figures"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        report.write_tables(result, out)
        timings["tables"] = time.perf_counter() - t0
        timings["total"] = time.perf_counter() - t_start
        summ = report.write_report(result, files, out, timings)
        tick("report")
    return summ
