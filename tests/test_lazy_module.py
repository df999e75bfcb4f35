"""numerics.lazy_module: a module executed on its first attribute read, once, even when
several threads read it at the same moment (the explorer's lanes are threads)."""

import sys
import threading

from granmix.numerics import lazy_module

THREADS = 8

#: A module that takes a while between its first and its last name, and counts its runs.
BODY = """
import time
FIRST = 1
RUNS.append(1)
time.sleep(0.2)
LAST = 2
"""


def test_threads_reading_a_lazy_module_at_once_all_see_it_whole(tmp_path, monkeypatch):
    name = "granmix_lazy_probe"
    (tmp_path / f"{name}.py").write_text("from granmix_lazy_runs import RUNS\n" + BODY)
    (tmp_path / "granmix_lazy_runs.py").write_text("RUNS = []\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for mod in (name, "granmix_lazy_runs"):
        monkeypatch.delitem(sys.modules, mod, raising=False)
    module = lazy_module(name)
    start = threading.Barrier(THREADS)
    seen, errors = [], []

    def read():
        start.wait()
        try:
            seen.append(module.LAST)
        except Exception as exc:  # a half-run module: AttributeError
            errors.append(repr(exc))

    threads = [threading.Thread(target=read) for _ in range(THREADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and seen == [2] * THREADS
    assert sys.modules["granmix_lazy_runs"].RUNS == [1]  # the body ran once
    assert sys.modules[name] is module and type(module).__name__ == "module"
    for mod in (name, "granmix_lazy_runs"):
        monkeypatch.delitem(sys.modules, mod, raising=False)


def test_an_imported_module_is_returned_as_it_is():
    import json

    assert lazy_module("json") is json
