r"""The discrete solver: grid choice, integration to the requested θ, and the result.

The integration (:func:`integrate`) steps scipy's stiff solver itself, so that it can

* **raise the top of the grid during the run**: when the top octave of the grid holds more
  than :data:`GROW_AT` of the mass, the grid grows (the pivots of the automatic grids nest,
  see :func:`~granmix.solvers.discrete.grid.auto_top`) and the integration goes on from the
  current state; it never restarts from θ = 0;
* **keep its tolerance relative to the state**: the absolute tolerance of C is
  ``atol`` times the current cluster number (not the initial one), lowered each time
  :math:`C^{(0)}` falls by :data:`FADE`, so that the late exponential decay of a dispersing
  system stays resolved to ``rtol`` over any number of decades;
* **stop honestly**: on ``max_steps`` or ``time_limit`` it returns the rows it reached with a
  non-success status; a fixed ``max_size`` that the mass reaches gives the status
  :data:`TRUNCATED`.

Sectional results carry an error estimate per row (``C0_err``, ``C1_err``, ``C2_err``): one
relative bound for the whole run, half the largest relative difference from a solve with
half the section density (measured against the full mode: the true error is at most 0.38 of
that difference), plus 100 rtol for the time integration. The section density is raised
(doubled) until the estimate meets ``accuracy``, unless ``sections_per_doubling`` is given.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from ...errors import GranmixError, ParameterError
from ...model import MixingModel
from ...result import SUCCESS, MixingResult
from ..base import Option, Solver
from .grid import (
    AUTO_MAX_SIZE_FACTOR,
    DEFAULT_EXACT_MAX,
    GROWTH,
    MODES,
    SizeGrid,
    auto_top,
    initial_cluster_size,
    make_grid,
)
from .output import distribution_array, progress_bar
from .system import DiscreteSystem

#: Share of C1_0 in the grid's top octave (sizes above top/2) at which the automatic grid
#: grows during the integration.
GROW_AT = 1e-7
#: Share of C1_0 in the top octave above which a result with a fixed top is "truncated".
TAIL_WARNING = 1e-6
#: Largest top of an automatically grown grid.
MAX_AUTO_TOP = 2**40
#: The absolute tolerance of C follows C0: it is lowered each time C0 falls by this factor.
FADE = 1e-3
#: Below this share of C0_0 the cluster number is not followed further (far below one
#: cluster in any real batch): the run stops and the later rows are omitted with a warning.
RESOLVED_FLOOR = 1e-30
#: Section densities tried by the adaptive refinement, in order (the first two always).
SECTION_LADDER = (8, 16, 32, 64, 128)
#: At or above this accuracy the ladder starts at 8 sections per doubling (else at 16).
LOOSE_ACCURACY = 3e-3
#: Default relative accuracy of the moments.
DEFAULT_ACCURACY = 1e-3

#: Status of a run whose mass reached the top of a fixed grid.
TRUNCATED = "truncated: mass reached the top of the grid"
#: Status of a run stopped by ``max_steps`` or ``time_limit``.
STOPPED_LIMIT = "stopped: step or time limit reached"
#: Status of a run whose cluster number fell below RESOLVED_FLOOR x C0_0.
STOPPED_UNDERFLOW = "stopped: cluster number below 1e-30 C0_0, not followed further"

_METHODS = ("BDF", "Radau", "LSODA")


@dataclass
class Run:
    """The rows of one integration on one (possibly grown) grid."""

    grid: SizeGrid
    theta: np.ndarray
    C: np.ndarray
    S: np.ndarray
    work: dict = field(default_factory=dict)
    status: str = SUCCESS
    stopped_at: float | None = None
    reason: str = ""
    extensions: int = 0

    @property
    def moments(self):
        x = self.grid.pivots.astype(float)
        return self.C.sum(axis=1), self.C @ x, self.C @ (x * x)


def _rate_floor(system, atol_abs, t_end):
    """Aggregation pairs slower than this are skipped: all of them together move less than
    1e-3 of the absolute tolerance over the whole run."""
    if system.agg_on and not system.by_convolution and t_end > 0:
        return 1e-3 * atol_abs / (system.pk.size * t_end)
    return 0.0


def integrate(model: MixingModel, theta: np.ndarray, grid: SizeGrid, *, grow: dict | None,
              rtol: float, atol: float, integrator: str = "BDF", compiled: bool = False,
              progress: bool = False, max_steps: int = 200_000,
              time_limit: float | None = None) -> Run:
    """Integrate the discrete system on ``grid`` to every θ of ``theta`` (see module doc).

    ``grow`` holds :func:`make_grid`'s arguments for a grid that may grow (None: fixed top).
    """
    from scipy.integrate import BDF, LSODA, Radau

    method = {"BDF": BDF, "Radau": Radau, "LSODA": LSODA}[integrator]
    n0 = initial_cluster_size(model)
    c00, c10 = model.c00, model.c10
    system = DiscreteSystem(model, grid, compiled=compiled)
    if not (system.att_on or system.agg_on):
        grow = None  # nothing carries mass upwards: the top is never reached
    y = system.initial_state(n0)
    t_end = float(theta[-1])
    rows_C, rows_S, rows_scale = [], [], []
    scale = 1.0
    i_out = 0
    while i_out < theta.size and theta[i_out] <= 0.0:
        rows_C.append(y[:-1].copy())
        rows_S.append(y[-1])
        rows_scale.append(scale)
        i_out += 1
    work = {"nfev": 0, "njev": 0, "nlu": 0, "steps": 0, "restarts": 0, "rescales": 0}
    run = Run(grid, theta, np.empty((0, grid.size)), np.empty(0), work)
    start = time.perf_counter()
    t, first_step = 0.0, None
    # dense LU and mat-vecs of a few hundred: one BLAS thread is faster than many (a trial
    # step that the solver rejects can overflow inside scipy; accepted steps are checked)
    with threadpool_limits(limits=1, user_api="blas"), progress_bar(progress, t_end) as bar, \
            np.errstate(over="ignore", invalid="ignore"):
        while i_out < theta.size:
            atol_vec = np.full(system.K + 1, atol * scale * c00)
            atol_vec[-1] = atol * c10
            system.rate_floor = _rate_floor(system, atol * scale * c00, t_end)
            solver = method(system.rhs, t, y, t_end, rtol=rtol, atol=atol_vec,
                            jac=system.jac, first_step=first_step)
            restart = None
            while solver.status == "running" and restart is None and run.reason == "":
                solver.step()
                if solver.status == "failed":
                    raise GranmixError(f"discrete integration failed at theta = {solver.t:.6g}:"
                                       " step size too small; tighten rtol/atol")
                work["steps"] += 1
                if not np.all(np.isfinite(solver.y)):
                    raise GranmixError("discrete integration produced non-finite values; "
                                       "tighten rtol/atol")
                if i_out < theta.size and theta[i_out] <= solver.t:
                    dense = solver.dense_output()
                    while i_out < theta.size and theta[i_out] <= solver.t:
                        yi = dense(theta[i_out])
                        rows_C.append(yi[:-1])
                        rows_S.append(yi[-1])
                        rows_scale.append(scale)
                        i_out += 1
                if bar is not None:
                    bar.update(solver.t)
                C_now = solver.y[:-1]
                C0_now = float(C_now.sum())
                if grow is not None and system.top_octave_mass(C_now) > GROW_AT \
                        and grid.pivots[-1] < MAX_AUTO_TOP and solver.status == "running":
                    restart = "grow"
                elif 0.0 < C0_now < FADE * scale * c00 and solver.status == "running":
                    scale = C0_now / c00
                    if scale < RESOLVED_FLOOR:
                        run.reason = f"C0 fell below {RESOLVED_FLOOR:g} C0_0"
                    elif integrator == "LSODA":
                        restart = "fade"
                    else:
                        # BDF and Radau read their absolute tolerance at every step: lower
                        # it in place and keep the solver's order and step history
                        solver.atol = np.concatenate([np.full(system.K, atol * scale * c00),
                                                      [atol * c10]])
                        system.rate_floor = _rate_floor(system, atol * scale * c00, t_end)
                        work["rescales"] += 1
                if work["steps"] >= max_steps:
                    run.reason = f"max_steps = {max_steps} steps taken"
                elif time_limit is not None and time.perf_counter() - start > time_limit:
                    run.reason = f"time_limit = {time_limit:g} s passed"
            for key in ("nfev", "njev", "nlu"):
                work[key] += int(getattr(solver, key, 0))
            if run.reason or restart is None:
                break
            work["restarts"] += 1
            t, y = float(solver.t), solver.y.copy()
            first_step = max(float(solver.step_size or 0.0), 1e-12 * max(t, 1.0))
            first_step = min(first_step, t_end - t) if t_end > t else None
            if restart == "grow":
                top = auto_top(n0, int(grid.pivots[-1]) * GROWTH[grow["mode"]], **grow)
                grid = make_grid(n0, max_size=top, **grow)
                system = DiscreteSystem(model, grid, compiled=compiled)
                y = np.concatenate([y[:-1], np.zeros(grid.size + 1 - y.size), y[-1:]])
                run.extensions += 1
    if run.reason:
        run.status = STOPPED_UNDERFLOW if run.reason.startswith("C0 fell") else STOPPED_LIMIT
        run.stopped_at = float(solver.t)
    K = grid.size
    C = np.zeros((len(rows_C), K))
    for r, row in enumerate(rows_C):
        C[r, :row.size] = row
    scales = np.asarray(rows_scale)
    neg = C < 0
    if np.any(neg):
        worst = np.max(np.where(neg, -C, 0.0) / scales[:, None])
        if worst > 1e3 * atol * c00:
            raise GranmixError(f"discrete integration went negative ({-worst:.3g} x the "
                               "tolerance scale); tighten rtol/atol")
        C[neg] = 0.0
    run.grid, run.C, run.S = grid, C, np.asarray(rows_S, dtype=float)
    run.theta = theta[:len(rows_C)]
    return run


class DiscreteSolver(Solver):
    """Integer-size population balance, fully discrete or with geometric sections.

    Options
    -------
    mode : {"sectional", "full"}
        ``"full"``: one class per integer size 2..max_size (the reference). ``"sectional"``
        (default): exact classes up to ``exact_max``, geometric sections above.
    accuracy : float
        Relative accuracy asked of C0, C1 and C2 (default 1e-3). In sectional mode the
        section density is doubled (16, 32, 64, 128 per factor of two; from 8 for an
        accuracy of 3e-3 or looser) until the error
        estimate from half the density, reported per row as ``C0_err``, ``C1_err``,
        ``C2_err``, is below ``accuracy`` times each moment; the result warns when 128 is
        not enough.
        It also sets the default ``rtol`` (accuracy/1e4).
    exact_max : int
        Largest size resolved exactly in sectional mode (default 32).
    sections_per_doubling : int
        Fix the section density (pivots per factor of two in size) instead of choosing it
        from ``accuracy``; the error estimate then comes from half this density.
    max_size : int
        Largest cluster size on the grid. Default (None): the grid starts at 8 x the initial
        size (full mode 4 x) and grows during the integration while mass approaches its top.
        A fixed max_size that the mass reaches gives the status "truncated".
    rtol, atol : float
        Tolerances of the stiff integration (defaults accuracy/1e4 and 1e-12); atol is
        relative to the current cluster number (for C) and to C1_0 (for S).
    integrator : str
        A stiff method of scipy that uses the Jacobian ("BDF", "Radau" or "LSODA").
    max_steps : int
        Most integration steps (default 200000); reaching it stops with a status.
    time_limit : float
        Most seconds of integration (default 600); passing it stops with a status.
    progress : bool
        Show a tqdm bar on stderr (progress in log θ; hidden when stderr is not a terminal).
    compiled : bool
        Use the numba loops (fragment operator, drift, aggregation pairs) instead of numpy
        (default). Same numbers (tested).

    The result carries ``distribution`` (xarray, dims theta × size: C_i at each pivot, with
    its ``width`` in integer sizes), ``extra["S_free"]`` (the integrated free particles),
    the error columns, and the counters ``classes``, ``mass_defect`` (max |S + C1 - C1_0|
    over C1_0), ``top_octave_mass``, ``max_size_extensions``, ``error_estimate`` (largest
    relative error estimate of C0, C1, C2) and ``warnings`` (text, "" when none).
    """

    name = "discrete"
    options = {
        "mode": Option("sectional", "'sectional': exact integer classes up to --exact-max, "
                                    "geometric sections above; 'full': one class per integer "
                                    "size up to --max-size (the reference, slow above ~2000)",
                       kind="choice", choices=MODES),
        "accuracy": Option(DEFAULT_ACCURACY, "relative accuracy of C0, C1, C2: the section "
                                             "density is doubled until the error estimate "
                                             "from half of it (C0_err, C1_err, C2_err) meets "
                                             "it; also sets the default rtol",
                           kind="float", low=0.0, low_open=True, high=0.1),
        "exact_max": Option(DEFAULT_EXACT_MAX, "largest cluster size resolved exactly in "
                                               "sectional mode", kind="int", low=2),
        "sections_per_doubling": Option(None, "fix the section pivots per factor of two in "
                                              "size above --exact-max instead of choosing "
                                              "them from --accuracy (C0_err, ... then from "
                                              "half this density)", kind="int", low=1),
        "max_size": Option(None, "fix the largest cluster size on the grid (default: it starts "
                                 "at 8 x the initial size C1_0/C0_0 and grows during the "
                                 "integration as mass approaches it); a fixed top that the "
                                 "mass reaches is a warning and status 'truncated'",
                           kind="int", low=2),
        "rtol": Option(None, "relative tolerance of the stiff integration (default: "
                             "accuracy/1e4, at most 1e-6)", kind="float", low=0.0,
                       low_open=True, high=1e-2),
        "atol": Option(1e-12, "absolute tolerance of C relative to the current cluster number "
                              "(and of S relative to C1_0)", kind="float", low=0.0,
                       low_open=True, high=1e-2, cli=False),
        "integrator": Option("BDF", "stiff scipy method that uses the Jacobian", kind="choice",
                             choices=_METHODS, cli=False),
        "max_steps": Option(200_000, "most integration steps; the rows past the step reached "
                                     "are omitted", kind="int", low=1),
        "time_limit": Option(600.0, "most seconds of integration; the rows past it are "
                                    "omitted", kind="float", low=0.0, low_open=True),
        "progress": Option(False, "tqdm bar on stderr (hidden when stderr is not a terminal)",
                           kind="bool", cli=False),
        "compiled": Option(False, "use the numba loops instead of numpy (same numbers)",
                           kind="bool", cli=False),
    }

    def supports(self, model: MixingModel) -> str | None:
        try:
            initial_cluster_size(model)
        except ParameterError as exc:
            return str(exc)
        return None

    def _solve(self, model, theta, mode, accuracy, exact_max, sections_per_doubling, max_size,
               rtol, atol, integrator, max_steps, time_limit, progress, compiled):
        # the options arrive validated against their declarations (solvers/base.py)
        rtol = min(1e-6, 1e-4 * accuracy) if rtol is None else rtol
        n0 = initial_cluster_size(model)
        common = {"rtol": rtol, "atol": atol, "integrator": integrator, "compiled": compiled,
                  "max_steps": max_steps, "time_limit": time_limit}

        def run_at(density, show):
            spec = {"mode": mode, "exact_max": exact_max, "sections_per_doubling": density}
            top = max_size if max_size is not None else auto_top(
                n0, AUTO_MAX_SIZE_FACTOR[mode] * n0, **spec)
            grid = make_grid(n0, max_size=top, **spec)
            return integrate(model, theta, grid, grow=None if max_size is not None else spec,
                             progress=show, **common)

        if mode == "full":
            fine, coarse, density = run_at(1, progress), None, None
        elif sections_per_doubling is not None:
            density = sections_per_doubling
            fine = run_at(density, progress)
            coarse = run_at(max(1, density // 2), False) if density > 1 else None
        else:
            ladder = iter(SECTION_LADDER[0 if accuracy >= LOOSE_ACCURACY else 1:])
            density = next(ladder)
            coarse, fine = None, run_at(density, progress)
            for density in ladder:
                coarse, fine = fine, run_at(density, progress)
                if _estimate(fine, coarse, rtol)[1] <= accuracy or not fine.status == SUCCESS:
                    break
        return self._result(model, theta, fine, coarse, mode, density, accuracy, max_size,
                            common, exact_max)

    def _result(self, model, theta, fine, coarse, mode, density, accuracy, max_size, common,
                exact_max):
        if coarse is not None and coarse.theta.size < fine.theta.size:
            fine = _first_rows(fine, coarse.theta.size, coarse)
        grid = fine.grid
        x = grid.pivots.astype(float)
        C0, C1, C2 = fine.moments
        n = fine.theta.size
        top = int(grid.pivots[-1])
        tail_rows = (fine.C[:, x > x[-1] / 2.0] @ x[x > x[-1] / 2.0]) / model.c10
        tail = float(np.max(tail_rows)) if n else 0.0
        defect = float(np.max(np.abs(fine.S + C1 - model.c10))) / model.c10 if n else 0.0
        warnings = []
        status, stopped_at = fine.status, fine.stopped_at
        # only attachment and aggregation carry mass upwards, past a top that blocks them
        upwards = model.attachment or (model.aggregation and model.alpha > 0)
        if tail > TAIL_WARNING and status == SUCCESS and upwards:
            status = TRUNCATED
            warnings.append(f"{tail:.2g} of the mass reached the top octave of the grid "
                            f"(max size {top}): the aggregates that would pass it are not "
                            "formed, so the values are too low in C2; raise --max-size"
                            + ("" if max_size is not None else
                               " (it grew to its limit)"))
        extra = {"S_free": fine.S}
        est = None
        if coarse is not None:
            errs, est = _estimate(fine, coarse, common["rtol"])
            extra.update(errs)
            if est > accuracy:
                warnings.append(f"the error estimate {est:.2g} (from half the section "
                                f"density) exceeds the accuracy {accuracy:g}")
        if fine.reason:
            warnings.append(f"integration stopped at theta = {stopped_at:.6g}: {fine.reason};"
                            " later rows are omitted")
        settings = {"mode": mode, "accuracy": accuracy, "exact_max": exact_max,
                    "sections_per_doubling": density, "max_size": top, **common}
        settings.pop("compiled")
        counters = {"classes": grid.size, "exact_classes": grid.n_exact, **fine.work,
                    "mass_defect": defect, "top_octave_mass": tail,
                    "max_size_extensions": fine.extensions,
                    "error_estimate": est, "warnings": "\n".join(warnings)}
        message = (f"{mode}: {grid.size} classes ({grid.n_exact} exact) up to size {top}"
                   + (f", {density} sections per doubling" if density else "")
                   + f"; {common['integrator']} rtol={common['rtol']:g}")
        if fine.extensions:
            message += f" (top raised {fine.extensions} time(s) during the integration)"
        if est is not None:
            message += f"; error estimate {est:.2g}"
        if warnings:
            message += "; warning: " + "; ".join(warnings)
        return MixingResult(
            theta=fine.theta, C0=C0, C1=C1, C2=C2, model=model, method=self.name,
            status=status, message=message, settings=settings, counters=counters,
            stopped_at=stopped_at, theta_requested=theta if n < theta.size else None,
            distribution=distribution_array(fine.theta, grid, fine.C),
            extra={k: v[:n] for k, v in extra.items()})


#: The fine solve's error is taken as this share of the largest relative difference from
#: half the density. Measured against the full mode (initial size 100, the four integer
#: cases, 16 to 64 sections per doubling): the true largest error is 0.04 to 0.38 of the
#: difference, as for an error falling as the density to a power of 1.6 or more.
RICHARDSON = 0.5
#: Time-integration floor of the relative error estimate, times rtol.
INTEGRATION_FLOOR = 100.0


def _estimate(fine: Run, coarse: Run, rtol: float):
    """Error columns of C0, C1, C2 and their common relative size.

    Every row gets the same relative bound, RICHARDSON times the largest relative difference
    of the moments from half the section density over the run (plus 100 rtol): a row where
    the two solves happen to cross is not taken as exact.
    """
    n = min(fine.theta.size, coarse.theta.size)
    worst = 0.0
    for f, c in zip(fine.moments, coarse.moments, strict=True):
        f, c = f[:n], c[:n]
        ok = f > 0
        if np.any(ok):
            worst = max(worst, float(np.max(np.abs(f[ok] - c[ok]) / f[ok])))
    rel = RICHARDSON * worst + INTEGRATION_FLOOR * rtol
    cols = {f"{name}_err": rel * np.abs(f[:n])
            for name, f in zip(("C0", "C1", "C2"), fine.moments, strict=True)}
    return cols, rel


def _first_rows(run: Run, n: int, stopped: Run) -> Run:
    """``run`` cut to its first n rows, with the stop of the run that ended there."""
    return Run(run.grid, run.theta[:n], run.C[:n], run.S[:n], run.work, stopped.status,
               stopped.stopped_at, stopped.reason, run.extensions)
