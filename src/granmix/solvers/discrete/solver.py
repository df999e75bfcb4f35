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
* **follow the late decay in closed form**: once the state is the leading eigenmode of the
  limit operator (:func:`~granmix.solvers.discrete.eigenmode.leading_mode`, tested each time
  C0 has fallen by :data:`LOOK_EVERY`), the later rows are :math:`C_* e^{\lambda_1(\theta -
  \theta_*)}`;
* **stop honestly**: on ``max_steps``, ``time_limit`` or a collapsed step size it returns the
  rows it reached with a non-success status; a fixed ``max_size`` that the mass reaches
  gives the status :data:`TRUNCATED`.

Sectional results carry an error estimate per row (``C0_err``, ``C1_err``, ``C2_err``): one
relative bound for the whole run, half the largest relative difference from a solve with
half the section density (measured against the full mode: the true error is at most 0.38 of
that difference), plus 100 rtol for the time integration. The section density is raised
(doubled) until the estimate meets ``accuracy``, unless ``sections_per_doubling`` is given.
On the coarse path (:data:`COARSE`) the moments are Richardson's extrapolation from the last
two densities and the estimate is the whole difference, plus 2 rtol.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ... import rates
from ...errors import GranmixError, ParameterError
from ...model import MixingModel
from ...result import SUCCESS, MixingResult
from ..base import Option, Solver
from .eigenmode import leading_mode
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
from .output import DistributionBuilder, progress_bar
from .system import DiscreteSystem

#: Share of C1_0 in the grid's top octave (sizes above top/2) at which the automatic grid
#: grows during the integration.
GROW_AT = 1e-7
#: Share of C1_0 in the top octave above which a result with a fixed top is "truncated".
TAIL_WARNING = 1e-6
#: Largest top of an automatically grown grid.
MAX_AUTO_TOP = 2**40
#: Most classes of a grid. The solver holds a few dense classes x classes matrices (the
#: Jacobian, its LU factors, the fragment operator): 2 GiB each at this size, and a larger
#: grid (``mode="full"`` with a large ``max_size`` or initial size) would exhaust memory.
MAX_CLASSES = 2**14
#: Most sections per doubling (8 x the finest density of the ladder). Building the pivots
#: costs this times the doublings of the grid, however few distinct sizes they round to.
MAX_SECTIONS = 1024
#: The absolute tolerance of C follows C0: it is lowered each time C0 falls by this factor.
FADE = 1e-3
#: Below this share of C0_0 the cluster number is not followed further (far below one
#: cluster in any real batch): the run stops and the later rows are omitted with a warning.
RESOLVED_FLOOR = 1e-30
#: While C0 falls, the state is tested for its leading eigenmode each time C0 has fallen by
#: this factor (from a tenth of its largest value on).
LOOK_EVERY = 0.3
#: Below this C0 the eigenmode's rows would leave the floating-point range: they are omitted.
FLOAT_FLOOR = 1e-290
#: A run that has taken STALL_STEPS steps shorter than STALL_STEP x theta has stalled (at
#: that size it would need 1e9 steps per decade of theta): it stops with a status.
STALL_STEP = 1e-9
STALL_STEPS = 500
#: Most steps a compiled stepper takes between two checks of the time limit.
WATCH_STEPS = 2000
#: At or above this accuracy the solver takes its coarse path (:data:`COARSE`).
LOOSE_ACCURACY = 3e-3


@dataclass(frozen=True)
class Path:
    """The numerical choices the accuracy option makes (each can be overridden).

    ``ladder``: section densities tried by the adaptive refinement, in order (the first two
    always). ``rtol_share``: the default rtol times the accuracy, at most ``rtol_max``.
    ``richardson``: the estimate's share of the difference from half the density.
    ``floor``: the time integration's share of the estimate, times rtol.
    ``extrapolate``: return Richardson's extrapolation of the moments from the last two
    densities of the ladder (:func:`_extrapolated`) instead of the finer solve's.
    """

    name: str
    integrator: str
    placement: str
    exact_max: int
    atol: float
    rtol_share: float
    rtol_max: float
    ladder: tuple
    richardson: float
    floor: float
    extrapolate: bool = False


#: The accurate path (accuracy below 3e-3): scipy's BDF, the fixed-pivot rule, 32 exact
#: classes. Its rtol: the global error is 7-22 rtol on the Figure 5 case (rtol 1e-7 to
#: 1e-5). Its estimate: against the full mode (initial size 100, the four integer cases,
#: 16 to 64 sections per doubling) the true largest error is 0.04 to 0.38 of the difference
#: from half the density, as for an error falling as the density to a power of 1.6 or more.
ACCURATE = Path("accurate", "BDF", "pivot", DEFAULT_EXACT_MAX, 1e-10, 1e-3, 1e-6,
                (8, 16, 32, 64, 128), 0.5, 100.0)
#: The coarse path (accuracy 3e-3 or looser): the compiled Rosenbrock-W stepper
#: (:mod:`.rosenbrock`), the fixed-pivot rule, 8 exact classes, from 2 sections per doubling.
#: Its moments are Richardson's extrapolation from the last two densities
#: (:func:`_extrapolated`), and its estimate is the whole difference from half the density
#: (plus 2 rtol): for any order of convergence of 1 or more that bounds the error of the
#: finer solve (the distribution). Checked on Scott's case (t = 10 to 1000), aggregation with
#: breakage, and the four integer (ν, λ) cases at 100 to 10^4 particles (BENCHMARKS.md,
#: issue 17, sixth round): the extrapolated moments' error was at most 0.34 of the
#: estimate, the finer solve's at most 0.45, though the extrapolation does not always beat
#: the finer solve (where the drift's order is about 1.5 and the time integration's error
#: is not small). Half the difference, as on the accurate path, did not cover the finer
#: solve for ν = λ = 1 at 100 particles and accuracy 3e-2 (1.75e-2 against 1.70e-2). Its
#: rtol (accuracy/30): the global error of C0, C1, C2 is 0.3-1 rtol on Scott's case (rtol
#: 1e-4 to 5e-3, depending on where the output rows stop the steps); where clusters
#: disperse, :data:`COARSE_DISPERSING`. The cell-average rule is 3-10 x more accurate at
#: the same density, but its error falls irregularly with the density (on Scott's case it
#: changes sign, and 4 sections per doubling can be further off than 2), so half the density
#: does not bound it: it is an option (``placement``), without a validated estimate, and it
#: is not extrapolated.
COARSE = Path("coarse", "Rosenbrock", "pivot", 8, 1e-8, 1.0 / 30.0, 2e-3,
              (2, 4, 8, 16, 32, 64, 128), 1.0, 2.0, extrapolate=True)
#: The coarse path of a dispersing system (detachment or breakage: C0 and C1 fall by many
#: decades): the time integration's global error there is up to 14-19 rtol (ν = λ = 1 at 100
#: particles, θ to 1000; 4 rtol for ν = 1, λ = 0), not the 0.3-1 rtol of Scott's case, so its
#: rtol is accuracy/100 and the estimate adds 20 rtol.
COARSE_DISPERSING = dataclasses.replace(COARSE, rtol_share=1.0 / 100.0, floor=20.0)
#: The eigenmode switch's tolerance, times the accuracy.
EIGEN_SHARE = 1e-2
#: Default relative accuracy of the moments.
DEFAULT_ACCURACY = 1e-3

#: Status of a run whose mass reached the top of a fixed grid.
TRUNCATED = "truncated: mass reached the top of the grid"
#: Status of a run stopped by ``max_steps`` or ``time_limit``.
STOPPED_LIMIT = "stopped: step or time limit reached"
#: Status of a run whose cluster number fell below RESOLVED_FLOOR x C0_0.
STOPPED_UNDERFLOW = "stopped: cluster number below 1e-30 C0_0, not followed further"

_METHODS = ("BDF", "Radau", "LSODA", "Rosenbrock")
#: Rules placing an aggregate that falls between two pivots (DiscreteSystem).
PLACEMENTS = ("pivot", "cell-average")


def _stepper(integrator):
    """The stepper class of an integrator name: scipy's, or the compiled Rosenbrock pair."""
    if integrator == "Rosenbrock":
        from .rosenbrock import Rosenbrock

        return Rosenbrock
    from scipy.integrate import BDF, LSODA, Radau

    return {"BDF": BDF, "Radau": Radau, "LSODA": LSODA}[integrator]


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
    eigenmode_from: float | None = None

    @property
    def moments(self):
        x = self.grid.pivots.astype(float)
        return self.C.sum(axis=1), self.C @ x, self.C @ (x * x)


_BLAS = {}


def _one_blas_thread(integrator):
    """One BLAS thread for scipy's steppers (dense LU and mat-vecs of a few hundred: one
    thread is faster than many); nothing for the compiled stepper, which calls no BLAS.

    The controller is made once (finding the loaded libraries reads /proc/self/maps, about
    0.7 ms, which was a tenth of a coarse solve), after scipy's stepper is imported so that
    scipy's own BLAS is among them.
    """
    if integrator == "Rosenbrock":
        return contextlib.nullcontext()
    if "controller" not in _BLAS:
        from threadpoolctl import ThreadpoolController

        _BLAS["controller"] = ThreadpoolController()
    return _BLAS["controller"].limit(limits=1, user_api="blas")


def _rate_floor(system, atol_abs, t_end):
    """Aggregation pairs slower than this are skipped: all of them together move less than
    1e-3 of the absolute tolerance over the whole run."""
    if system.agg_on and not system.by_convolution and t_end > 0:
        return 1e-3 * atol_abs / (system.pk.size * t_end)
    return 0.0


class _Integration:
    """One run of :func:`integrate`: the stiff solver stepped by hand on a grid that may grow."""

    def __init__(self, model, theta, grid, grow, *, rtol, atol, integrator, compiled,
                 max_steps, time_limit, eigen_tol, cell_average=False):
        self.method = _stepper(integrator)
        self.model, self.theta, self.grid, self.grow = model, theta, grid, grow
        self.rtol, self.atol, self.integrator, self.compiled = rtol, atol, integrator, compiled
        self.max_steps, self.time_limit, self.eigen_tol = max_steps, time_limit, eigen_tol
        self.n0 = initial_cluster_size(model)
        self.t_end = float(theta[-1])
        self.cell_average = cell_average
        self.system = DiscreteSystem(model, grid, compiled=compiled, cell_average=cell_average)
        if not (self.system.att_on or self.system.agg_on):
            self.grow = None  # nothing carries mass upwards: the top is never reached
        if not (self.system.det_on or self.system.brk_on):
            self.eigen_tol = 0.0  # nothing disperses: no linear late decay to switch to
        self.rows_C, self.rows_S, self.rows_scale = [], [], []
        self.scale = 1.0  # the absolute tolerance of C is atol * scale * C0_0
        self.reason = ""
        self.truncated = False  # stopped at the largest automatic top (MAX_AUTO_TOP)
        self.extensions = 0
        self.mode = None
        self.look_below = 0.0  # C0 below which the next look for the eigenmode is taken
        self.c0_max = model.c00
        self.tiny_steps = 0  # steps shorter than STALL_STEP theta
        self.work = {"nfev": 0, "njev": 0, "nlu": 0, "steps": 0, "restarts": 0,
                     "rescales": 0, "mode_looks": 0}
        self.start = time.perf_counter()

    # --- rows --------------------------------------------------------------------------
    def _emit(self, C, S):
        self.rows_C.append(np.array(C))
        self.rows_S.append(float(S))
        self.rows_scale.append(self.scale)

    def _due(self, t):
        n = len(self.rows_C)
        return n < self.theta.size and self.theta[n] <= t

    def _output(self, solver):
        if self._due(solver.t):
            dense = solver.dense_output()
            while self._due(solver.t):
                yi = dense(self.theta[len(self.rows_C)])
                self._emit(yi[:-1], yi[-1])

    # --- the stiff solver ----------------------------------------------------------------
    def _atol_vector(self):
        v = np.full(self.system.K + 1, self.atol * self.scale * self.model.c00)
        v[-1] = self.atol * self.model.c10
        return v

    def _new_solver(self, t, y, first_step):
        self.system.rate_floor = _rate_floor(self.system, self.atol * self.scale
                                             * self.model.c00, self.t_end)
        if self.integrator == "Rosenbrock":
            return self.method(self.system, t, y, self.t_end, rtol=self.rtol,
                               atol=self._atol_vector(), first_step=first_step)
        return self.method(self.system.rhs, t, y, self.t_end, rtol=self.rtol,
                           atol=self._atol_vector(), jac=self.system.jac,
                           first_step=first_step)

    def _step(self, solver):
        solver.step()
        if solver.status == "failed":
            raise GranmixError(f"discrete integration failed at theta = {solver.t:.6g}: step "
                               "size too small; tighten rtol/atol")
        self.work["steps"] += getattr(solver, "steps", 1)
        if not np.all(np.isfinite(solver.y)):
            raise GranmixError("discrete integration produced non-finite values; "
                               "tighten rtol/atol")
        self._output(solver)

    def _fade(self, solver, C0_now):
        """Lower the absolute tolerance with C0; returns "fade" when the solver must restart."""
        self.scale = C0_now / self.model.c00
        if self.scale < RESOLVED_FLOOR:
            self.reason = f"C0 fell below {RESOLVED_FLOOR:g} C0_0"
            return None
        if self.integrator == "LSODA":
            return "fade"
        # BDF and Radau read their absolute tolerance at every step: lower it in place and
        # keep the solver's order and step history
        solver.atol = self._atol_vector()
        self.system.rate_floor = _rate_floor(self.system, self.atol * self.scale
                                             * self.model.c00, self.t_end)
        self.work["rescales"] += 1
        return None

    def _look_for_mode(self, solver, C0_now):
        """Switch to the closed-form eigenmode decay when the state has reached it."""
        self.look_below = C0_now * LOOK_EVERY
        self.work["mode_looks"] += 1
        self.mode = leading_mode(self.system, float(solver.t), solver.y, self.eigen_tol)

    def _after_step(self, solver):
        """Grid growth, tolerance, eigenmode and limits after one step; a restart or None."""
        running = solver.status == "running"
        C_now = solver.y[:-1]
        C0_now = float(C_now.sum())
        self.c0_max = max(self.c0_max, C0_now)
        restart = None
        if self.grow is not None and running and self.system.top_octave_mass(C_now) > GROW_AT:
            if self._next_top() is not None:
                return "grow"
            self._stop_at_largest_grid()
            return None
        if running and 0.0 < C0_now < FADE * self.scale * self.model.c00:
            restart = self._fade(solver, C0_now)
        if running and self.eigen_tol and not self.reason \
                and C0_now < min(self.look_below or np.inf, LOOK_EVERY * self.c0_max):
            self._look_for_mode(solver, C0_now)
        self._check_limits(solver)
        return restart

    def _next_top(self) -> int | None:
        """The top of the grown grid, or None past MAX_AUTO_TOP or MAX_CLASSES."""
        top = int(self.grid.pivots[-1])
        if top >= MAX_AUTO_TOP:
            return None
        nxt = auto_top(self.n0, top * GROWTH[self.grow["mode"]], **self.grow)
        return nxt if classes_at_most(self.n0, nxt, **self.grow) <= MAX_CLASSES else None

    def _stop_at_largest_grid(self):
        """The automatic top cannot grow further: stop as truncated, rather than follow the
        aggregates past it on a top that no longer holds them (and refine the sections of a
        run whose tail is cut: unbounded aggregation, e.g. beta = 0 to a huge theta)."""
        self.truncated = True
        bound = (f"2^{int(MAX_AUTO_TOP).bit_length() - 1}" if self.grid.pivots[-1] >= MAX_AUTO_TOP
                 else f"{MAX_CLASSES} classes")
        self.reason = (f"the mass reached the top of the automatic grid at size "
                       f"{int(self.grid.pivots[-1])}, past which it does not grow ({bound}): "
                       "the aggregates would pass it; a larger fixed --max-size (max_size) "
                       "goes further" + (", in sectional mode" if bound.endswith("classes")
                                         and self.grow["mode"] == "full" else ""))

    def _check_limits(self, solver):
        """Stop at max_steps, time_limit, or when the step size has collapsed."""
        h, t = float(solver.step_size or 0.0), float(solver.t)
        if hasattr(solver, "tiny_steps"):  # the compiled stepper counts them itself
            self.tiny_steps += solver.tiny_steps
        else:
            self.tiny_steps += 1 if 0.0 < h < STALL_STEP * t else 0
        if self.work["steps"] >= self.max_steps:
            self.reason = f"max_steps = {self.max_steps} steps taken"
        elif self.time_limit is not None and time.perf_counter() - self.start > self.time_limit:
            self.reason = f"time_limit = {self.time_limit:g} s passed"
        elif self.tiny_steps >= STALL_STEPS:
            self.reason = (f"the step size collapsed ({STALL_STEPS} steps shorter than "
                           f"{STALL_STEP:g} theta): the rates on the grid span more than "
                           "double precision can integrate (a large lam or nu, or a high top)")

    def _advance(self, solver, bar):
        """Step until the end, a stop, the eigenmode or a restart ("grow", "fade")."""
        while solver.status == "running" and not self.reason and self.mode is None:
            if hasattr(solver, "watch"):
                self._watch(solver)
            self._step(solver)
            if bar is not None:
                bar.update(solver.t)
            restart = self._after_step(solver)
            if restart is not None:
                return restart
        return None

    def _watch(self, solver):
        """Tell a compiled stepper the events of :meth:`_after_step`, so that it takes all
        the steps up to the next of them in one call (the checks then run on its state)."""
        n = len(self.rows_C)
        t_stop = float(self.theta[n]) if n < self.theta.size else np.inf
        c0_below = FADE * self.scale * self.model.c00
        if self.eigen_tol:
            c0_below = max(c0_below, min(self.look_below or np.inf, LOOK_EVERY * self.c0_max))
        x = self.system.x
        grows = self.grow is not None  # at MAX_AUTO_TOP: stop there (_stop_at_largest_grid)
        top_from = int(np.searchsorted(x, x[-1] / 2.0, side="right")) if grows else x.size
        steps_left = max(1, min(self.max_steps - self.work["steps"], WATCH_STEPS))
        solver.watch(t_stop, c0_below, top_from, GROW_AT * self.model.c10, steps_left,
                     STALL_STEP)

    def _restart(self, solver, restart):
        self.work["restarts"] += 1
        t, y = float(solver.t), solver.y.copy()
        first_step = max(float(solver.step_size or 0.0), 1e-12 * max(t, 1.0))
        first_step = min(first_step, self.t_end - t) if self.t_end > t else None
        if restart == "grow":
            self.grid = make_grid(self.n0, max_size=self._next_top(), **self.grow)
            self.system = DiscreteSystem(self.model, self.grid, compiled=self.compiled,
                                         cell_average=self.cell_average)
            y = np.concatenate([y[:-1], np.zeros(self.grid.size + 1 - y.size), y[-1:]])
            self.extensions += 1
        return t, y, first_step

    def _follow_mode(self):
        """The rows after the switch, from the eigenmode (until C0 leaves the float range)."""
        x = self.system.x
        while len(self.rows_C) < self.theta.size:
            th = float(self.theta[len(self.rows_C)])
            C, S = self.mode.at(th, x)
            if not C.sum() > FLOAT_FLOOR:
                self.reason = f"C0 fell below {FLOAT_FLOOR:g} (the floating-point range)"
                return th
            self.scale = float(C.sum()) / self.model.c00
            self._emit(C, S)
        return None

    def run(self, progress: bool) -> Run:
        y = self.system.initial_state(self.n0)
        while self._due(0.0):
            self._emit(y[:-1], y[-1])
        t, first_step, solver = 0.0, None, None
        # (a trial step that the solver rejects can overflow inside scipy; accepted steps
        # are checked)
        with _one_blas_thread(self.integrator), \
                progress_bar(progress, self.t_end) as bar, \
                np.errstate(over="ignore", invalid="ignore"):
            while len(self.rows_C) < self.theta.size:
                solver = self._new_solver(t, y, first_step)
                restart = self._advance(solver, bar)
                for key in ("nfev", "njev", "nlu"):
                    self.work[key] += int(getattr(solver, key, 0))
                if self.reason or self.mode is not None or restart is None:
                    break
                t, y, first_step = self._restart(solver, restart)
        stopped_at = float(solver.t) if self.reason and solver is not None else None
        if self.mode is not None:
            stopped_at = self._follow_mode()
        return self._finish(stopped_at)

    def _finish(self, stopped_at) -> Run:
        K = self.grid.size
        C = np.zeros((len(self.rows_C), K))
        for r, row in enumerate(self.rows_C):
            C[r, :row.size] = row
        scales = np.asarray(self.rows_scale)
        neg = C < 0
        if np.any(neg):
            worst = np.max(np.where(neg, -C, 0.0) / scales[:, None])
            if worst > 1e3 * self.atol * self.model.c00:
                raise GranmixError(f"discrete integration went negative ({-worst:.3g} x the "
                                   "tolerance scale); tighten rtol/atol")
            C[neg] = 0.0
        run = Run(self.grid, self.theta[:len(self.rows_C)], C,
                  np.asarray(self.rows_S, dtype=float), self.work, extensions=self.extensions)
        run.eigenmode_from = None if self.mode is None else self.mode.theta0
        if self.reason:
            run.reason, run.stopped_at = self.reason, stopped_at
            run.status = TRUNCATED if self.truncated else STOPPED_UNDERFLOW \
                if self.reason.startswith("C0 fell") else STOPPED_LIMIT
        return run


def integrate(model: MixingModel, theta: np.ndarray, grid: SizeGrid, *, grow: dict | None,
              rtol: float, atol: float, integrator: str = "BDF", compiled: bool = False,
              progress: bool = False, max_steps: int = 200_000,
              time_limit: float | None = None, eigen_tol: float = 0.0,
              cell_average: bool = False) -> Run:
    """Integrate the discrete system on ``grid`` to every θ of ``theta`` (see module doc).

    ``grow`` holds :func:`make_grid`'s arguments for a grid that may grow (None: fixed top).
    ``eigen_tol`` > 0 lets the late decay switch to its leading eigenmode
    (:func:`~granmix.solvers.discrete.eigenmode.leading_mode`) at that tolerance.
    """
    return _Integration(model, theta, grid, grow, rtol=rtol, atol=atol, integrator=integrator,
                        compiled=compiled, max_steps=max_steps, time_limit=time_limit,
                        eigen_tol=eigen_tol, cell_average=cell_average).run(progress)


class DiscreteSolver(Solver):
    """Integer-size population balance, fully discrete or with geometric sections.

    Options
    -------
    mode : {"sectional", "full"}
        ``"full"``: one class per integer size 2..max_size (the reference). ``"sectional"``
        (default): exact classes up to ``exact_max``, geometric sections above.
    accuracy : float
        Relative accuracy asked of C0, C1 and C2 (default 1e-3). In sectional mode the
        section density is doubled (8, 16, 32, 64, 128 per factor of two) until the error
        estimate from half the density, reported per row as ``C0_err``, ``C1_err``,
        ``C2_err``, is below ``accuracy`` times each moment; the result warns when 128 is
        not enough. It also sets the default ``rtol`` (accuracy/1e3, at most 1e-6). At
        3e-3 or looser it chooses the coarse path (:data:`COARSE`; ``settings["path"]``):
        the ladder from 2, 8 exact classes, rtol accuracy/30 (accuracy/100 where clusters
        disperse, :data:`COARSE_DISPERSING`) and the compiled Rosenbrock-W stepper
        (:mod:`.rosenbrock`); its moments are extrapolated from the last two densities
        (``settings["extrapolated"]``) and its estimate is their whole difference.
    exact_max : int
        Largest size resolved exactly in sectional mode (default 32; 8 on the coarse path).
    sections_per_doubling : int
        Fix the section density (pivots per factor of two in size) instead of choosing it
        from ``accuracy``; the error estimate then comes from half this density.
    max_size : int
        Largest cluster size on the grid. Default (None): the grid starts at 8 x the initial
        size (full mode 4 x) and grows during the integration while mass approaches its top.
        A fixed max_size that the mass reaches gives the status "truncated".
    rtol, atol : float
        Tolerances of the stiff integration (defaults accuracy/1e3 and 1e-10); atol is
        relative to the current cluster number (for C) and to C1_0 (for S).
    integrator : str
        A stiff method of scipy that uses the Jacobian ("BDF", "Radau" or "LSODA").
    max_steps : int
        Most integration steps (default 200000); reaching it stops with a status.
    time_limit : float
        Most seconds of integration, all the solves together (default 600); passing it
        stops with a status. So does a step size that collapses (STALL_STEPS steps shorter
        than STALL_STEP θ).
    eigenmode : bool
        Follow the late decay by its leading eigenmode once the state has reached it
        (:mod:`.eigenmode`; default True); ``counters["eigenmode_from"]`` gives the θ.
    progress : bool
        Show a tqdm bar on stderr (progress in log θ; hidden when stderr is not a terminal).
    compiled : bool
        Use the numba loops (fragment operator, drift, aggregation pairs) instead of numpy
        (default). Same numbers (tested).
    placement : {"pivot", "cell-average"}
        How an aggregate between two pivots is placed (default: the fixed-pivot rule;
        ``"cell-average"``: :meth:`DiscreteSystem.cell_average_targets`, without a validated
        error estimate, see :data:`COARSE`).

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
                                             "it; also sets the default rtol; at "
                                             f"{LOOSE_ACCURACY:g} or looser the coarse path "
                                             "(fewer sections, a compiled Rosenbrock-W "
                                             "stepper, the moments extrapolated from the "
                                             "last two densities)",
                           kind="float", low=0.0, low_open=True, high=0.1),
        "exact_max": Option(None, "largest cluster size resolved exactly in sectional mode "
                                  f"(default {DEFAULT_EXACT_MAX}; {COARSE.exact_max} at an "
                                  f"accuracy of {LOOSE_ACCURACY:g} or looser)",
                            kind="int", low=2),
        "sections_per_doubling": Option(None, "fix the section pivots per factor of two in "
                                              "size above --exact-max instead of choosing "
                                              "them from --accuracy (C0_err, ... then from "
                                              "half this density)", kind="int", low=1,
                                       high=MAX_SECTIONS, high_open=False),
        "max_size": Option(None, "fix the largest cluster size on the grid (default: it starts "
                                 "at 8 x the initial size C1_0/C0_0 and grows during the "
                                 "integration as mass approaches it); a fixed top that the "
                                 "mass reaches is a warning and status 'truncated'",
                           kind="int", low=2),
        "rtol": Option(None, "relative tolerance of the stiff integration (default: "
                             "accuracy/1e3, at most 1e-6; accuracy/30, at most 2e-3, at an "
                             f"accuracy of {LOOSE_ACCURACY:g} or looser, accuracy/100 there "
                             "when clusters disperse)", kind="float", low=0.0,
                       low_open=True, high=1e-2),
        "atol": Option(None, "absolute tolerance of C relative to the current cluster number "
                             "(and of S relative to C1_0); default 1e-10 (1e-8 at an accuracy "
                             f"of {LOOSE_ACCURACY:g} or looser)", kind="float", low=0.0,
                       low_open=True, high=1e-2, cli=False),
        "integrator": Option(None, "stiff method: scipy's BDF, Radau or LSODA with the exact "
                                   "Jacobian, or the compiled Rosenbrock-W stepper (default: "
                                   f"BDF; Rosenbrock at an accuracy of {LOOSE_ACCURACY:g} or "
                                   "looser)", kind="choice", choices=_METHODS, cli=False),
        "max_steps": Option(200_000, "most integration steps; the rows past the step reached "
                                     "are omitted", kind="int", low=1),
        "time_limit": Option(600.0, "most seconds of integration, for all the solves of the "
                                    "accuracy ladder together; the rows past it are omitted",
                             kind="float", low=0.0, low_open=True),
        "eigenmode": Option(True, "follow the late decay of a dispersing system by its leading "
                                  "eigenmode once the state has reached it (exact for the "
                                  "discretised operator), instead of integrating it",
                            kind="bool", cli=False),
        "progress": Option(False, "tqdm bar on stderr (hidden when stderr is not a terminal)",
                           kind="bool", cli=False),
        "compiled": Option(False, "use the numba loops instead of numpy (same numbers)",
                           kind="bool", cli=False),
        "placement": Option(None, "where aggregates between pivots go: 'pivot' (the "
                                  "fixed-pivot rule, default) or 'cell-average' (more "
                                  "accurate, but the half-density estimate does not bound "
                                  "its error)",
                            kind="choice", choices=PLACEMENTS, cli=False),
    }

    def supports(self, model: MixingModel) -> str | None:
        try:
            initial_cluster_size(model)
        except ParameterError as exc:
            return str(exc)
        return None

    def _solve(self, model, theta, mode, accuracy, exact_max, sections_per_doubling, max_size,
               rtol, atol, integrator, max_steps, time_limit, eigenmode, progress, compiled,
               placement):
        # the options arrive validated against their declarations (solvers/base.py)
        path = ACCURATE
        if accuracy >= LOOSE_ACCURACY and mode == "sectional":
            path = COARSE_DISPERSING if _disperses(model) else COARSE
        rtol = min(path.rtol_max, path.rtol_share * accuracy) if rtol is None else rtol
        exact_max = path.exact_max if exact_max is None else exact_max
        placement = path.placement if placement is None else placement
        n0 = initial_cluster_size(model)
        common = {"rtol": rtol, "atol": path.atol if atol is None else atol,
                  "integrator": path.integrator if integrator is None else integrator,
                  "compiled": compiled, "max_steps": max_steps, "time_limit": time_limit,
                  "eigen_tol": EIGEN_SHARE * accuracy if eigenmode else 0.0,
                  "cell_average": placement == "cell-average"}

        budget = _Budget(time_limit)  # for all the solves together

        def run_at(density, show):
            spec = {"mode": mode, "exact_max": exact_max, "sections_per_doubling": density}
            factor = AUTO_MAX_SIZE_FACTOR[mode] if _upwards(model) else 1
            top = max_size if max_size is not None else auto_top(n0, factor * n0, **spec)
            _check_classes(n0, top, spec)
            grid = make_grid(n0, max_size=top, **spec)
            with budget.timed():
                return integrate(model, theta, grid,
                                 grow=None if max_size is not None else spec, progress=show,
                                 **dict(common, time_limit=budget.left()))

        fine, coarse, density = _densities(run_at, mode, sections_per_doubling, accuracy, rtol,
                                           progress, path, budget.afford)
        return self._result(model, theta, fine, coarse, mode, density, accuracy, max_size,
                            common, exact_max, path, budget.notes)

    def _result(self, model, theta, fine, coarse, mode, density, accuracy, max_size, common,
                exact_max, path, notes=()):
        if coarse is not None and coarse.theta.size < fine.theta.size:
            fine = _first_rows(fine, coarse.theta.size, coarse)
        grid = fine.grid
        x = grid.pivots.astype(float)
        C0, C1, C2 = fine.moments
        n = fine.theta.size
        extrapolated = bool(path.extrapolate and coarse is not None and density
                            and density % 2 == 0 and not common["cell_average"])
        if extrapolated:
            C0, C1, C2 = _extrapolated(fine, coarse)
        top = int(grid.pivots[-1])
        tail_rows = (fine.C[:, x > x[-1] / 2.0] @ x[x > x[-1] / 2.0]) / model.c10
        tail = float(np.max(tail_rows)) if n else 0.0
        defect = float(np.max(np.abs(fine.S + fine.moments[1] - model.c10))) / model.c10 \
            if n else 0.0
        warnings = []
        status, stopped_at = fine.status, fine.stopped_at
        if tail > TAIL_WARNING and status == SUCCESS and _upwards(model):
            status = TRUNCATED
            warnings.append(f"{tail:.2g} of the mass reached the top octave of the grid "
                            f"(max size {top}): the aggregates that would pass it are not "
                            "formed, so the values are too low in C2; raise --max-size"
                            + ("" if max_size is not None else
                               " (it grew to its limit)"))
        extra = {"S_free": fine.S}
        est = None
        if coarse is not None:
            errs, est = _estimate(fine, coarse, common["rtol"], path, (C0, C1, C2))
            extra.update(errs)
            if est > accuracy:
                warnings.append(f"the error estimate {est:.2g} (from half the section "
                                f"density) exceeds the accuracy {accuracy:g}")
            if common["cell_average"] and not grid.is_exact:
                warnings.append("the cell-average placement's error does not fall regularly "
                                "with the section density: the estimate from half of it "
                                "may not bound it")
        warnings.extend(notes)
        if fine.reason:
            warnings.append(f"integration stopped at theta = {stopped_at:.6g}: {fine.reason};"
                            " later rows are omitted")
        settings = {"mode": mode, "accuracy": accuracy, "path": path.name, "exact_max": exact_max,
                    "sections_per_doubling": density, "max_size": top,
                    "extrapolated": extrapolated, **common}
        settings.pop("compiled")
        settings["placement"] = "cell-average" if settings.pop("cell_average") else "pivot"
        settings["eigenmode"] = settings.pop("eigen_tol") > 0.0
        counters = {"classes": grid.size, "exact_classes": grid.n_exact, **fine.work,
                    "mass_defect": defect, "top_octave_mass": tail,
                    "max_size_extensions": fine.extensions,
                    "eigenmode_from": fine.eigenmode_from,
                    "error_estimate": est, "warnings": "\n".join(warnings)}
        message = (f"{mode}: {grid.size} classes ({grid.n_exact} exact) up to size {top}"
                   + (f", {density} sections per doubling" if density else "")
                   + f"; {common['integrator']} rtol={common['rtol']:g}")
        if fine.extensions:
            message += f" (top raised {fine.extensions} time(s) during the integration)"
        if extrapolated:
            message += f"; moments extrapolated from {density // 2} and {density}"
        if est is not None:
            message += f"; error estimate {est:.2g}"
        if warnings:
            message += "; warning: " + "; ".join(warnings)
        return MixingResult(
            theta=fine.theta, C0=C0, C1=C1, C2=C2, model=model, method=self.name,
            status=status, message=message, settings=settings, counters=counters,
            stopped_at=stopped_at, theta_requested=theta if n < theta.size else None,
            distribution=DistributionBuilder(fine.theta, grid, fine.C),
            extra={k: v[:n] for k, v in extra.items()})


def _estimate(fine: Run, coarse: Run, rtol: float, path: Path = None, values=None):
    """Error columns of C0, C1, C2 (relative to ``values``, default the fine solve's
    moments) and their common relative size.

    Every row gets the same relative bound, the path's share (``richardson``) of the largest
    relative difference of the moments from half the section density over the run, plus
    ``floor`` x rtol for the time integration: a row where the two solves happen to cross is
    not taken as exact.
    """
    path = ACCURATE if path is None else path
    n = min(fine.theta.size, coarse.theta.size)
    worst = 0.0
    for f, c in zip(fine.moments, coarse.moments, strict=True):
        f, c = f[:n], c[:n]
        ok = f > 0
        if np.any(ok):
            worst = max(worst, float(np.max(np.abs(f[ok] - c[ok]) / f[ok])))
    rel = path.richardson * worst + path.floor * rtol
    values = fine.moments if values is None else values
    cols = {f"{name}_err": rel * np.abs(f[:n])
            for name, f in zip(("C0", "C1", "C2"), values, strict=True)}
    return cols, rel


#: Observed order of the fixed-pivot rule's error in 1/(sections per doubling): 1.98-2.19
#: for C2 of Scott's constant-kernel case (t = 10 to 1000, 1 to 32 sections per doubling).
ORDER = 2.0


def _extrapolated(fine: Run, coarse: Run):
    r"""Richardson's extrapolation of C0, C1, C2 from the fine solve and the one at half its
    density, for an error falling as density^-ORDER: :math:`R = f\,(f/c)^{1/(2^p - 1)}`.

    The geometric form equals the usual :math:`f + (f - c)/(2^p - 1)` to first order in the
    relative difference, stays positive, and also removes the leading error of a late
    exponential decay whose rate depends on the density. Rows where either solve is not
    positive keep the fine value. The distribution stays the fine solve's: its error, like
    that of R, is within the estimate of :func:`_estimate` (shown on the coarse path's set of
    cases, see BENCHMARKS.md).
    """
    power = 1.0 / (2.0 ** ORDER - 1.0)
    n = fine.theta.size
    out = []
    for f, c in zip(fine.moments, coarse.moments, strict=True):
        f, c = f[:n], c[:n]
        ok = (f > 0) & (c > 0)
        ratio = np.where(ok, f / np.where(ok, c, 1.0), 1.0)
        out.append(f * ratio ** power)
    return out


def classes_at_most(n0: int, top: int, *, mode: str, exact_max: int,
                    sections_per_doubling: int) -> int:
    """At least the classes of ``make_grid(n0, max_size=top, ...)``, without building it."""
    if mode == "full":
        return max(int(top) - 1, 1)
    exact = max(min(int(exact_max), int(top)), 2)
    return min(int(top) - 1, exact + int(sections_per_doubling)
               * (math.ceil(math.log2(max(top / exact, 1.0))) + 2))


def _check_classes(n0: int, top: int, spec: dict) -> None:
    """Refuse, before allocating it, a grid of more than MAX_CLASSES classes."""
    k = classes_at_most(n0, top, **spec)
    if k > MAX_CLASSES:
        gib = 8.0 * k * k / 2**30
        raise ParameterError(
            f"discrete: a grid of about {k} classes up to size {top} ({spec['mode']} mode) "
            f"needs dense matrices of {gib:.3g} GiB each; at most {MAX_CLASSES} classes: "
            + ("lower --max-size or the initial size, or use --mode sectional"
               if spec["mode"] == "full" else
               "lower --exact-max or --sections-per-doubling"))


def _disperses(model: MixingModel) -> bool:
    """Whether clusters break up or shed particles (detachment, breakage), so that C0 and C1
    can fall by many decades (the discrete system's ``det_on``, ``brk_on``)."""
    r = rates.rates_of(model)
    return bool(r.detachment > 0 or r.beta > 0)


def _upwards(model: MixingModel) -> bool:
    """Whether anything carries mass upwards (attachment, aggregation): else no cluster ever
    exceeds the initial size, and the automatic grid ends there."""
    return bool(model.attachment or (model.aggregation and model.alpha > 0))


class _Budget:
    """The time limit of all the solves of one call, and the ladder's forecast of the next.

    A solve at twice the density has twice the classes and costs at least twice as much (the
    aggregation pairs grow as the classes squared): the forecast of the next solve is the
    last one's time times the larger of 2 and the ratio of the last two solves' times. The
    ladder does not start a solve forecast to pass the time limit (it would end with fewer
    rows than the solve before it); the result then says so in its warnings.
    """

    def __init__(self, time_limit: float):
        self.deadline = time.perf_counter() + time_limit
        self.took: list[float] = []
        self.notes: list[str] = []

    def left(self) -> float:
        return max(self.deadline - time.perf_counter(), 1e-3)

    @contextlib.contextmanager
    def timed(self):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.took.append(time.perf_counter() - start)

    def afford(self, density: int) -> bool:
        if len(self.took) < 2:
            return True
        last, before = self.took[-1], max(self.took[-2], 1e-9)
        forecast = last * max(2.0, last / before)
        if forecast <= self.deadline - time.perf_counter():
            return True
        self.notes.append(f"{density} sections per doubling not tried: forecast "
                          f"{forecast:.3g} s from the last two solves, past the time_limit "
                          f"(raise --time-limit for it)")
        return False


def _densities(run_at, mode, fixed, accuracy, rtol, progress, path, afford=None):
    """The fine solve, the half-density one (None in full mode) and the density chosen.

    A fixed density gets its half; otherwise the ladder doubles the density until the
    estimate meets ``accuracy``. A solve that stops early ends the ladder there, and so does
    ``afford(next density)`` when false (:class:`_Budget`).
    """
    if mode == "full":
        return run_at(1, progress), None, None
    if fixed is not None:
        fine = run_at(fixed, progress)
        coarse = run_at(max(1, fixed // 2), False) if fixed > 1 and fine.status == SUCCESS \
            else None
        return fine, coarse, fixed
    ladder = iter(path.ladder)
    density = next(ladder)
    coarse, fine = None, run_at(density, progress)
    for nxt in ladder:
        if fine.status != SUCCESS or (afford is not None and not afford(nxt)):
            break
        coarse, fine, density = fine, run_at(nxt, progress), nxt
        if _estimate(fine, coarse, rtol, path)[1] <= accuracy:
            break
    return fine, coarse, density


def _first_rows(run: Run, n: int, stopped: Run) -> Run:
    """``run`` cut to its first n rows, with the stop of the run that ended there."""
    return Run(run.grid, run.theta[:n], run.C[:n], run.S[:n], run.work, stopped.status,
               stopped.stopped_at, stopped.reason, run.extensions)
