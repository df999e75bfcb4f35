r"""Moment ODEs for ν, λ ∈ {0, 1} (Eqs. 23, 24, 27, 34-36 of McCoy & Madras 2005).

The equations

.. math::

   \frac{dC^{(0)}}{d\theta} = (N-1)\beta\,C^{(\nu)} - \alpha (C^{(0)})^2 \quad(23),\qquad
   \frac{dC^{(1)}}{d\theta} = (S - 1)\,C^{(\lambda)} \quad(24),\qquad
   S = C^{(1)}_0 - C^{(1)} \quad(26)

close for ν, λ ∈ {0, 1}, since :math:`C^{(\nu)}` and :math:`C^{(\lambda)}` are then
:math:`C^{(0)}` or :math:`C^{(1)}`. For ν = 1, λ = 1 this is Eq. 34 with Eq. 28; for ν = 1,
λ = 0 it is Eqs. 35-36. For ν = 0 the second moment closes as well (NOTES.md):

.. math::

   \frac{dC^{(2)}}{d\theta} = (1+S)\,C^{(\lambda)} + 2(S-1)\,C^{(1+\lambda)}
     + 2\alpha (C^{(1)})^2 + \beta (g(2) - 1)\,C^{(2)} .

Numerics
--------
To keep relative accuracy down to values of 1e-300, the state is integrated in variables
whose absolute error is the relative error of the moments:

* :math:`y = \ln C^{(0)}`;
* λ = 1: :math:`z = \ln C^{(1)}`, with :math:`dz/d\theta = S - 1`;
* λ = 0: :math:`I = \int_0^\theta C^{(0)}`, since :math:`d\ln(C^{(1)} - a)/d\theta = -C^{(0)}`
  gives :math:`C^{(1)} = a + e^{-I}` exactly (:math:`a = C^{(1)}_0 - 1`); a finite dispersal
  (:math:`C^{(1)}_0 < 1`) is then the event :math:`I = -\ln(1 - C^{(1)}_0)`;
* ν = 0: :math:`w = \ln C^{(2)}`.

LSODA (stiff/non-stiff switching) integrates them with rtol = 3e-14, atol = 1e-14 by default.
Near a finite dispersal C1 is the small difference :math:`(1 - C^{(1)}_0)(e^{I_d - I} - 1)`,
so its absolute error is the global error of I; where that case has no C2 equation (ν = 1)
the default ``integrator="auto"`` takes DOP853, which keeps it near 1e-16, and falls back to
LSODA if the problem proves stiff. The validity horizon (:math:`C^{avg} = 1`) and the
dispersal time are located by event detection. After a dispersal,
:math:`C^{(0)} = C^{(1)} = C^{(2)} = 0`: no mass, no clusters.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import MixingModel
from ..numerics.log_moments import (
    dispersal_integral,
    log_mass_from_integral,
    negligible_span,
    second_moment_log_rate,
)
from ..rates import attachment_rate, breakage_cluster_gain, detachment_rate
from ..result import DISPERSED, SUCCESS, MixingResult
from .base import Option, Solver, truncate_overflow


class MomentSystem:
    """The transformed moment ODEs of one model: state layout, right side and events."""

    def __init__(self, model: MixingModel):
        self.model = model
        self.rates = model.rates()  # built once by the model, kept there
        #: (N-1)β and α of Eq. 23 (0 for a process switched off)
        self.gain = breakage_cluster_gain(self.rates)
        self.alpha = self.rates.alpha
        self.has_c2 = model.nu == 0
        self.i_disp = dispersal_integral(self.model) if model.lam == 0 else None

    def initial_state(self) -> np.ndarray:
        m = self.model
        second = 0.0 if m.lam == 0 else math.log(m.c10)
        state = [math.log(m.c00), second]
        if self.has_c2:
            state.append(2.0 * math.log(m.c10) - math.log(m.c00))  # C1_0^2 may underflow
        return np.array(state)

    def log_moments(self, state: np.ndarray):
        """(ln C0, ln C1, ln C2 or None) of states, shape (n_state,) or (n_state, n_points)."""
        log_c1 = (log_mass_from_integral(self.model, state[1]) if self.model.lam == 0
                  else state[1])
        return state[0], log_c1, (state[2] if self.has_c2 else None)

    def moments(self, state: np.ndarray):
        """(C0, C1, C2 or None) of states with shape (n_state,) or (n_state, n_points)."""
        with np.errstate(over="ignore", under="ignore"):
            return tuple(None if v is None else np.exp(v) for v in self.log_moments(state))

    def rhs(self, t, state):
        m = self.model
        log_c0, log_c1, log_c2 = self.log_moments(state)
        with np.errstate(over="ignore", under="ignore"):
            C0, C1 = float(np.exp(log_c0)), float(np.exp(log_c1))  # inf, not OverflowError
            # d ln C0/dθ = b C^(ν)/C0 - α C0 (Eq. 23)
            ratio = float(np.exp(log_c1 - log_c0)) if log_c1 > -math.inf else 0.0  # C1/C0
            dy = self.gain * (1.0 if m.nu == 0 else ratio) - self.alpha * C0
        if m.lam == 0:
            d1 = C0  # dI/dθ
        else:
            r = self.rates  # d ln C1/dθ = S - 1 (Eq. 24)
            d1 = attachment_rate(r, 1.0, m.c10 - C1) - detachment_rate(r, 1.0)
        out = [dy, d1]
        if self.has_c2:
            out.append(float(second_moment_log_rate(self.model, log_c0, log_c1, log_c2)))
        return out

    def overflow_event(self):
        def event(t, state):  # ln C0 reaching ln(1e300): C0 leaves the float range
            return float(690.0 - state[0])

        event.terminal = True
        event.direction = -1
        return event

    def horizon_event(self):
        def event(t, state):  # sign of ln(C1/C0), bounded so that C1 -> 0 stays finite
            log_c0, log_c1, _ = self.log_moments(state)
            # + 1e-12: a start at C1 = C0 to rounding is not yet a root (Cavg not below one)
            return math.tanh(float(log_c1 - log_c0)) + 1e-12

        event.terminal = False
        event.direction = -1
        return event

    def dispersal_event(self):
        i_d = self.i_disp

        def event(t, state):
            return float(i_d - state[1])

        event.terminal = True
        event.direction = -1
        return event


def _never(t, state):
    """An event that never fires (in place of one whose root is the initial state)."""
    return 1.0


class _OverBudget(Exception):
    """The explicit integrator spent its budget: the problem is stiff."""


class MomentSolver(Solver):
    """Integrates Eqs. 23-27 (and C2 for ν = 0) for ν, λ ∈ {0, 1}."""

    name = "moments"
    options = {
        "rtol": Option(3e-14, "relative tolerance of the ODE integration (on ln C0, ln C1, "
                              "ln C2 or the integral of C0)", kind="float", low=2.3e-14,
                       high=1e-2),
        "atol": Option(1e-14, "absolute tolerance of the ODE integration", kind="float",
                       low=0.0, low_open=True, high=1e-2),
        "integrator": Option("auto", "scipy solve_ivp method; auto: LSODA, or DOP853 where a "
                                     "finite dispersal can occur without C2", kind="choice",
                             choices=("auto", "LSODA", "DOP853", "RK45", "Radau", "BDF")),
    }
    #: Right-side evaluations the explicit DOP853 may spend before ``auto`` falls back to LSODA.
    EXPLICIT_BUDGET = 200_000

    def supports(self, model: MixingModel) -> str | None:
        if model.nu not in (0.0, 1.0) or model.lam not in (0.0, 1.0):
            return (f"the moment equations close only for nu, lam in {{0, 1}} "
                    f"(got nu = {model.nu:g}, lam = {model.lam:g}); use method qmom")
        return None

    def _integrate(self, system, state0, t_end, rtol, atol, events, integrator):
        """solve_ivp with the chosen method; ``auto`` is LSODA, except where a finite
        dispersal can occur without C2 (λ = 0, C1_0 < 1, ν = 1): there the global error of
        ∫C0 sets C1's absolute error near dispersal, and DOP853 keeps it near 1e-16; if it
        turns out stiff (over :attr:`EXPLICIT_BUDGET` evaluations) LSODA takes over."""
        from scipy.integrate import solve_ivp

        kw = dict(rtol=rtol, atol=atol, dense_output=True, events=events)
        if integrator == "auto" and system.i_disp is not None and not system.has_c2:
            count = [0]

            def rhs(t, y):
                count[0] += 1
                if count[0] > self.EXPLICIT_BUDGET:
                    raise _OverBudget
                return system.rhs(t, y)

            try:
                return solve_ivp(rhs, (0.0, t_end), state0, method="DOP853",
                                 **{**kw, "rtol": max(rtol, 1e-13)}), "DOP853"
            except _OverBudget:
                pass
        method = "LSODA" if integrator == "auto" else integrator
        return solve_ivp(system.rhs, (0.0, t_end), state0, method=method, **kw), method

    def _solve(self, model, theta, rtol, atol, integrator):
        system = MomentSystem(model)
        state0 = system.initial_state()
        lc0, lc1, _ = system.log_moments(state0)
        at_horizon = lc1 - lc0 < -1e-12  # starting below one particle per cluster
        events = [_never if at_horizon else system.horizon_event(), system.overflow_event()]
        if system.i_disp is not None:
            events.append(system.dispersal_event())
        t_end = float(theta[-1])
        n = len(state0)
        states = np.empty((n, theta.size))
        nfev = njev = 0
        horizon = t_disp = None
        if t_end > 0 and negligible_span(t_end, system.rhs(0.0, state0)):
            t_end = 0.0  # nothing changes to rounding over so short a span (θ ~ 1e-300)
        if t_end > 0:
            sol, integrator = self._integrate(system, state0, t_end, rtol, atol, events,
                                              integrator)
            if sol.status == -1:
                raise RuntimeError(f"moment integration failed: {sol.message}")
            nfev, njev = int(sol.nfev), int(getattr(sol, "njev", 0))
            if sol.t_events[0].size:
                horizon = float(sol.t_events[0][0])
            if len(events) > 2 and sol.t_events[2].size:
                t_disp = float(sol.t_events[2][0])
            t_stop = float(sol.t[-1])
            inside = theta <= t_stop
            states[:, inside] = sol.sol(theta[inside])
            states[:, ~inside] = sol.y[:, -1:]
            if sol.t_events[1].size:  # overflow: mark the rows past it for truncation
                states[0, ~inside] = np.inf
        else:
            states[:] = state0[:, None]
        with np.errstate(over="ignore"):
            C0, C1, C2 = system.moments(states)
        C0 = np.array(C0, dtype=float)
        C1 = np.array(C1, dtype=float)
        if C2 is not None:
            C2 = np.array(C2, dtype=float)
        status, message = SUCCESS, f"{integrator} rtol={rtol:g} atol={atol:g}"
        if t_disp is not None:
            gone = theta >= t_disp
            for arr in (C0, C1, C2):
                if arr is not None:
                    arr[gone] = 0.0
            status = DISPERSED
            message = f"cluster mass reached zero at theta = {t_disp:.12g}"
        if horizon is None and (C1[0] < C0[0] or at_horizon):
            horizon = 0.0
        fields = truncate_overflow(dict(theta=theta, C0=C0, C1=C1, C2=C2, status=status,
                                        message=message))
        if horizon is not None:  # else: from the rows, as for every result
            fields["validity_horizon"] = horizon
        return MixingResult(**fields, model=model, method=self.name,
                            dispersal_time=t_disp,
                            settings={"rtol": rtol, "atol": atol, "integrator": integrator},
                            counters={"nfev": nfev, "njev": njev})
