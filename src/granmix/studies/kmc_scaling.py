r"""How the stochastic simulation approaches the deterministic particle-resolved model.

The mean of an ensemble of finite batches (method ``"kmc"``) differs from the deterministic
particle-resolved model (method ``"discrete"``, ``mode="full"``) by :math:`O(1/\Omega)`, and a
single run's spread falls as :math:`\Omega^{-1/2}` (:mod:`granmix.solvers.kmc`, Notes).
:func:`size_scaling` measures both over growing systems; ``tests/test_kmc_scaling.py`` and
``BENCHMARKS.md`` report the fitted exponents.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model import MixingModel
from ..result import MixingResult
from ..solvers.kmc import KMCSolver


@dataclass
class SizeScaling:
    r"""Bias of the ensemble mean and spread of single runs against a deterministic solution.

    For each system size :math:`\Omega_k` (rows) and grid point (columns), with
    Q = C0 or C1:

    * ``bias[Q]``: :math:`\bar Q - Q_{ref}`, relative to :math:`Q_{ref}`;
    * ``sem[Q]``: its standard error, relative to :math:`Q_{ref}`;
    * ``spread[Q]``: the standard deviation of single runs, relative to :math:`Q_{ref}`.

    The laws are bias ∝ 1/Ω and spread ∝ Ω^{-1/2}; :meth:`exponent` fits them.
    """

    omega: np.ndarray
    runs: np.ndarray
    theta: np.ndarray
    bias: dict
    sem: dict
    spread: dict
    events: np.ndarray

    def exponent(self, kind: str, quantity: str, column: int) -> tuple[float, float]:
        """Least-squares slope of log|kind| against log Ω at one θ, and its standard error.

        ``kind`` is "bias" (weighted by the standard errors; expect -1) or "spread"
        (expect -1/2).
        """
        x = np.log(self.omega)
        if kind == "bias":
            b = self.bias[quantity][:, column]
            y = np.log(np.abs(b))
            w = (np.abs(b) / self.sem[quantity][:, column]) ** 2
        elif kind == "spread":
            y = np.log(self.spread[quantity][:, column])
            w = np.ones_like(x)
        else:
            raise ParameterError(f"kind must be 'bias' or 'spread', got {kind!r}")
        W = np.sum(w)
        xm, ym = np.sum(w * x) / W, np.sum(w * y) / W
        sxx = np.sum(w * (x - xm) ** 2)
        slope = np.sum(w * (x - xm) * (y - ym)) / sxx
        if kind == "bias":
            se = 1.0 / math.sqrt(sxx)  # from the standard errors of the points
        else:
            resid = y - ym - slope * (x - xm)
            dof = max(len(x) - 2, 1)
            se = math.sqrt(np.sum(w * resid ** 2) / dof / sxx)
        return float(slope), float(se)

    def table(self, column: int) -> str:
        """Markdown table of Ω, R, bias·Ω and spread·Ω^{1/2} of C0 and C1 at one θ."""
        th = self.theta[column]
        lines = [f"| Ω | runs | C0 bias·Ω (θ={th:g}) | C1 bias·Ω | C0 spread·√Ω | "
                 "C1 spread·√Ω |", "|---|---|---|---|---|---|"]
        for k, om in enumerate(self.omega):
            cells = [f"{om:.0f}", f"{self.runs[k]}"]
            for q in ("C0", "C1"):
                cells.append(f"{self.bias[q][k, column] * om:+.2f} ± "
                             f"{self.sem[q][k, column] * om:.2f}")
            for q in ("C0", "C1"):
                cells.append(f"{self.spread[q][k, column] * math.sqrt(om):.3f}")
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)


def size_scaling(model: MixingModel, theta, particles, runs, reference: MixingResult, *,
                 seed: int = 0, workers: int | None = None,
                 progress: bool | None = False) -> SizeScaling:
    """Simulate ensembles of growing systems and measure them against ``reference``.

    Parameters
    ----------
    model : MixingModel
    theta : array_like
        The grid; ``reference`` must be on the same grid, with C0, C1 > 0 on it.
    particles : sequence of int
        P of each system (each a multiple of C1_0/C0_0).
    runs : int or sequence of int
        R of each ensemble. The bias is O(1/Ω) and a single run's spread O(Ω^{-1/2}), so
        R must grow like Ω for the standard error to stay below the bias.
    reference : MixingResult
        The deterministic particle-resolved solution (method ``"discrete"``, ``mode="full"``).
    """
    theta = np.asarray(theta, dtype=float)
    if not np.array_equal(theta, reference.theta):
        raise ParameterError("reference must be solved on the same theta grid")
    particles = [int(p) for p in particles]
    runs = [int(runs)] * len(particles) if np.ndim(runs) == 0 else [int(r) for r in runs]
    if len(runs) != len(particles):
        raise ParameterError("give one number of runs per system size")
    refs = {"C0": reference.C0, "C1": reference.C1}
    shape = (len(particles), theta.size)
    bias = {q: np.zeros(shape) for q in refs}
    sem = {q: np.zeros(shape) for q in refs}
    spread = {q: np.zeros(shape) for q in refs}
    omega = np.zeros(len(particles))
    events = np.zeros(len(particles), dtype=np.int64)
    if not all(np.all(v > 0) for v in refs.values()):
        raise ParameterError("reference C0 and C1 must be > 0 on the whole grid")
    for k, (P, R) in enumerate(zip(particles, runs, strict=True)):
        res = KMCSolver().solve(model, theta, particles=P, runs=R, seed=seed + k,
                                workers=workers, trajectories=True, progress=progress)
        omega[k] = res.settings["omega"]
        events[k] = res.counters["events"]
        for q, ref in refs.items():
            mean = res.columns()[q]
            bias[q][k] = mean / ref - 1.0
            sem[q][k] = res.extra[f"{q}_sem"] / ref
            spread[q][k] = res.trajectories[q].std("run", ddof=1).values / ref
    return SizeScaling(omega=omega, runs=np.array(runs), theta=theta, bias=bias, sem=sem,
                       spread=spread, events=events)
