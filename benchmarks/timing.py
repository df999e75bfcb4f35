"""Shared timing helper of the benchmarks: medians of repeated runs, wall and CPU time."""

from __future__ import annotations

import statistics
import time
from typing import Any, NamedTuple


class Timing(NamedTuple):
    wall: float  #: median wall-clock seconds
    cpu: float  #: median CPU seconds of this process
    result: Any  #: what the last call returned


def median_time(fn, repeats: int = 5, setup=None) -> Timing:
    """Call ``fn()`` ``repeats`` times (after ``setup()``, untimed, if given); medians of wall
    and CPU time, and the last result."""
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        if setup is not None:
            setup()
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return Timing(statistics.median(walls), statistics.median(cpus), out)
