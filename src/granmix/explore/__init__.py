"""``granmix explore``: the model in the web browser (a Bokeh server application).

* :mod:`.state` — :class:`ExploreState`, one view as plain data: URL query and the exact
  ``granmix solve`` command line.
* :mod:`.presets` — the paper's figure families, read from
  :mod:`granmix.paper.McCoy_Madras_2005.settings`.
* :mod:`.compute` — solutions, Table 1 asymptotes, maps and fits as picklable data.
* :mod:`.jobs` — computations that a newer request supersedes or the user cancels.
* :mod:`.app` — the Bokeh document; :mod:`.server` — the server; :mod:`.export` — CSV and
  commands.

Only :mod:`.app`, :mod:`.server` and :mod:`.export` import Bokeh or Tornado, so that the rest
of granmix starts without them.
"""

from __future__ import annotations

__all__ = ["ExploreState"]


def __getattr__(name):  # imported on first use: `granmix --help` reads only .server's defaults
    if name == "ExploreState":
        from .state import ExploreState

        return ExploreState
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
