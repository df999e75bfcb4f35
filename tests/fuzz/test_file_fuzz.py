"""Mutated dump files and CSV series: every reader returns data or refuses with a
GranmixError naming the file; nothing else escapes, nothing hangs, nothing non-finite
comes out."""

import signal
import warnings

import numpy as np
import pytest
from fuzz_strategies import csv_series_text, dump_text, mutated_text
from hypothesis import example, given

from granmix.errors import GranmixError
from granmix.fit.data import read_series
from granmix.particles import parse_dump, parse_table
from granmix.particles.clusters import tracer_clusters
from granmix.particles.indices import grid_indices

DUMP = dump_text(30, 0) + dump_text(30, 1).replace("TIMESTEP\n0", "TIMESTEP\n100")


@pytest.fixture
def time_limit():
    def alarm(signum, frame):
        raise AssertionError("reader hung for 20 s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _snapshots_or_refused(reader, text, name):
    """The reader's snapshots, each with finite positions and radii > 0, or [] when it refused
    the text with an error naming the file. Any warning fails the test."""
    try:
        snaps = reader(text.encode(), name)
    except GranmixError as exc:
        assert name in str(exc)
        return []
    for s in snaps:
        assert np.isfinite(s.positions).all() and (s.radius > 0).all()
    return snaps


@given(text=mutated_text(DUMP))
@example(text=DUMP.replace(" ", "\t"))
@example(text=DUMP.replace("ITEM: TIMESTEP\n0", "ITEM: TIME\ninf\nITEM: TIMESTEP\n0"))
def test_mutated_dump(text, time_limit):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for s in _snapshots_or_refused(parse_dump, text, "m.dump"):
            assert s.time is None or np.isfinite(s.time)
            tracer = s.types == 2
            try:
                tracer_clusters(s.positions, s.radius, tracer, 1.05, s.box_lo, s.box_length,
                                s.periodic)
                grid_indices(s.positions, tracer, 1.8, s.box_lo, s.box_length, s.periodic)
            except GranmixError:
                pass


TABLE = "step,id,type,x,y,z,radius\n" + "".join(
    f"{s},{i},{1 + i % 2},{i % 5}.5,{i // 5}.25,0.5,0.3\n" for s in (0, 10) for i in range(20))


@given(text=mutated_text(TABLE))
def test_mutated_particle_table(text, time_limit):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _snapshots_or_refused(parse_table, text, "m.csv")


@given(text=mutated_text(csv_series_text()))
def test_mutated_series(text, tmp_path_factory, time_limit):
    p = tmp_path_factory.mktemp("series") / "s.csv"
    p.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            series = read_series(p)
        except GranmixError as exc:
            assert "s.csv" in str(exc) or "column" in str(exc) or "time" in str(exc), exc
            return
        assert np.isfinite(series.t).all()
