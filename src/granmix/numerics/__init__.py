"""Numerics that several solvers share, apart from the methods that use them.

* :mod:`.quadrature` — Gauss quadrature from moments (Wheeler, Golub-Welsch) with a
  noise-aware node count, and the compiled QMOM right side that uses it;
* :mod:`.log_moments` — the moment variables in log space (and the integral of C0) of the
  closed forms and the moment ODEs;
* :mod:`.fixed_pivot` — the fixed-pivot rule of the discrete size grid;
* :func:`lazy_module` — a module that is imported on its first use, so that reading a
  solver's declarations (``granmix solve --help``) does not compile or load numba code.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
from types import ModuleType


class _LazyModule(ModuleType):
    """A module whose code runs on the first read of one of its attributes.

    The first read takes the module's lock and runs the code; a read from another thread
    meanwhile waits for the whole module (Python 3.11's :class:`importlib.util.LazyLoader`
    turns the module into a plain one *before* running its code, so a second thread could
    read a half-run module and miss a name). A read from the running code itself (same
    thread) returns what is defined so far. The class becomes a plain module after the run,
    so later reads cost nothing more.
    """

    def __getattribute__(self, attr):
        if object.__getattribute__(self, "__class__") is _LazyModule:
            state = object.__getattribute__(self, "__spec__").loader_state
            with state["lock"]:
                if object.__getattribute__(self, "__class__") is _LazyModule \
                        and not state["running"]:
                    state["running"] = True
                    try:
                        object.__getattribute__(self, "__spec__").loader.exec_module(self)
                        self.__class__ = ModuleType
                    finally:
                        state["running"] = False
        return object.__getattribute__(self, attr)


def lazy_module(name: str) -> ModuleType:
    """The module ``name``, executed only when one of its attributes is first read.

    For a solver's compiled kernels (numba) and heavy numerical modules: importing the
    solver (to read its options) stays cheap, and the first solve pays the import. Safe for
    threads that read it at once (:class:`_LazyModule`); an already imported module is
    returned as it is.
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None:  # pragma: no cover - a missing module of the package itself
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    spec.loader_state = {"lock": threading.RLock(), "running": False}
    module = importlib.util.module_from_spec(spec)
    module.__class__ = _LazyModule
    return sys.modules.setdefault(name, module)
