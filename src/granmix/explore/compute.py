r"""The numbers behind each view: solutions, Table 1 asymptotes, maps and fits.

Every function here takes plain data (an :class:`~.state.ExploreState`, a path) and returns
plain, picklable dicts of NumPy arrays, so that the explorer can run it in a thread or, for
the slow methods, in a separate process it can stop. Nothing here imports Bokeh.

The curves are :func:`granmix.solve` at the state's parameters, θ grid and solver options:
the same call that the exported ``granmix solve`` command makes.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from ..metrics import table1
from .state import ExploreState

#: The three measures drawn against θ, with their axis titles.
MEASURES = {"C0": "scaled cluster number C⁽⁰⁾",
            "Cavg_norm": "scale of segregation Cᵃᵛᵍ/Cᵃᵛᵍ₀",
            "C1": "intensity of segregation C⁽¹⁾"}
#: Columns of the exported CSV, those of ``granmix solve``'s CSV.
EXPORT_COLUMNS = ("theta", "C0", "C1", "S", "Cavg", "Cavg_norm")
#: Fraction of a log θ range (decades from its end) over which a Table 1 law is drawn.
ASYMPTOTE_DECADES = 2.0
#: Set while the server's :func:`warm_up` runs: solves wait for it. The solvers load some
#: modules on first use (:func:`granmix.numerics.lazy_module`), which Python 3.11 does not
#: make safe for two threads at once; the explorer's lanes are threads. (A flag polled, not
#: a lock waited on: a lane's thread can be stopped by an exception at any bytecode, which
#: must not leave a lock held.)
_WARMING = threading.Event()


def solve_state(state: ExploreState, method: str | None = None) -> dict:
    """Solve ``state`` (with ``method`` instead of the state's own, if given).

    Returns
    -------
    dict
        ``theta``, ``C0``, ``C1``, ``Cavg_norm`` (arrays), ``method`` (the solver that ran),
        ``status``, ``message``, ``horizon``, ``stopped_at``, ``bands`` (``{q: (lo, hi)}`` for
        kmc), ``distribution`` (``theta``, ``size``, ``density`` C_i/width for discrete, else
        None) and ``command`` (the ``granmix solve`` line).
    """
    from ..solvers import solve

    _after_warm_up()
    name = state.resolved_method(method)
    result = solve(state.model(), state.theta(), method=name, **state.solver_options(name))
    out = {"theta": result.theta, "C0": result.C0, "C1": result.C1,
           "Cavg_norm": result.Cavg_norm, "method": result.method, "status": result.status,
           "message": result.message, "horizon": result.horizon,
           "stopped_at": result.stopped_at, "dispersal_time": result.dispersal_time,
           "command": state.solve_command(name), "bands": {}, "distribution": None,
           "columns": {k: v for k, v in result.columns().items() if k in EXPORT_COLUMNS}}
    for q in MEASURES:
        if f"{q}_lo" in result.extra:
            out["bands"][q] = (np.asarray(result.extra[f"{q}_lo"]),
                               np.asarray(result.extra[f"{q}_hi"]))
    if result.distribution is not None:
        d = result.distribution
        out["distribution"] = {"theta": np.asarray(d["theta"]), "size": np.asarray(d["size"]),
                               "density": np.asarray(d.values) / np.asarray(d["width"])}
    return out


def refusal(state: ExploreState, method: str | None = None) -> str | None:
    """Why the solver of ``method`` (the state's own if None) cannot solve the state's model,
    in the words of :func:`granmix.solve`'s error; None when it can."""
    from ..solvers import get_solver

    name = state.resolved_method(method)
    reason = get_solver(name).supports(state.model())
    return None if reason is None else f"method {name!r} cannot solve this model: {reason}"


def _after_warm_up() -> None:
    """Return once :func:`start_warm_up`'s warm-up has finished (at once if none runs)."""
    while _WARMING.is_set():
        time.sleep(0.01)


def start_warm_up() -> threading.Thread:
    """Run :func:`warm_up` on a thread; the solves of this module wait until it is done."""
    _WARMING.set()
    thread = threading.Thread(target=warm_up, name="granmix-explore-warm-up", daemon=True)
    thread.start()
    return thread


def warm_up() -> None:
    """Solve a small case with each in-thread method once, so that the modules they import
    are loaded before any computation can be superseded (:mod:`.jobs`) and before two
    lanes can load one at the same time."""
    from ..solvers import solve

    try:
        for lam, method in ((0.0, "analytic"), (0.0, "moments"), (2 / 3, "qmom")):
            state = ExploreState(lam=lam, points=5, theta_max=10.0)
            solve(state.model(), state.theta(), method=method,
                  **state.solver_options(method))
    finally:
        _WARMING.clear()


def asymptotes(state: ExploreState, curve: dict) -> dict:
    r"""Table 1's long-time laws of ``curve``'s model, as lines over the end of the θ range.

    For ν, λ ∈ {0, 1} (:func:`granmix.metrics.table1`, the laws' exponents, rates and limits
    as data): a power law :math:`y \propto \theta^p` and an exponential
    :math:`y \propto e^{-k\theta}` are drawn through the last computed point of the curve
    (Table 1 gives the law, not its prefactor); a limit is drawn at its value. Each line is
    evaluated on the curve's own θ rows over the end of the range (the last
    :data:`ASYMPTOTE_DECADES` decades on a log axis, the last half on a linear one), so
    that it travels to the page in the curve's data source, as columns of equal length.

    Returns
    -------
    dict
        ``{quantity: {"theta", "y", "rows", "law", "detail"}}``: ``rows`` are the indices of
        ``theta`` in the curve's θ grid; ``law`` names the law (the legend's text, the same
        while a slider moves), ``detail`` gives its exponent, rate or limit at these
        parameters; empty when Table 1 does not cover ν, λ.
    """
    if not state.model().is_integer_case():
        return {}
    laws = table1(state.nu, state.lam, state.model())
    theta = np.asarray(curve["theta"])
    out = {}
    for q, law in laws.items():
        y = np.asarray(curve[q])
        ok = (theta > 0) & (y > 0) & np.isfinite(y)
        if not ok.any():
            continue
        k = int(np.nonzero(ok)[0][-1])
        t_end, y_end = float(theta[k]), float(y[k])
        t_start = t_end / (10 ** ASYMPTOTE_DECADES if state.xscale == "log" else 2.0)
        rows = np.nonzero((theta >= t_start) & (np.arange(theta.size) <= k))[0]
        t = theta[rows]
        if law.kind == "power":
            line = y_end * (t / t_end) ** law.value
            text, detail = f"Table 1: {q} ~ {law.text}", f"exponent {law.value:g}"
        elif law.kind == "exp_rate":
            with np.errstate(over="ignore"):
                line = y_end * np.exp(-law.value * (t - t_end))
            text, detail = f"Table 1: {q} ~ {law.text}", f"rate {law.value:.4g}"
        else:
            if not (math.isfinite(law.value) and law.value > 0):
                continue
            line = np.full_like(t, law.value)
            text, detail = f"Table 1: {q} → {law.text}", f"limit {law.value:.4g}"
        keep = np.isfinite(line) & (line > 0)
        out[q] = {"theta": t[keep], "y": line[keep], "rows": rows[keep], "law": text,
                  "detail": detail}
    return out


def compute_view(state: ExploreState, method: str | None = None) -> dict:
    """:func:`solve_state` plus its Table 1 asymptotes (key ``asymptotes``)."""
    curve = solve_state(state, method)
    curve["asymptotes"] = asymptotes(state, curve)
    return curve


def qmom_check(state: ExploreState, method: str | None = None) -> dict:
    """The K vs K + 1 node difference of a QMOM curve (its error estimate), as relative sizes.

    Returns ``{"C0": max |ΔC0|/C0, "C1": max |ΔC1|/C1, "nodes": K}`` over the rows where
    the values are positive: an estimate of the error's size, not a bound (the convergence
    in K is algebraic for fractional λ; :mod:`granmix.solvers.qmom`).
    """
    from ..solvers import solve

    _after_warm_up()
    opts = state.solver_options("qmom", work=False)
    result = solve(state.model(), state.theta(), method="qmom", **opts)
    out = {"nodes": result.settings.get("nodes"), "label": method or state.method}
    for q in ("C0", "C1"):
        value, err = getattr(result, q), np.asarray(result.extra[f"{q}_err"])
        ok = value > 0
        out[q] = float(np.max(err[ok] / value[ok])) if ok.any() else math.nan
    return out


def difference(curve: dict, other: dict) -> dict:
    """Largest relative difference of C0, C1 and Cavg/Cavg_0 between two curves.

    On the θ rows both cover (a solver may stop early) where both values are positive;
    ``{"C0": ..., "C1": ..., "Cavg_norm": ..., "rows": n}`` (NaN where no row qualifies).
    """
    n = min(len(curve["theta"]), len(other["theta"]))
    out = {"rows": n}
    for q in MEASURES:
        a, b = np.asarray(curve[q][:n]), np.asarray(other[q][:n])
        ok = (a > 0) & (b > 0)
        out[q] = float(np.max(np.abs(b[ok] - a[ok]) / a[ok])) if ok.any() else math.nan
    return out


def compute_family(state: ExploreState) -> list[dict]:
    """The reference curves of the state's preset (a paper figure family) on its θ grid."""
    from .presets import PRESETS

    if not state.preset:
        return []
    out = []
    for label, curve_state in PRESETS[state.preset].curve_states(state):
        c = solve_state(curve_state)
        c["label"] = label
        out.append(c)
    return out


#: Parameters a map can sweep (log-spaced, one decade either side of the current value).
MAP_PARAMETERS = ("alpha", "beta", "c00")
#: Measures of :func:`granmix.sweep.parameter_map` a map can show.
MAP_MEASURES = ("mixing_time", "horizon", "intensity_end", "scale_end", "tail_exponent",
                "tail_rate")


def compute_map(state: ExploreState, x: str, y: str, measure: str, size: int = 7) -> dict:
    """A small 2-D parameter map around the state (:func:`granmix.sweep.parameter_map`).

    ``x`` and ``y`` are swept over ``size`` log-spaced values from a tenth to ten times their
    current value; the solves use the state's θ range and method (``auto`` in place of the
    discrete and stochastic methods, too slow for 49 solves).
    """
    from ..errors import ParameterError
    from ..sweep import parameter_map

    if x == y:
        raise ParameterError("choose two different parameters for the map")
    for name in (x, y):
        if name not in MAP_PARAMETERS:
            raise ParameterError(f"cannot map {name!r}: choose from {', '.join(MAP_PARAMETERS)}")
    if measure not in MAP_MEASURES:
        raise ParameterError(f"invalid map measure {measure!r}")
    axes = {}
    for name in (x, y):
        v = float(getattr(state, name))
        values = np.geomspace(v / 10, v * 10, size)
        if name == "c00":
            values = values[values <= 1.0]
        axes[name] = values
    from .state import SLOW_METHODS

    method = "auto" if state.method in SLOW_METHODS else state.method
    ds = parameter_map(state.model(), axes, theta_max=state.theta_max, method=method,
                       progress=False)
    z = ds[measure].transpose(y, x).values
    return {"x": axes[x], "y": axes[y], "z": z, "x_name": x, "y_name": y, "measure": measure,
            "method": method}


def read_upload(path, quantity: str = "S", time_column: str = "t", shown_name: str | None = None):
    """Read a measured series with the reader of ``granmix fit``.

    A bad file raises :class:`~granmix.errors.InputFileError` with the CLI's message; where
    the file was saved under a temporary name, the message names ``shown_name`` instead.
    """
    from ..errors import GranmixError
    from ..fit import read_series

    try:
        return read_series(path, quantity, time_column=time_column)
    except GranmixError as exc:
        if shown_name is None:
            raise
        raise type(exc)(str(exc).replace(str(path), shown_name)) from None


def series_view(series) -> dict:
    """The measured points of a series, as the model quantity they estimate.

    S is drawn as 1 − S on the C⁽¹⁾ plot (the intensity of segregation, Eq. 16), the scale
    on the Cᵃᵛᵍ/Cᵃᵛᵍ₀ plot and the cluster number on the C⁽⁰⁾ plot.
    """
    target = {"S": "C1", "intensity": "C1", "scale": "Cavg_norm", "clusters": "C0"}
    out = {"source": series.source, "t": np.asarray(series.t), "channels": []}
    for ch in series.channels:
        out["channels"].append({"quantity": ch.quantity, "column": ch.column,
                                "plot": target[ch.quantity],
                                "y": np.asarray(ch.z, dtype=float),
                                "measured": np.asarray(ch.measured, dtype=float)})
    return out


def run_fit(series) -> dict:
    """``granmix fit`` on ``series`` (the CLI's defaults), as plain data for the page.

    Returns the report's :meth:`~granmix.fit.FitReport.to_dict` without arrays, its text
    table, the time scale τ of the best model case (``t = τθ``, Eq. 22) and the fitted
    curves on a smooth time grid.
    """
    from ..fit import fit

    report = fit(series, progress=False)
    t, curves = report.curves()
    # τ of the best model case by the report's ranking (QAIC; the best candidate may be the
    # exponential baseline)
    model_case = min(report.cases, key=report.qaic)
    return {"report": report.to_dict(arrays=False), "text": report.to_text(),
            "tau": float(model_case.params["tau"].value), "tau_case": model_case.label,
            "best": report.best.label,
            "t": np.asarray(t), "curves": {k: {q: np.asarray(v) for q, v in c.items()}
                                           for k, c in curves.items()}}
