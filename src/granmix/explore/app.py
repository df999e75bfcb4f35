"""The explorer's Bokeh document: controls, the views and their callbacks.

:class:`Explorer` builds one session's document. Every control changes one field of an
:class:`~.state.ExploreState`; every change is written to the page's URL and starts the
computations it needs on :class:`~.jobs.Lane` threads (slow methods in a process), whose
results are drawn on the document's next tick. Models the browser test reads carry a
``name``: ``plot_C0``, ``plot_Cavg_norm``, ``plot_C1``, ``main_source`` (the curve, its
Table 1 lines and its horizon), ``law_C0``, ``law_Cavg_norm``, ``law_C1`` (the lines' legend
items), ``compare_source``, ``family_source``, ``data_source``, ``fit_source``, ``status``,
``error``, ``verdict``, ``progress``, ``cancel``, ``upload``, ``fit_button``, the sliders by
field name and ``preset``.
"""

from __future__ import annotations

import base64
import html
import math
import os
import tempfile
import urllib.parse
from pathlib import Path

import numpy as np
from bokeh.core.properties import field, value
from bokeh.layouts import column, row
from bokeh.models import (
    Button,
    CheckboxGroup,
    ColorBar,
    ColumnDataSource,
    CustomJS,
    CustomJSTickFormatter,
    Div,
    FileInput,
    Legend,
    LegendItem,
    LinearColorMapper,
    NumericInput,
    Pane,
    Range1d,
    SaveTool,
    Select,
    Slider,
    TabPanel,
    Tabs,
    TextInput,
)
from bokeh.models.dom import HTML
from bokeh.palettes import Category10_10, Viridis256
from bokeh.plotting import figure

from ..errors import GranmixError
from ..kernels import KERNELS
from ..model import PROCESSES
from . import compute
from .jobs import Lane
from .presets import PRESETS
from .state import (
    COMPARE_CHOICES,
    METHOD_CHOICES,
    SLOW_METHODS,
    ExploreState,
    snap_exponent,
    snap_log,
)

#: Log sliders: field -> (log10 start, log10 end, title).
LOG_SLIDERS = {"alpha": (-3.0, 4.0, "α (aggregation)"), "beta": (-3.0, 2.0, "β (breakage)"),
               "c00": (-6.0, 0.0, "C⁽⁰⁾₀ (initial clusters)")}
#: Methods fast enough (the closed forms: under 1 ms) to solve inside the slider's callback,
#: without the hop through a lane thread and back to the event loop. The moment ODEs
#: (30-100 ms) go to the lane like QMOM: while a slider is dragged, the values that arrive
#: during a solve are dropped but the newest, and the server keeps reading the page's
#: messages in the meantime.
INLINE_METHODS = ("analytic",)
#: Milliseconds a QMOM view must stay unchanged before its K + 1 error estimate runs.
CHECK_DELAY_MS = 400
#: Milliseconds the view must rest before the texts (status, export, address) follow it.
TEXT_DELAY_MS = 300
#: Milliseconds the view must rest before the log y axes fit its curves again (see
#: :data:`_RANGE_JS`).
REFIT_DELAY_MS = 400
_LOG_FORMAT = "return Number(Math.pow(10, tick).toPrecision(3)).toString()"
_WIDTH = 360
_QUANTITIES = tuple(compute.MEASURES)
_URL_JS = ("const q = cb_obj.html; "
           "window.history.replaceState(null, '', q ? '?' + q : window.location.pathname);")


def _empty_curve(overlays: bool = False) -> dict:
    names = ["theta", *_QUANTITIES]
    if overlays:
        names += [f"{q}_law" for q in _QUANTITIES] + ["horizon"]
    return {name: [] for name in names}


def _empty_band() -> dict:
    return {"theta": [], **{f"{q}_{end}": [] for q in _QUANTITIES for end in ("lo", "hi")}}


def _curve_columns(curve: dict, overlays: bool = False) -> dict:
    """The curve's θ and measures; with ``overlays``, also its Table 1 lines (``{q}_law``,
    NaN off the rows they cover) and its validity horizon (``horizon``: the first row, NaN
    after it, drawn by a span that skips NaN).

    All that a slider move changes on the three plots is then one data source, which Bokeh
    sends as one message that the page applies and repaints once (the kmc bands go apart).
    """
    theta = np.asarray(curve["theta"])
    cols = {"theta": theta, **{q: np.asarray(curve[q]) for q in _QUANTITIES}}
    if overlays:
        for q in _QUANTITIES:
            line = np.full(theta.size, np.nan)
            a = curve["asymptotes"].get(q)
            if a:
                line[a["rows"]] = a["y"]
            cols[f"{q}_law"] = line
        horizon = np.full(theta.size, np.nan)
        if curve["horizon"] is not None and theta.size:
            horizon[0] = curve["horizon"]
        cols["horizon"] = horizon
    return cols


def _band_columns(curve: dict) -> dict:
    """The kmc band of each measure, or NaN where a measure has none."""
    theta = np.asarray(curve["theta"])
    nan = np.full(len(theta), np.nan)
    cols = {"theta": theta}
    for q in _QUANTITIES:
        lo, hi = curve["bands"].get(q, (nan, nan))
        cols[f"{q}_lo"], cols[f"{q}_hi"] = np.asarray(lo), np.asarray(hi)
    return cols


#: The log y axes' ranges, set in the page when a curve's data arrive (no message of their
#: own, and one repaint with the data): from 1e-8 of the largest value (or the smallest, if
#: higher) up, [low/1.5, high·1.5]. While the view moves (a slider dragged), an axis that
#: holds the new values stays as it is, and one that does not grows to hold them; once the
#: view has rested for :data:`REFIT_DELAY_MS`, each axis fits its curves again unless it
#: holds them with less than a decade to spare at either end. A new range means new tick
#: labels, which make the plot lay itself out again and repaint all of its layers, delaying
#: the redraw; and axes that stay still while a slider is dragged show the curves move. The
#: models are found by name, not passed as arguments: a reference from a data source to the
#: plots would make their legends rebuild with every change of anything (see
#: :meth:`_figure`).
_RANGE_JS = """
const doc = cb_obj.document;
const fit = (resting) => {
  const [main, compare, family] = ["main_source", "compare_source", "family_source"].map(
    (name) => doc.get_model_by_name(name));
  for (const fig of doc.get_model_by_name("curves").children) {
    if (!fig.tags.includes("log_y")) continue;
    const q = fig.name.slice("plot_".length);
    let low = Infinity, high = 0;
    const scan = (col) => {
      for (const v of col ?? []) if (v > 0 && Number.isFinite(v)) {
        if (v < low) low = v;
        if (v > high) high = v;
      }
    };
    scan(main.data[q]);
    scan(compare.data[q]);
    for (const col of family.data[q] ?? []) scan(col);
    if (!(high > 0)) continue;
    low = Math.max(low, high * 1e-8);
    const r = fig.y_range;
    const holds = r.start > 0 && r.start <= low && high <= r.end;
    if (holds && (!resting || (low / r.start < 10 && r.end / high < 10))) continue;
    r.setv({start: low / 1.5, end: high * 1.5});
  }
};
fit(false);
clearTimeout(window.granmix_refit);
window.granmix_refit = setTimeout(() => fit(true), refit_ms);
"""


#: Run once in the page: two shortcuts through BokehJS (3.9) work that, on this page, changes
#: nothing at each repaint, 10–20 ms of the page's CPU per slider move together.
#:
#: - Every renderer's position style sheet is rewritten at every repaint, nearly always with
#:   the text it holds already; each rewrite makes the browser recompute the plot's styles,
#:   which the next style read then waits for (20–25 style recalculations per move). A rewrite
#:   that changes nothing is skipped; one that changes the sheet goes through as before.
#: - Every visual property (colour, width, font, ...) is first looked up as a CSS variable
#:   (``--bk-line-color`` and so on, for plots themed in CSS; about 850 reads per move). Neither
#:   BokehJS's own style sheets nor this page define one, so every lookup finds nothing and
#:   the model's value is used: the lookup is skipped.
_PAGE_JS = """
const sheet = Bokeh.require("core/dom").InlineStyleSheet?.prototype;
if (sheet && typeof sheet._update == "function" && !sheet._update.skips_unchanged) {
  const update = sheet._update;
  sheet._update = function (css) { if (this.el.textContent !== css) update.call(this, css); };
  sheet._update.skips_unchanged = true;
}
const visuals = Bokeh.require("core/visuals/visual").VisualProperties?.prototype;
if (visuals && typeof visuals._get_css_value == "function")
  visuals._get_css_value = () => "";
"""


#: A legend click hides or shows a stand-in (after this callback); its curve follows.
_FOLLOW_JS = """
setTimeout(() => stand_ins.forEach((s, i) => { curves[i].visible = s.visible; }));
"""


def _live_text(name, width, height):
    """An HTML text that changes with every move, and the pane that shows it.

    Its ``html`` is redrawn in place. A Div's new ``text`` would make Bokeh lay out the
    whole page again (20–100 ms of the browser's time here), which delays the next redraw
    of the curves.
    """
    text = HTML(html="", name=name)
    pane = Pane(elements=[text], styles={"width": f"{width}px", "height": f"{height}px",
                                         "overflow": "auto", "font-size": "13px"})
    return text, pane


def _set(model, **props):
    """Assign only the properties that change: every assignment is a message to the page."""
    for k, v in props.items():
        if getattr(model, k) != v:
            setattr(model, k, v)


def _update_columns(source, columns):
    """Give ``source`` the data ``columns``, sending the page only the columns that change
    (one message; θ, for one, stays the same while a slider moves)."""
    old = source.data
    if set(old) != set(columns) or any(len(old[k]) != len(v) for k, v in columns.items()):
        source.data = columns
        return
    changed = {k: v for k, v in columns.items()
               if not np.array_equal(old[k], v, equal_nan=True)}
    if changed:
        source.data.update(changed)


def _set_empty(source, empty):
    """Empty a data source unless it is empty already."""
    if any(len(v) for v in source.data.values()):
        source.data = empty


class Explorer:
    """One browser session of ``granmix explore``.

    Parameters
    ----------
    doc : bokeh.document.Document
        The session's document.
    data : MeasuredSeries, optional
        A series given with ``--data``, overlaid from the start.
    """

    def __init__(self, doc, data=None):
        self.doc = doc
        from tornado.ioloop import IOLoop

        self._loop = IOLoop.current()
        self._syncing = False
        self._notice = ""  # shown where the progress goes when nothing runs
        self._text_updates, self._text_timer = {}, None
        self.series = None
        self.fit_result = None
        self.curve = None
        self.compare_curve = None
        self._family_key = None
        self._tmpdir = tempfile.TemporaryDirectory(prefix="granmix-explore-")
        self.state, problem = self._initial_state()
        self.lanes = {
            "main": Lane("curve", self._later(self._show_main),
                         self._later(self._show_main_error), self._later(self._busy)),
            "compare": Lane("comparison", self._later(self._show_compare),
                            self._later(self._show_error), self._later(self._busy)),
            "family": Lane("preset", self._later(self._show_family),
                           self._later(self._show_error)),
            "fit": Lane("fit", self._later(self._show_fit), self._later(self._show_fit_error),
                        self._later(self._busy)),
            "map": Lane("map", self._later(self._show_map), self._later(self._show_error),
                        self._later(self._busy)),
            "check": Lane("QMOM error estimate", self._later(self._show_check),
                          self._later(self._show_error)),
        }
        self._build()
        if problem:
            self._show_error(f"link ignored: {problem}", None)
        if data is not None:
            self._set_series(data)
        doc.on_session_destroyed(self._destroyed)
        doc.add_periodic_callback(self._tick, 200)
        self._changed(recompute_family=True)

    # --- helpers -----------------------------------------------------------------------
    def _later(self, fn):
        """A callback for a lane thread: runs ``fn`` on the document's next tick.

        The lane thread wakes the server's event loop (Tornado's thread-safe
        ``add_callback``), which then schedules ``fn`` with the document lock held; Bokeh's
        ``add_next_tick_callback`` called from another thread alone waits for the loop's
        next wake-up.
        """
        def call(value, info):
            self._loop.add_callback(self.doc.add_next_tick_callback, lambda: fn(value, info))
        return call

    def _initial_state(self):
        args = {}
        ctx = self.doc.session_context
        if ctx is not None and ctx.request is not None:
            args = {k: v for k, v in ctx.request.arguments.items()}
        try:
            return ExploreState.from_query(args), None
        except GranmixError as exc:
            return ExploreState(), str(exc)

    def _destroyed(self, session_context):
        for lane in self.lanes.values():
            lane.close()
        self._tmpdir.cleanup()

    # --- layout ------------------------------------------------------------------------
    def _build(self):
        s = self.state
        self.main_source = ColumnDataSource(_empty_curve(overlays=True), name="main_source")
        self.compare_source = ColumnDataSource(_empty_curve(), name="compare_source")
        # the kmc bands: sent only when there is a band, not with every slider move
        self.band_sources = {k: ColumnDataSource(_empty_band(), name=f"{k}_band_source")
                             for k in ("main", "compare")}
        self.family_source = ColumnDataSource(
            {"xs": [], "label": [], "color": [], **{q: [] for q in _QUANTITIES}},
            name="family_source")
        self.law_items = {}  # the Table 1 lines' legend items, by quantity
        self.data_sources = {q: ColumnDataSource({"theta": [], "y": [], "label": []},
                                                 name=f"data_{q}") for q in _QUANTITIES}

        w = {}
        self.preset = Select(title="Preset: a figure family of the paper", name="preset",
                             value=s.preset, width=_WIDTH,
                             options=[("", "none")] + [(k, p.title) for k, p in PRESETS.items()])
        self.preset.on_change("value", lambda a, o, n: self._load_preset(n))
        for name, (lo, hi, title) in LOG_SLIDERS.items():
            w[name] = Slider(start=lo, end=hi, step=0.01, value=math.log10(getattr(s, name)),
                             title=title, name=name, width=_WIDTH,
                             format=CustomJSTickFormatter(code=_LOG_FORMAT))
            w[name].on_change("value", self._on(name, snap_log))
        w["daughters"] = Slider(start=2, end=30, step=1, value=s.daughters, name="daughters",
                                title="N (fragments per breakage)", width=_WIDTH)
        w["daughters"].on_change("value", self._on("daughters", int))
        w["nu"] = Slider(start=0, end=2, step=1 / 12, value=s.nu, name="nu", width=_WIDTH,
                         title="ν (breakage ∝ xᵛ)", format="0.000")
        w["nu"].on_change("value", self._on("nu", snap_exponent))
        w["lam"] = Slider(start=0, end=1, step=1 / 12, value=s.lam, name="lam", width=_WIDTH,
                          title="λ (attachment, detachment ∝ xᵏ; 2/3: at the surface)",
                          format="0.000")
        w["lam"].on_change("value", self._on("lam", snap_exponent))
        w["kernel"] = Select(title="kernel", options=list(KERNELS), value=s.kernel,
                             name="kernel", width=_WIDTH // 2 - 5)
        w["kernel"].on_change("value", self._on("kernel", str))
        w["q"] = NumericInput(title="q (kernel shape)", value=s.q, mode="float", name="q",
                              low=1e-3, width=_WIDTH // 2 - 5)
        w["q"].on_change("value", self._on("q", float))
        self.processes = CheckboxGroup(labels=list(PROCESSES), inline=True, name="processes",
                                       active=[i for i, p in enumerate(PROCESSES)
                                               if getattr(s, p)])
        self.processes.on_change("active", self._on_processes)
        w["method"] = Select(title="method", options=list(METHOD_CHOICES), value=s.method,
                             name="method", width=_WIDTH // 2 - 5)
        w["method"].on_change("value", self._on("method", str))
        w["compare"] = Select(title="compare with", options=list(COMPARE_CHOICES),
                              value=s.compare, name="compare", width=_WIDTH // 2 - 5)
        w["compare"].on_change("value", self._on("compare", str))
        w["particles"] = NumericInput(title="kmc particles", value=s.particles, mode="float",
                                      name="particles", width=_WIDTH // 3 - 5)
        w["particles"].on_change("value", self._on("particles", float))
        w["runs"] = NumericInput(title="kmc runs", value=s.runs, mode="int", name="runs",
                                 low=1, width=_WIDTH // 3 - 5)
        w["runs"].on_change("value", self._on("runs", int))
        w["seed"] = NumericInput(title="kmc seed", value=s.seed, mode="int", name="seed",
                                 low=0, width=_WIDTH // 3 - 5)
        w["seed"].on_change("value", self._on("seed", int))
        w["theta_min"] = NumericInput(title="θ min (log axis)", value=s.theta_min,
                                      mode="float", name="theta_min", width=_WIDTH // 3 - 5)
        w["theta_min"].on_change("value", self._on("theta_min", float))
        w["theta_max"] = NumericInput(title="θ max", value=s.theta_max, mode="float",
                                      name="theta_max", width=_WIDTH // 3 - 5)
        w["theta_max"].on_change("value", self._on("theta_max", float))
        w["points"] = NumericInput(title="points", value=s.points, mode="int", name="points",
                                   low=2, high=5000, width=_WIDTH // 3 - 5)
        w["points"].on_change("value", self._on("points", int))
        w["xscale"] = Select(title="θ axis", options=["log", "linear"], value=s.xscale,
                             name="xscale", width=_WIDTH // 2 - 5)
        w["xscale"].on_change("value", self._on("xscale", str))
        w["yscale"] = Select(title="y axes", options=["log", "linear"], value=s.yscale,
                             name="yscale", width=_WIDTH // 2 - 5)
        w["yscale"].on_change("value", self._on("yscale", str))
        self.widgets = w

        self.status, status = _live_text("status", _WIDTH, 190)
        self.accuracy, accuracy = _live_text("accuracy", _WIDTH, 36)
        self.comparison, comparison = _live_text("comparison", _WIDTH, 36)
        self.error = Div(name="error", width=_WIDTH, height=40, styles={"color": "#b00020"})
        self.progress, progress = _live_text("progress", _WIDTH - 90, 30)
        self.cancel = Button(label="Cancel", name="cancel", button_type="warning",
                             visible=False, width=80)
        self.cancel.on_click(self._cancel)
        self.url_state, url_state = _live_text("url_state", 0, 0)
        url_state.visible = False
        self.url_state.js_on_change("html", CustomJS(code=_URL_JS))
        self.export, export = _live_text("export", _WIDTH, 150)
        self.figure_format = Select(title="figure format of the plots' save tool",
                                    options=[("canvas", "PNG"), ("svg", "SVG")],
                                    value="canvas", name="figure_format", width=_WIDTH // 2)
        self.figure_format.on_change("value", lambda a, o, n: self._set_backend(n))

        controls = column(
            Div(text="<b>granmix explore</b> · McCoy &amp; Madras (2005)"), self.preset,
            w["alpha"], w["beta"], w["c00"], w["daughters"], w["nu"], w["lam"],
            row(w["kernel"], w["q"]), self.processes, row(w["method"], w["compare"]),
            row(w["particles"], w["runs"], w["seed"]),
            row(w["theta_min"], w["theta_max"], w["points"]), row(w["xscale"], w["yscale"]),
            row(progress, self.cancel), status, accuracy, comparison,
            self.error,
            export,
            self.figure_format,
            url_state, width=_WIDTH + 20)

        self.curves_panel = row(*self._figures(), name="curves")
        ranges = CustomJS(code=_RANGE_JS, args={"refit_ms": REFIT_DELAY_MS})
        for source in (self.main_source, self.compare_source, self.family_source):
            source.js_on_change("data", ranges)
        tabs = Tabs(tabs=[TabPanel(child=self.curves_panel, title="Curves"),
                          TabPanel(child=self._distribution_view(), title="Size distribution"),
                          TabPanel(child=self._map_view(), title="Parameter map"),
                          TabPanel(child=self._data_view(), title="Data & fit")], name="tabs")
        self.doc.add_root(row(controls, tabs))
        self.doc.js_on_event("document_ready", CustomJS(code=_PAGE_JS))
        self.doc.title = "granmix explore"

    def _figure(self, q, xscale, yscale, width=400, height=420):
        extra = {"y_range": Range1d(1e-8, 2.0)} if yscale == "log" else {}
        backend = self.figure_format.value if hasattr(self, "figure_format") else "canvas"
        p = figure(name=f"plot_{q}", title=compute.MEASURES[q], x_axis_type=xscale,
                   y_axis_type=yscale, width=width, height=height, output_backend=backend,
                   tags=["log_y"] if yscale == "log" else [], **extra,
                   tools="pan,wheel_zoom,box_zoom,reset,save", x_axis_label="θ")
        # the save tool downloads granmix_C1.png (or .svg, see figure_format) without asking
        # for a name
        p.select_one(SaveTool).filename = f"granmix_{q}"
        self.bands.setdefault("compare", []).append(
            p.varea("theta", f"{q}_lo", f"{q}_hi", source=self.band_sources["compare"],
                    fill_alpha=0.2, fill_color="darkorange", visible=False))
        self.bands.setdefault("main", []).append(
            p.varea("theta", f"{q}_lo", f"{q}_hi", source=self.band_sources["main"],
                    fill_alpha=0.2, visible=False))
        family = p.multi_line("xs", q, source=self.family_source, line_color="color",
                              line_width=1.2, line_alpha=0.8)
        styles = {"law": dict(line_dash="dashed", line_color="black", line_width=1.5),
                  "comparison": dict(line_dash="dotdash", line_color="darkorange",
                                     line_width=2.5),
                  "current": dict(line_width=2.5, line_color="#1f3b73"),
                  "measured": dict(size=7, color="crimson")}
        curves = {"law": p.line("theta", f"{q}_law", source=self.main_source, **styles["law"]),
                  "comparison": p.line("theta", q, source=self.compare_source,
                                       **styles["comparison"]),
                  "current": p.line("theta", q, source=self.main_source, **styles["current"])}
        curves["measured"] = p.scatter("theta", "y", source=self.data_sources[q],
                                       **styles["measured"])
        p.vspan(x="horizon", source=self.main_source, line_dash="dotted",
                line_color="firebrick", line_width=2)
        # The entries of the curves are drawn by stand-ins with data of their own, one NaN
        # row (drawn in the legend, nowhere on the plot), which never change: a legend
        # rebuilds its entries (and lays itself out again) whenever anything its items
        # refer to changes, data included.
        stand_ins = {k: (p.scatter if k == "measured" else p.line)(x=[math.nan], y=[math.nan],
                                                                   **styles[k])
                     for k in curves}
        law = LegendItem(label="Table 1", renderers=[stand_ins["law"]], name=f"law_{q}",
                         visible=False)
        self.law_items[q] = law
        legend = Legend(items=[LegendItem(label=field("label"), renderers=[family]), law,
                               LegendItem(label="comparison", renderers=[stand_ins["comparison"]]),
                               LegendItem(label="current", renderers=[stand_ins["current"]]),
                               LegendItem(label="measured", renderers=[stand_ins["measured"]])],
                        location="top_right" if q == "C0" else "bottom_left",
                        label_text_font_size="7pt", label_height=9, glyph_height=9, spacing=0,
                        padding=3, background_fill_alpha=0.5, click_policy="hide")
        # a click hides the stand-in; the curve follows it
        legend.js_on_event("legend_item_click", CustomJS(
            args={"stand_ins": list(stand_ins.values()), "curves": list(curves.values())},
            code=_FOLLOW_JS))
        p.add_layout(legend)
        # A move changes the curves' data only, and Bokeh then repaints the plot's primary
        # layer alone. What does not follow the data goes on the overlay layer, which is
        # repainted when a range, the layout or these renderers themselves change: the axes
        # (their tick labels), the title, the legend (it redraws a small canvas per entry)
        # and the stand-ins.
        for r in (*p.axis, p.title, legend, *stand_ins.values()):
            r.level = "overlay"
        return p

    def _set_backend(self, backend):
        """Draw the plots with ``backend`` ("canvas": PNG, or "svg"), which BokehJS reads
        only when it builds a plot's view (and its save tool exports): the plots are built
        again (:meth:`_figure` reads the choice)."""
        self._changed(rebuild=True)

    def _figures(self):
        self.bands = {}  # the kmc bands' renderers, drawn only when there is a band
        self.figures = {q: self._figure(q, self.state.xscale, self.state.yscale)
                        for q in _QUANTITIES}
        return list(self.figures.values())

    def _distribution_view(self):
        self.dist_source = ColumnDataSource({"size": [], "density": []}, name="dist_source")
        p = figure(name="plot_distribution", x_axis_type="log", y_axis_type="log",
                   width=560, height=380, x_axis_label="cluster size i (particles)",
                   y_axis_label="Cᵢ per unit size", title="size distribution (discrete method)")
        p.scatter("size", "density", source=self.dist_source, size=4)
        p.line("size", "density", source=self.dist_source)
        self.dist_slider = Slider(start=-3, end=4, step=0.01, title="θ",
                                  value=math.log10(self.state.dist_theta), name="dist_theta",
                                  format=CustomJSTickFormatter(code=_LOG_FORMAT), width=540)
        self.dist_slider.on_change("value", self._on("dist_theta", snap_log))
        self.dist_note = Div(width=540, text="Choose the discrete method (or compare with it) "
                                             "to see the cluster size distribution.")
        return column(self.dist_slider, p, self.dist_note)

    def _map_view(self):
        names = list(compute.MAP_PARAMETERS)
        self.map_x = Select(title="x parameter", options=names, value="alpha", width=150)
        self.map_y = Select(title="y parameter", options=names, value="beta", width=150)
        self.map_measure = Select(title="measure", options=list(compute.MAP_MEASURES),
                                  value="mixing_time", width=150)
        button = Button(label="Compute map (7 × 7)", name="map_button", width=160)
        button.on_click(self._compute_map)
        self.map_source = ColumnDataSource({"x": [], "y": [], "z": [], "w": [], "h": []},
                                           name="map_source")
        self.map_mapper = LinearColorMapper(palette=Viridis256, nan_color="lightgrey")
        p = figure(name="plot_map", width=560, height=460, tools="hover,save",
                   tooltips=[("x", "@x"), ("y", "@y"), ("value", "@z")],
                   x_axis_label="log10 α", y_axis_label="log10 β")
        p.rect("x", "y", "w", "h", source=self.map_source,
               fill_color={"field": "z", "transform": self.map_mapper}, line_color=None)
        p.add_layout(ColorBar(color_mapper=self.map_mapper), "right")
        self.map_plot = p
        self.map_note = Div(width=540, text="A map sweeps two parameters a decade either side "
                            "of their current values (granmix map); grey: undefined there.")
        return column(row(self.map_x, self.map_y, self.map_measure, button), p, self.map_note)

    def _data_view(self):
        self.upload = FileInput(accept=".csv,.txt", name="upload", width=300)
        self.upload.on_change("value", self._on_upload)
        self.quantity = TextInput(title="quantities (as granmix fit --quantity)", value="S",
                                  name="quantity", width=220)
        self.time_column = TextInput(title="time column", value="t", name="time_column",
                                     width=120)
        self.fit_button = Button(label="Fit (granmix fit)", name="fit_button",
                                 button_type="primary", width=160, disabled=True)
        self.fit_button.on_click(self._fit)
        self.data_note = Div(name="data_note", width=700,
                             text="Upload a measured series (CSV with a time column, e.g. the "
                                  "output of granmix particles).")
        self.verdict = Div(name="verdict", width=700)
        self.data_source = ColumnDataSource({"t": [], "y": [], "quantity": []},
                                            name="data_source")
        self.fit_source = ColumnDataSource({"xs": [], "ys": [], "label": [], "color": []},
                                           name="fit_source")
        p = figure(name="plot_data", width=700, height=380, y_axis_type="log",
                   x_axis_label="t (the series' unit)",
                   y_axis_label="z (1 − S for S; the quantity otherwise)",
                   title="measured series and fits")
        p.multi_line("xs", "ys", source=self.fit_source, line_color="color", line_width=2,
                     legend_field="label")
        p.scatter("t", "y", source=self.data_source, size=8, color="crimson",
                  legend_label="measured")
        p.legend.location = "bottom_left"
        return column(Div(text="<b>Measured series</b>"), row(self.upload),
                      row(self.quantity, self.time_column, self.fit_button), self.data_note,
                      self.verdict, p)

    # --- state changes -----------------------------------------------------------------
    def _on(self, field, convert):
        def callback(attr, old, new):
            if self._syncing or new is None:
                return
            try:
                value = convert(new)
            except (TypeError, ValueError):
                self._show_error(f"{field}: not a valid value: {new!r}", None)
                return
            self._update(**{field: value})
        return callback

    def _on_processes(self, attr, old, new):
        if not self._syncing:
            self._update(**{p: i in new for i, p in enumerate(PROCESSES)})

    def _update(self, **changes):
        """Apply ``changes`` to the state; on a bad value show why and keep the old one."""
        try:
            new = self.state.with_(**changes)
        except GranmixError as exc:
            self._show_error(str(exc), None)
            return
        old, self.state = self.state, new
        family_fields = ("preset", "theta_min", "theta_max", "points", "xscale")
        self._changed(recompute_family=any(getattr(old, f) != getattr(new, f)
                                           for f in family_fields),
                      rebuild=(old.xscale, old.yscale) != (new.xscale, new.yscale))

    def _load_preset(self, key):
        if self._syncing:
            return
        if not key:
            self._update(preset="")
            return
        try:
            self.state = ExploreState().with_(**PRESETS[key].changes,
                                              compare=self.state.compare)
        except GranmixError as exc:
            self._show_error(str(exc), None)
            return
        self._sync_widgets()
        self._changed(recompute_family=True, rebuild=True)

    def _sync_widgets(self):
        s = self.state
        self._syncing = True
        try:
            for name, wdg in self.widgets.items():
                v = getattr(s, name)
                wdg.value = math.log10(v) if name in LOG_SLIDERS else v
            self.processes.active = [i for i, p in enumerate(PROCESSES) if getattr(s, p)]
            self.preset.value = s.preset
        finally:
            self._syncing = False

    def _changed(self, recompute_family=False, rebuild=False):
        s = self.state
        query = urllib.parse.urlencode(s.to_query())
        self._defer(self.url_state, query)
        if rebuild:
            self.curves_panel.children = self._figures()
            # the next curve then reaches the new plots whole, and their axes fit it
            _set_empty(self.main_source, _empty_curve(overlays=True))
        self._show_export(query)
        for name in ("particles", "runs", "seed"):
            _set(self.widgets[name], visible="kmc" in (s.method, s.compare))
        _set(self.error, text="")
        self._notice = ""
        try:
            method = s.resolved_method()
        except GranmixError as exc:
            self._show_error(str(exc), None)
            return
        self.lanes["check"].cancel()
        if "qmom" in (method, s.compare):
            self.doc.add_timeout_callback(lambda: self._check(s), CHECK_DELAY_MS)
        else:
            self._defer(self.accuracy, "")
        self._solve_main(s, method)
        if s.compare != "none":
            self.lanes["compare"].submit(compute.compute_view, (s, s.compare),
                                         slow=s.compare in SLOW_METHODS, info=s.compare)
        else:
            self.lanes["compare"].cancel()
            self.compare_curve = None
            _set_empty(self.compare_source, _empty_curve())
            self._show_bands("compare", None)
            self._defer(self.comparison, "")
        if recompute_family or self._family_key != s.preset:
            self._family_key = s.preset
            if s.preset:
                self.lanes["family"].submit(compute.compute_family, (s,), info=s.preset)
            else:
                _set_empty(self.family_source, {"xs": [], "label": [], "color": [],
                                                **{q: [] for q in _QUANTITIES}})
        self._show_distribution()

    def _solve_main(self, s, method):
        """The main curve: the closed forms here and now, the rest on the main lane; a
        model the method cannot solve is refused at once, with the solver's reason."""
        why = compute.refusal(s, method)
        if why is not None or method in INLINE_METHODS:
            self.lanes["main"].cancel()
        if why is not None:
            self._show_main_error(why, None)
        elif method in INLINE_METHODS:
            try:
                self._show_main(compute.compute_view(s), method)
            except GranmixError as exc:
                self._show_main_error(str(exc), None)
        else:
            self.lanes["main"].submit(compute.compute_view, (s,), slow=method in SLOW_METHODS,
                                      info=method)

    def _show_export(self, query):
        q = f"?{query}" if query else ""
        cmd = html.escape(self.state.solve_command())
        self._defer(self.export, (
            "<b>Export</b>: "
            f'<a href="/export/curves.csv{q}" download>CSV</a> · '
            f'<a href="/export/commands.sh{q}" download>commands</a> · figures: the '
            "plots' save tool"
            "<br>Reproduce the current curve:"
            f'<pre style="white-space: pre-wrap; font-size: 11px">{cmd}</pre>'
            "The page's address holds the whole view: copy it to share."))

    # --- results -----------------------------------------------------------------------
    def _show_main(self, curve, info):
        """Draw a new main curve: one change of ``main_source`` (the curve, its Table 1
        lines and its horizon: one message, one repaint of each plot); the legends only
        where the laws change (ν, λ), the texts a moment later (:meth:`_defer`)."""
        self.curve = curve
        _update_columns(self.main_source, _curve_columns(curve, overlays=True))
        self._show_bands("main", curve)
        self._show_laws(curve["asymptotes"])
        parts = [f"<b>{curve['method']}</b>: {html.escape(curve['status'])}"]
        if curve["horizon"] is not None:
            parts.append(f"validity horizon θ = {curve['horizon']:.4g} (red dotted line): "
                         "past it the mean cluster is lighter than one particle and the "
                         "continuous model no longer describes whole clusters")
        if curve["stopped_at"] is not None:
            parts.append(f"stopped at θ = {curve['stopped_at']:.4g}: "
                         f"{html.escape(curve['message'])}")
        if curve["dispersal_time"] is not None:
            parts.append(f"all cluster mass dispersed at θ = {curve['dispersal_time']:.4g}")
        if not self.state.model().is_integer_case():
            parts.append("Table 1 covers ν, λ ∈ {0, 1} only: no asymptotes drawn")
        else:
            laws = "; ".join(f"{html.escape(a['law'].removeprefix('Table 1: '))}, "
                             f"{a['detail']}" for a in curve["asymptotes"].values())
            parts.append(f"dashed: Table 1's long-time laws, through the last point ({laws})")
        self._defer(self.status, "<br>".join(parts))
        self._show_difference()
        self._show_distribution()

    def _check(self, state):
        """The QMOM error estimate, once the view has stayed on ``state`` for a moment."""
        if state is self.state:
            self.lanes["check"].submit(compute.qmom_check, (state,), info=None)

    def _show_check(self, check, info):
        self._defer(self.accuracy,
                    f"QMOM error estimate (K = {check['nodes']} vs {check['nodes'] + 1} "
                    f"nodes): up to {check['C0']:.1e} relative in C⁽⁰⁾, {check['C1']:.1e} in "
                    "C⁽¹⁾ (a size, not a bound)")

    def _show_difference(self):
        if self.curve is None or self.compare_curve is None:
            self._defer(self.comparison, "")
            return
        d = compute.difference(self.curve, self.compare_curve)
        self._defer(self.comparison,
                    f"comparison ({self.compare_curve['method']}) differs from the current "
                    f"curve by up to {d['C0']:.2%} in C⁽⁰⁾, {d['C1']:.2%} in C⁽¹⁾ "
                    f"(relative, {d['rows']} rows)")

    def _show_main_error(self, message, info):
        """The current parameters have no curve: say why, and draw none (not a stale one)."""
        self.curve = None
        _set_empty(self.main_source, _empty_curve(overlays=True))
        self._show_bands("main", None)
        self._show_laws({})
        self._defer(self.status, "no curve for these parameters")
        self._show_error(message, info)

    def _show_compare(self, curve, info):
        self.compare_curve = curve
        _update_columns(self.compare_source, _curve_columns(curve))
        self._show_difference()
        self._show_bands("compare", curve)
        self._show_distribution()

    def _show_family(self, curves, info):
        colors = [Category10_10[i % 10] for i in range(len(curves))]
        data = {"xs": [c["theta"] for c in curves], "label": [c["label"] for c in curves],
                "color": colors}
        for q in _QUANTITIES:
            data[q] = [c[q] for c in curves]
        self.family_source.data = data
        self.family_curves = curves

    def _show_bands(self, which, curve):
        """The kmc band of the ``which`` curve ("main" or "compare"), or none."""
        has = curve is not None and bool(curve["bands"])
        for r in self.bands[which]:
            _set(r, visible=has)
        if has:
            self.band_sources[which].data = _band_columns(curve)
        else:
            _set_empty(self.band_sources[which], _empty_band())

    def _show_laws(self, asymptotes):
        """Each plot's legend entry of its Table 1 line: the law's name, shown only where
        there is a line (the name changes with ν, λ only, not while β or α move)."""
        for q, item in self.law_items.items():
            a = asymptotes.get(q)
            label = a["law"] if a else "Table 1"
            _set(item, label=value(label), visible=a is not None)

    def _defer(self, div, text):
        """Set a live text (:func:`_live_text`) once the view has rested for
        :data:`TEXT_DELAY_MS` and its curve has arrived: while a slider is dragged, the page
        spends its time on the curves, and the texts (status, export, address) follow when
        the drag pauses."""
        self._text_updates[div] = text
        if self._text_timer is not None:
            self.doc.remove_timeout_callback(self._text_timer)
        self._text_timer = self.doc.add_timeout_callback(self._flush_text, TEXT_DELAY_MS)

    def _flush_text(self):
        if self.lanes["main"].in_thread:  # the curve first: its solve is still on its way
            self._text_timer = self.doc.add_timeout_callback(self._flush_text, TEXT_DELAY_MS)
            return
        self._text_timer = None
        updates, self._text_updates = self._text_updates, {}
        for div, text in updates.items():
            _set(div, html=text)

    def _show_error(self, message, info):
        self.error.text = html.escape(f"error: {message}")

    def _busy(self, busy, info):
        self._tick()

    def _tick(self):
        running = [(lane.name, lane.busy) for lane in self.lanes.values() if lane.busy]
        if running:
            self.progress.html = "; ".join(
                f"computing {name} ({info}) … {t:.1f} s" for name, (t, info) in running)
            self.cancel.visible = True
        else:
            _set(self.progress, html=self._notice)
            _set(self.cancel, visible=False)

    def _cancel(self):
        stopped = [lane.name for lane in self.lanes.values() if lane.cancel()]
        self._notice = ("cancelled: " + ", ".join(stopped)) if stopped else ""
        self._tick()

    # --- distribution and map ----------------------------------------------------------
    def _show_distribution(self):
        curve = next((c for c in (self.curve, self.compare_curve)
                      if c is not None and c["distribution"] is not None), None)
        if curve is None:
            _set_empty(self.dist_source, {"size": [], "density": []})
            return
        d = curve["distribution"]
        k = int(np.argmin(np.abs(d["theta"] - self.state.dist_theta)))
        dens = d["density"][k]
        keep = dens > 0
        self.dist_source.data = {"size": d["size"][keep].astype(float), "density": dens[keep]}
        self.dist_note.text = (f"{curve['method']}: θ = {d['theta'][k]:.4g} (nearest grid point), "
                               f"{int(keep.sum())} occupied size classes; Cᵢ per unit size is "
                               "a section's clusters over its width.")

    def _compute_map(self):
        x, y, m = self.map_x.value, self.map_y.value, self.map_measure.value
        self.map_note.text = "computing the map …"
        self.lanes["map"].submit(compute.compute_map, (self.state, x, y, m), slow=True,
                                 info=f"{x} × {y}")

    def _show_map(self, result, info):
        lx, ly = np.log10(result["x"]), np.log10(result["y"])
        dx = float(lx[1] - lx[0]) if lx.size > 1 else 1.0
        dy = float(ly[1] - ly[0]) if ly.size > 1 else 1.0
        gx, gy = np.meshgrid(lx, ly)
        z = np.asarray(result["z"], dtype=float)
        self.map_source.data = {"x": gx.ravel(), "y": gy.ravel(), "z": z.ravel(),
                                "w": np.full(z.size, dx), "h": np.full(z.size, dy)}
        finite = z[np.isfinite(z)]
        if finite.size:
            self.map_mapper.low, self.map_mapper.high = float(finite.min()), float(finite.max())
        self.map_plot.xaxis.axis_label = f"log10 {result['x_name']}"
        self.map_plot.yaxis.axis_label = f"log10 {result['y_name']}"
        self.map_note.text = (f"{result['measure']} over {result['x_name']} × "
                              f"{result['y_name']} (granmix map, {result['method']}, θ up to "
                              f"{self.state.theta_max:g}); grey: not reached or undefined within "
                              "the θ range.")

    # --- measured data and fit ---------------------------------------------------------
    def _on_upload(self, attr, old, new):
        # the file's name arrives after its content, in the same message: read both later
        if new:
            self.doc.add_next_tick_callback(lambda: self._read_upload(new))

    def _read_upload(self, new):
        try:
            filename = self.upload.filename
        except ValueError:  # not set
            filename = ""
        name = Path(filename or "upload.csv").name or "upload.csv"
        path = Path(self._tmpdir.name) / name
        try:
            path.write_bytes(base64.b64decode(new))
            series = compute.read_upload(path, self.quantity.value.strip() or "S",
                                         self.time_column.value.strip() or "t",
                                         shown_name=name)
        except GranmixError as exc:
            self._set_series(None)
            self.data_note.text = f'<span style="color:#b00020">{html.escape(str(exc))}</span>'
            self._show_error(str(exc), None)
            return
        finally:
            if path.exists():
                os.unlink(path)
        self._set_series(series)

    def _set_series(self, series):
        self.series = series
        self.fit_result = None
        self.verdict.text = ""
        self.fit_source.data = {"xs": [], "ys": [], "label": [], "color": []}
        self.fit_button.disabled = series is None
        if series is not None:
            self.error.text = ""
            self.data_note.text = (f"{html.escape(Path(series.source).name)}: "
                                   f"{', '.join(series.quantities)} at {len(series.t)} times "
                                   f"({series.n_censored} censored). Press Fit.")
        self._show_data()

    def _show_data(self):
        """The series on the data plot, and on the θ plots at θ = t/τ (τ of the best fit)."""
        empty = {"theta": [], "y": [], "label": []}
        if self.series is None:
            self.data_source.data = {"t": [], "y": [], "quantity": []}
            for src in self.data_sources.values():
                src.data = empty
            return
        view = compute.series_view(self.series)
        t = view["t"]
        self.data_source.data = {
            "t": np.concatenate([t for _ in view["channels"]]),
            "y": np.concatenate([c["y"] for c in view["channels"]]),
            "quantity": sum(([c["quantity"]] * len(t) for c in view["channels"]), [])}
        tau = self.fit_result["tau"] if self.fit_result else 1.0
        by_plot = {q: dict(empty) for q in _QUANTITIES}
        for c in view["channels"]:
            by_plot[c["plot"]] = {"theta": t / tau, "y": c["y"],
                                  "label": [c["quantity"]] * len(t)}
        for q, src in self.data_sources.items():
            src.data = by_plot[q]

    def _fit(self):
        if self.series is None:
            return
        self.verdict.text = "fitting …"
        self.lanes["fit"].submit(compute.run_fit, (self.series,), slow=True, info="granmix fit")

    def _show_fit_error(self, message, info):
        self.verdict.text = f'<span style="color:#b00020">fit failed: {html.escape(message)}</span>'

    def _show_fit(self, result, info):
        self.fit_result = result
        rep = result["report"]
        names = list(result["curves"])
        colors = {n: Category10_10[i % 10] for i, n in enumerate(names)}
        xs, ys, labels, cols = [], [], [], []
        deltas = {_label(c): c.get("delta_aic", math.nan) for c in rep["cases"]}
        deltas["baseline"] = rep["baseline"].get("delta_aic", math.nan)
        for name, curves in result["curves"].items():
            for q, z in curves.items():
                xs.append(result["t"])
                ys.append(z)
                labels.append(f"{name} {q} (ΔQAIC {deltas.get(name, math.nan):.3g})")
                cols.append(colors[name])
        self.fit_source.data = {"xs": xs, "ys": ys, "label": labels, "color": cols}
        self.verdict.text = verdict_html(result)
        self._show_data()


def verdict_html(result: dict) -> str:
    """The fit's verdict as HTML: the ranking, and the ``verdict``/``within_noise`` keys
    of the report where it has them."""
    rep = result["report"]
    best = rep["best"]
    rows = []
    for c in sorted(rep["cases"], key=lambda c: c.get("delta_aic", math.inf)):
        rows.append(f"<tr><td>{html.escape(_label(c))}</td>"
                    f"<td>{c.get('delta_aic', math.nan):.3g}</td>"
                    f"<td>{html.escape(str(c.get('method', '')))}</td></tr>")
    rows.append(f"<tr><td>exponential</td><td>{rep['baseline'].get('delta_aic', math.nan):.3g}"
                "</td><td>baseline</td></tr>")
    out = [f"<b>Best fit: {html.escape(_best_text(best))}</b> (lowest QAIC); "
           f"τ = {result['tau']:.4g} (case {html.escape(result['tau_case'])}; t = τθ, Eq. 22: "
           "the series is drawn on the θ plots at t/τ)."]
    if "verdict" in rep:
        out.append(f"<b>verdict</b>: {html.escape(_text(rep['verdict']))}")
    if "within_noise" in rep:
        w = rep["within_noise"]
        out.append("<b>within noise</b>: " + ("not testable (no sigma given)" if w is None
                                               else "yes" if w else "no"))
    if rep.get("indistinguishable"):
        out.append("indistinguishable from it: " + ", ".join(
            f"{html.escape(_label(d))} (ΔQAIC {d.get('delta_aic', math.nan):.2g})"
            for d in rep["indistinguishable"]))
    out.append("<table><tr><th>case ν:λ</th><th>ΔQAIC</th><th>method</th></tr>"
               + "".join(rows) + "</table>")
    out.append("<details><summary>full report (granmix fit)</summary><pre>"
               + html.escape(result["text"]) + "</pre></details>")
    return "<br>".join(out)


def _label(case: dict) -> str:
    if case.get("label"):
        return str(case["label"])
    return f"{case['nu']:g}:{case['lam']:g}"


def _best_text(best: dict) -> str:
    if best.get("nu") is None:
        return str(best.get("label", "?"))
    return f"ν = {best['nu']:g}, λ = {best['lam']:g}"


def _text(value) -> str:
    if isinstance(value, dict):
        return "; ".join(f"{k}: {_text(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return ", ".join(_text(v) for v in value)
    return str(value)
