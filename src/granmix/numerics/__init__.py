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
from types import ModuleType


def lazy_module(name: str) -> ModuleType:
    """The module ``name``, executed only when one of its attributes is first read.

    For a solver's compiled kernels (numba) and heavy numerical modules: importing the
    solver (to read its options) stays cheap, and the first solve pays the import. Uses
    :class:`importlib.util.LazyLoader`; an already imported module is returned as it is.
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None:  # pragma: no cover - a missing module of the package itself
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
