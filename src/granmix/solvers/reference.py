r"""Reference solver: the paper's raw moment equations, integrated as printed, by solve_ivp.

For ν, λ ∈ {0, 1} the moments close (Eqs. 23, 24, 26 of McCoy & Madras 2005):

.. math::

   \frac{dC^{(0)}}{d\theta} = (N-1)\beta\,C^{(\nu)} - \alpha (C^{(0)})^2, \qquad
   \frac{dC^{(1)}}{d\theta} = (S - 1)\,C^{(\lambda)}, \qquad S = C^{(1)}_0 - C^{(1)},

with :math:`C^{(\nu)}, C^{(\lambda)} \in \{C^{(0)}, C^{(1)}\}`. This module integrates them
in the moments themselves, with no change of variables, no event location and no special
case: a baseline against which the transformed integration of
:mod:`granmix.solvers.moments` (log variables, the integral of C0, dispersal events) and the
closed forms of :mod:`granmix.solvers.analytic` are checked. Its accuracy is that of
solve_ivp's tolerances on the raw values, so it loses relative accuracy where the moments
become small (1e-30 and below); it refuses the one case the raw equations cannot follow, a
finite dispersal (λ = 0, :math:`C^{(1)}_0 < 1`), where C1 crosses zero.

It is also the example of the solver contract (:mod:`granmix.solvers.base`): one module and
one registry line, with its options declared once; ``granmix solve --method reference``
and its flags come from here.
"""

from __future__ import annotations

import numpy as np

from ..model import MixingModel
from ..rates import attachment_rate, breakage_cluster_gain, detachment_rate
from .base import Option, Solver, count, counted


class ReferenceSolver(Solver):
    """Eqs. 23-24 in the raw moments, by ``scipy.integrate.solve_ivp``."""

    name = "reference"
    options = {
        "rtol": Option(1e-10, "relative tolerance of solve_ivp", kind="float", low=1e-13,
                       high=1e-2),
        "atol": Option(1e-300, "absolute tolerance of solve_ivp", kind="float", low=0.0,
                       low_open=True, high=1e-2),
        "integrator": Option("LSODA", "solve_ivp method", kind="choice",
                             choices=("LSODA", "DOP853", "RK45", "Radau", "BDF")),
    }

    def supports(self, model: MixingModel) -> str | None:
        if model.nu not in (0.0, 1.0) or model.lam not in (0.0, 1.0):
            return (f"the moment equations close only for nu, lam in {{0, 1}} "
                    f"(got nu = {model.nu:g}, lam = {model.lam:g})")
        if model.lam == 0 and model.c10 < 1 and model.detachment:
            return "a finite dispersal (lam = 0, C1_0 < 1) needs method moments"
        return None

    def _solve(self, model, theta, rtol, atol, integrator):
        r = model.rates()
        gain = breakage_cluster_gain(r)

        def rhs(t, c):
            c0, c1 = c
            c_nu = c0 if r.nu == 0 else c1
            c_lam = c0 if r.lam == 0 else c1
            S = r.c10 - c1
            return [gain * c_nu - r.alpha * c0 * c0,
                    (attachment_rate(r, 1.0, S) - detachment_rate(r, 1.0)) * c_lam]

        y = np.empty((2, theta.size))
        y[:, theta == 0] = [[r.c00], [r.c10]]
        later = theta > 0
        count("nfev", 0)  # the base class counts the right side's evaluations
        if later.any():
            from scipy.integrate import solve_ivp

            sol = solve_ivp(counted(rhs), (0.0, float(theta[-1])), [r.c00, r.c10],
                            method=integrator, t_eval=theta[later], rtol=rtol, atol=atol)
            if not sol.success:
                raise RuntimeError(f"solve_ivp: {sol.message}")
            y[:, later] = sol.y
        return {"theta": theta, "C0": y[0], "C1": y[1],
                "message": f"raw Eqs. 23-24, solve_ivp {integrator} rtol={rtol:g}"}
