r"""Quadrature method of moments for any real mass exponents ν, λ >= 0.

The moment equations of McCoy & Madras (2005) close only for ν, λ ∈ {0, 1}. For other
exponents (λ = 2/3 for detachment at the cluster surface, 0 < ν < 1) this solver tracks the
integer moments :math:`C^{(0)}, \dots, C^{(2K-1)}` of the continuous model and closes their
equations with a K-node Gauss quadrature rebuilt from them at every evaluation
(McGraw 1997; Marchisio & Fox 2005).

The moment equations
--------------------
Eq. 11 of McCoy & Madras (2005) in dimensionless form (Eq. 22; NOTES.md), with sizes
:math:`\xi = x/x_m` and the mass balance :math:`S = C^{(1)}_0 - C^{(1)}` (Eq. 26), is

.. math::

   \frac{dC^{(n)}}{d\theta} = S\int[(\xi+1)^n - \xi^n]\,\xi^\lambda c\,d\xi
     + \int[(\xi-1)^n - \xi^n]\,\xi^\lambda c\,d\xi
     - 2\alpha C^{(0)} C^{(n)} + \alpha\sum_{j=0}^n \binom{n}{j} C^{(n-j)} C^{(j)}
     + \beta\,[g(n) - 1]\,C^{(n+\nu)} ,

where :math:`g(n)` is the kernel moment of Eq. 12 (either kernel,
:meth:`~granmix.model.MixingModel.g`). With the quadrature
:math:`c(\xi) \approx \sum_i w_i\,\delta(\xi - \xi_i)`, every integral becomes a sum over
the nodes: the attachment and detachment shifts are expanded as
:math:`(\xi\pm1)^n - \xi^n = \sum_{j<n}\binom{n}{j}(\pm1)^{n-j}\xi^j`, so that they and the
breakage term need the moments :math:`C^{(j+\lambda)}` and :math:`C^{(n+\nu)}`, and

.. math::

   C^{(p)} \approx \sum_{i=1}^{K} w_i\,\xi_i^p .

Where p is an integer below 2K the Gauss rule reproduces the tracked moment exactly, and the
tracked value itself is used. Hence for ν, λ ∈ {0, 1} the equations for :math:`C^{(0)}` and
:math:`C^{(1)}` (Eqs. 23, 24) are the exact moment equations, and so is the one for
:math:`C^{(2)}` when ν = 0; only the top moments of ν = 1 use the quadrature.

Numerics
--------
* **Scaling.** The state is :math:`\ln C^{(0)}`, :math:`\ln C^{(1)}` and
  :math:`\ln\mu_n` (n >= 2) of the normalised moments :math:`\mu_n = C^{(n)}/(C^{(0)} s^n)`
  with the mean size :math:`s = C^{(1)}/C^{(0)}`. The :math:`\mu_n` are O(1)-O(n!) while
  the :math:`C^{(n)}` span :math:`10^{\pm 40}` and more, so the integrator's error control
  acts on their relative errors, and Wheeler's algorithm
  (:mod:`granmix.numerics.quadrature`) works on them directly.
* **Adaptive node count.** The initial state of Eq. 13 is one cluster size: a one-node
  measure, whose Hankel matrices are singular. After each accepted step the driver counts
  the nodes the moments support above their noise (a running error bound scaled by the
  integration tolerance) and from then on the right side uses that many: the solve starts
  with one node and gains nodes as the population spreads, never flickering between counts.
* **Integrator.** LSODA (stiff/non-stiff switching) on that state, stepped one step at a
  time with at most ``max_steps`` steps (reaching the cap ends the solve with status
  :data:`~granmix.result.STOPPED_UNREALIZABLE` and a message saying so: in practice it
  happens only where the moments approach the edge of realizability, or for K >= 7); the
  dense output gives the requested θ. Exceptions from the inversion end the solve the
  same way; a moment beyond 1e±300 ends it with
  :data:`~granmix.result.STOPPED_OVERFLOW`.
* **Horizon.** After each step the solver checks (i) :math:`C^{avg} = C^{(1)}/C^{(0)} \ge 1`
  and (ii) that the moments are realizable by a distribution on sizes >= 0: every
  recurrence coefficient :math:`b_k > 0` and every node > 0 (a node lighter than
  :data:`~granmix.numerics.quadrature.ZERO_SIZE` = 1e-6 particles counts as having reached
  zero: it approaches 0 only asymptotically). The first θ where either fails
  (located by root finding on the dense output) ends the solve: the result holds the rows
  up to it, with status :data:`~granmix.result.STOPPED_CAVG` or
  :data:`~granmix.result.STOPPED_UNREALIZABLE`, and ``horizon = stopped_at`` = that θ.
* **Error estimate.** With ``error_estimate=True`` (default) the model is solved again
  with K + 1 nodes; ``extra["C0_err"]`` and ``extra["C1_err"]`` are the absolute
  differences on the rows both runs cover (the K - 1 difference on rows only the K-node
  run reaches, when K >= 2; the value itself where neither reaches; such rows are counted
  in ``counters``). The convergence in K is algebraic for fractional λ (below), so the
  K vs K + 1 difference is an estimate of the error's size, not a bound.

Notes
-----
The continuous model lets detachment act on clusters lighter than one particle (NOTES.md):
the exact moments then drift towards those of a distribution reaching negative sizes, which
is why the realizability horizon exists even where every term is exact (ν = λ = 0).
The paper has no such horizon: it is a property of the continuous model that the paper's
closed forms hide, since they never reconstruct the distribution.

Known limitation: with the equal-fragment kernel and many daughters (N >= 7), whose sizes
form a lattice N-fold apart, K >= 4 can lose realizability (or crawl) very early, while
C^avg is still huge; fewer nodes then go further.

For fractional λ the Gauss rule converges only algebraically in K: :math:`\xi^\lambda` is
not smooth at ξ = 0, and the continuous model keeps mass near (and at) zero size. Against an
exact master equation on integer sizes (``tests/test_qmom.py``) the error of
:math:`C^{(1)}` falls roughly as :math:`K^{-2}` to :math:`K^{-3}`, and the K vs K + 1
difference is about a third to a half of the true error. The breakage term with
fractional ν, on a population of sizes >= one particle, converges much faster.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..model import MixingModel
from ..numerics import lazy_module
from ..rates import as_array
from ..result import STOPPED_CAVG, STOPPED_OVERFLOW, STOPPED_UNREALIZABLE, SUCCESS, MixingResult
from .base import Option, Solver

if TYPE_CHECKING:  # the import graph (import-linter) sees it; it is loaded on first use
    from ..numerics import quadrature  # noqa: F401 - an edge of the import graph only
#: The compiled QMOM numerics (numba): imported by the first solve, not by reading options.
Q = lazy_module("granmix.numerics.quadrature")

#: Largest node count accepted. The Hankel inversion loses digits fast with K: from K = 7 on
#: the solves of the Figure 2 families already crawl or lose realizability early.
MAX_NODES = 8



def _flag_text(flag: int, default: str) -> str:
    """What a realizability flag of :func:`~granmix.numerics.quadrature.qmom_inversion` means."""
    return {Q.NEGATIVE_B: "a recurrence coefficient b_k became negative",
            Q.NEGATIVE_NODE: "a quadrature node reached zero or negative size",
            Q.NOT_FINITE: "the moments are not finite"}.get(flag, default)


class QMOMSystem:
    """The QMOM right side of one model with K nodes: state layout, rates, checks."""

    def __init__(self, model: MixingModel, nodes: int, rtol: float):
        self.model = model
        self.k = nodes
        n = 2 * nodes
        self.n_track = n
        self.binom = np.array([[math.comb(i, j) for j in range(n)] for i in range(n)],
                              dtype=float)
        # β (g(n) - 1): breakage's rate per unit C^(n+ν) (Eq. 11), 0 when breakage is off
        self.breakage = model.rates().beta * (np.asarray(model.g(np.arange(n, dtype=float)),
                                                         dtype=float) - 1.0)
        self.breakage[1] = 0.0  # g(1) = 1 exactly: breakage conserves mass
        # relative noise of the moments: integration error, not only rounding
        self.delta = max(10.0 * rtol, 1e-13)
        self.rates = model.rates()
        self._rates_array = as_array(self.rates)
        #: nodes the right side uses: grows between steps (see :meth:`trust`)
        self.trusted_nodes = 1
        self.trust_margin = 100.0
        self.nfev = 0

    def initial_state(self) -> np.ndarray:
        """One cluster size :math:`C^{avg}_0` (Eq. 13): ln C0_0, ln C1_0 and ln μ_n = 0."""
        m = self.model
        z = np.zeros(self.n_track)
        z[0] = math.log(m.c00)
        z[1] = math.log(m.c10)
        return z

    def rhs(self, t, y):
        self.nfev += 1
        return Q.qmom_rates(y, self.k, self._rates_array, self.delta, self.trusted_nodes,
                          self.breakage, self.binom)

    def trust(self, k: int) -> None:
        """Use k nodes from now on (k were supported above the noise at an accepted step).

        The right side builds only the trusted number of nodes, which grows between steps.
        Were the count decided at every evaluation, a node whose recurrence coefficient sits
        near the noise level would be dropped and re-added from one evaluation to the next,
        and the integrator would crawl over the jumps of the quadrature error.
        """
        if k > self.trusted_nodes:
            self.trusted_nodes = int(k)

    def supported_nodes(self, y) -> int:
        """Nodes the state supports with every new :math:`b_k` above ``trust_margin`` times
        the noise, so that a node joins only once its position is well determined."""
        _, nodes, _, _ = Q.qmom_inversion(y, self.k, self.delta * self.trust_margin,
                                          self.trusted_nodes)
        return int(nodes.size)

    def check(self, y) -> tuple[int, int, float]:
        """(flag, nodes used, smallest node in particles) of a state."""
        if not np.all(np.isfinite(y)):
            return Q.NOT_FINITE, 0, math.nan
        _, nodes, _, flag = Q.qmom_inversion(y, self.k, self.delta, self.trusted_nodes)
        return int(flag), int(nodes.size), float(nodes.min() * math.exp(y[1] - y[0]))

    def moments(self, states: np.ndarray):
        """C0, C1 and (K >= 2) C2 of states with shape (n_track, n_points)."""
        return (np.exp(states[0]), np.exp(states[1]),
                np.exp(self.log_c2(states)) if self.n_track > 2 else None)

    @staticmethod
    def log_c2(states):
        r""":math:`\ln C^{(2)} = \ln C^{(0)} + 2\ln s + \ln\mu_2`."""
        return 2.0 * states[1] - states[0] + states[2]

    def overflows(self, state) -> bool:
        """True when a tracked moment leaves the floating-point range (or is not finite)."""
        if not np.all(np.isfinite(state)):
            return True
        logs = [state[0], state[1]]
        if self.n_track > 2:
            logs.append(self.log_c2(state))
        return bool(np.max(np.abs(logs)) > Q.LOG_LIMIT
                    or np.max(np.abs(state[2:]), initial=0.0) > Q.LOG_LIMIT)


def _locate(fun, t0, t1, *, xtol):
    """First t in (t0, t1] where the predicate ``fun`` turns False (bisection)."""
    lo, hi = t0, t1
    while hi - lo > xtol * max(1.0, abs(hi)):
        mid = 0.5 * (lo + hi)
        if fun(mid):
            lo = mid
        else:
            hi = mid
    return hi


def _locate_stop(system, dense, t_old, t_new, *, cavg_ok, overflow, flag):
    """The earliest limit met inside the step (t_old, t_new]: (theta, status, message)."""
    from scipy.optimize import brentq

    candidates = []
    if not cavg_ok:
        def gap(t):
            return float(dense(t)[1] - dense(t)[0])

        g_old, g_new = gap(t_old), gap(t_new)
        if g_old <= 0 or g_new >= 0:  # no sign change inside: at the step's end it is
            tc = t_old if g_old <= 0 else t_new
        else:
            tc = brentq(gap, t_old, t_new, xtol=1e-14 * max(1.0, t_new), rtol=1e-14)
        candidates.append((tc, STOPPED_CAVG, "mean cluster size C1/C0 fell below one "
                                             f"particle at theta = {tc:.6g}"))
    if overflow:
        tc = _locate(lambda t: not system.overflows(dense(t)), t_old, t_new, xtol=1e-12)
        candidates.append((tc, STOPPED_OVERFLOW,
                           f"a moment left the floating-point range at theta = {tc:.6g}"))
    elif flag != Q.REALIZABLE:
        tc = _locate(lambda t: system.check(dense(t))[0] == Q.REALIZABLE, t_old, t_new,
                     xtol=1e-12)
        f2, _, _ = system.check(dense(tc))
        why = _flag_text(f2, _flag_text(flag, "realizability check failed"))
        candidates.append((tc, STOPPED_UNREALIZABLE,
                           f"moments stop being realizable at theta = {tc:.6g}: {why} "
                           f"(K = {system.k})"))
    return min(candidates, key=lambda c: c[0])


def integrate(system: QMOMSystem, theta: np.ndarray, rtol: float, max_steps: int):
    """Step LSODA over the grid; stop at the horizon. Returns a dict of raw outputs."""
    from scipy.integrate import LSODA

    y0 = system.initial_state()
    n = y0.size
    states = np.empty((n, theta.size))
    filled = 0
    stop = None  # (theta, status, message)
    steps = 0
    if system.model.cavg0 < 1.0:
        stop = (0.0, STOPPED_CAVG, f"C_avg_0 = {system.model.cavg0:g} is below one particle")
    t_end = float(theta[-1])
    used = np.zeros(theta.size)  # nodes the quadrature had at each row
    while filled < theta.size and theta[filled] <= 0.0:
        states[:, filled] = y0
        used[filled] = 1
        filled += 1
    if stop is None and t_end > 0.0:
        solver = LSODA(system.rhs, 0.0, y0, t_end, rtol=rtol, atol=rtol)
        while solver.status == "running":
            t_old = solver.t
            if steps >= max_steps:
                flag, k_used, umin = system.check(solver.y)
                stop = (float(t_old), STOPPED_UNREALIZABLE,
                        f"integrator work limit of {max_steps} steps reached at theta = "
                        f"{t_old:.6g} ({k_used} node(s), smallest node {umin:.3g} particles): "
                        "the moments are close to unrealizable")
                break
            try:
                msg = solver.step()
            except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError,
                    ValueError) as exc:
                stop = (float(t_old), STOPPED_UNREALIZABLE,
                        f"quadrature inversion failed at theta = {t_old:.6g}: {exc}")
                break
            steps += 1
            if solver.status == "failed":
                flag, k_used, umin = system.check(solver.y)
                stop = (float(t_old), STOPPED_UNREALIZABLE,
                        f"LSODA failed at theta = {t_old:.6g} ({msg}); {k_used} node(s), "
                        f"smallest node {umin:.3g} particles")
                break
            t_new = float(solver.t)
            y_new = solver.y
            dense = None
            bad_overflow = system.overflows(y_new)
            flag, k_new, _ = system.check(y_new) if not bad_overflow else (Q.NOT_FINITE, 0, 0.0)
            cavg_ok = y_new[1] >= y_new[0]
            if flag == Q.REALIZABLE and k_new > system.trusted_nodes:
                system.trust(system.supported_nodes(y_new))
            if bad_overflow or flag != Q.REALIZABLE or not cavg_ok:
                dense = solver.dense_output()
                stop = _locate_stop(system, dense, t_old, t_new, cavg_ok=cavg_ok,
                                    overflow=bad_overflow, flag=flag)
            # fill requested rows up to t_new (or the stop)
            t_lim = t_new if stop is None else stop[0]
            j = filled
            while j < theta.size and theta[j] <= t_lim:
                j += 1
            if j > filled:
                if dense is None:
                    dense = solver.dense_output()
                states[:, filled:j] = dense(theta[filled:j]).reshape(n, -1)
                for i in range(filled, j):
                    used[i] = system.check(states[:, i])[1]
                filled = j
            if stop is not None:
                break
    return {"states": states[:, :filled], "filled": filled, "stop": stop, "steps": steps,
            "nodes_used": used[:filled]}


class QMOMSolver(Solver):
    """Quadrature method of moments: any real ν, λ >= 0 (Eq. 11 closed by Gauss quadrature).

    Options
    -------
    nodes : int
        K, the number of quadrature nodes (2K moments are tracked). Default 4, chosen by
        the convergence study of :mod:`granmix.studies.qmom_convergence`.
    rtol : float
        Tolerance of LSODA on :math:`\\ln C^{(n)}` (relative error of the moments).
    error_estimate : bool
        Also solve with K + 1 nodes and put the differences in ``extra``.
    max_steps : int
        Cap on integrator steps; the solve stops with a message when it is reached.
    """

    name = "qmom"
    options = {
        "nodes": Option(4, "number K of quadrature nodes (2K moments tracked); the result also "
                           "carries the K vs K+1 difference as C0_err, C1_err", kind="int",
                        low=1, high=MAX_NODES, high_open=False),
        "rtol": Option(1e-10, "tolerance of LSODA on ln C(n) (relative error of the moments)",
                       kind="float", low=1e-13, high=1e-2),
        "error_estimate": Option(True, "also solve with K+1 nodes and report the differences "
                                       "as C0_err, C1_err", kind="bool"),
        "max_steps": Option(20000, "cap on integrator steps; the solve stops with a message "
                                   "when it is reached", kind="int", low=1),
    }

    def supports(self, model: MixingModel) -> str | None:
        return None

    def _solve(self, model, theta, nodes, rtol, error_estimate, max_steps):
        k = nodes
        res = self._run(model, theta, k, rtol, max_steps)
        if error_estimate:
            res = self._add_error_estimate(res, model, theta, k, rtol, max_steps)
        return res

    def _run(self, model, theta, k, rtol, max_steps) -> MixingResult:
        system = QMOMSystem(model, k, rtol)
        raw = integrate(system, theta, rtol, max_steps)
        states = raw["states"]
        filled = raw["filled"]
        if k >= 2:
            C0, C1, C2 = system.moments(states)
        else:
            C0, C1 = np.exp(states[0]).copy(), np.exp(states[1]).copy()
            C2 = None
        at_start = theta[:filled] == 0.0  # the initial state exactly, without exp(log) rounding
        C0[at_start], C1[at_start] = model.c00, model.c10
        if C2 is not None:
            C2[at_start] = model.c10 ** 2 / model.c00
        used = raw["nodes_used"]
        stop = raw["stop"]
        settings = {"nodes": k, "rtol": rtol, "integrator": "LSODA",
                    "moment_noise": system.delta}
        counters = {"nfev": system.nfev, "steps": raw["steps"]}
        kw = {}
        if stop is not None:
            t_stop, status, message = stop
            kw = {"stopped_at": t_stop, "status": status, "message": message,
                  "stop_reason": message, "theta_requested": theta}
            if status == STOPPED_CAVG:  # the stop is the validity horizon
                kw["validity_horizon"] = t_stop
        else:
            kw = {"status": SUCCESS, "message": f"QMOM, K = {k} nodes, LSODA rtol={rtol:g}"}
        return MixingResult(theta=theta[:filled], C0=C0, C1=C1, C2=C2, model=model,
                            method=self.name, settings=settings, counters=counters,
                            extra={"nodes_used": used}, **kw)

    def _add_error_estimate(self, res, model, theta, k, rtol, max_steps) -> MixingResult:
        """``res`` with ``C0_err``, ``C1_err``: |K - (K+1)| where both exist, else |K - (K-1)|.

        Rows that neither comparison run reaches get the value itself (no digit verified).
        """
        n = res.theta.size
        err0 = np.zeros(n)
        err1 = np.zeros(n)
        have = np.zeros(n, dtype=bool)
        counters = dict(res.counters)
        for other in (k + 1, k - 1):
            if other < 1 or other > MAX_NODES or have.all():
                continue
            ref = self._run(model, theta, other, rtol, max_steps)
            m = min(ref.theta.size, n)
            rows = np.arange(n) < m
            todo = rows & ~have
            err0[todo] = np.abs(res.C0[todo] - ref.C0[:m][todo[:m]])
            err1[todo] = np.abs(res.C1[todo] - ref.C1[:m][todo[:m]])
            if other == k - 1:
                counters["error_rows_from_k_minus_1"] = int(todo.sum())
            have |= rows
        # rows that no comparison run reaches: no digit is verified, the error is the value
        err0[~have] = res.C0[~have]
        err1[~have] = res.C1[~have]
        counters["error_rows_without_estimate"] = int((~have).sum())
        return res.replace(extra={**res.extra, "C0_err": err0, "C1_err": err1},
                           counters=counters,
                           settings={**res.settings, "error_estimate": f"K={k} vs K={k + 1}"})
