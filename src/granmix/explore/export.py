"""Exports of a view: the CSV of its curves and the ``granmix solve`` commands behind them.

Both are computed from the view's URL state alone (:class:`~.state.ExploreState`), so a
shared link and its exports agree. Figures are saved from the page itself (the plots' save
tool, PNG or SVG as chosen in the page).
"""

from __future__ import annotations

import numpy as np

from .. import io
from .compute import solve_state
from .presets import PRESETS
from .state import ExploreState


def view_curves(state: ExploreState) -> list[tuple[str, ExploreState, str | None]]:
    """(label, state, method) of every curve of the view: current, comparison, preset."""
    out = [("current", state, None)]
    if state.compare != "none":
        out.append((f"comparison ({state.compare})", state, state.compare))
    if state.preset:
        for label, s in PRESETS[state.preset].curve_states(state):
            out.append((f"{state.preset}: {label}", s, None))
    return out


def curves_csv(state: ExploreState) -> str:
    """All curves of the view in one CSV: a ``curve`` column, then ``granmix solve``'s."""
    blocks = []
    for label, s, method in view_curves(state):
        cols = solve_state(s, method)["columns"]
        n = len(cols["theta"])
        name = label.replace(",", ";")  # one CSV field
        blocks.append({"curve": np.array([name] * n, dtype=object), **cols})
    merged = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    return io.table_to_csv(merged)


def commands_text(state: ExploreState) -> str:
    """One ``granmix solve`` line per curve, each after a comment naming the curve."""
    lines = ["# granmix solve commands reproducing the curves of this granmix explore view"]
    for label, s, method in view_curves(state):
        lines += [f"# {label}", s.solve_command(method)]
    return "\n".join(lines) + "\n"


def export_handler():
    """The Tornado handler of ``/export/curves.csv`` and ``/export/commands.sh``."""
    from tornado.ioloop import IOLoop
    from tornado.web import RequestHandler

    from ..errors import GranmixError

    class ExportHandler(RequestHandler):
        async def get(self, what):
            try:
                state = ExploreState.from_query(self.request.arguments)
            except GranmixError as exc:
                self.set_status(400)
                self.write(f"error: {exc}\n")
                return
            fn = curves_csv if what == "curves.csv" else commands_text
            try:
                text = await IOLoop.current().run_in_executor(None, fn, state)
            except GranmixError as exc:
                self.set_status(400)
                self.write(f"error: {exc}\n")
                return
            self.set_header("Content-Type", "text/csv" if what.endswith(".csv")
                            else "text/plain")
            self.set_header("Content-Disposition", f'attachment; filename="{what}"')
            self.write(text)

    return ExportHandler
