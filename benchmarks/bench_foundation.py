"""Closed forms (points per second) and one moment-ODE solve, against same-process baselines.

Baselines:
* closed forms: Eqs. 30 and 32 exactly as printed, vectorised numpy (no log-space guards,
  overflows for large (N-1)βθ) -- the cost of the overflow-free forms is the ratio;
* moment ODEs: solve_ivp(RK45) on the raw variables (C0, C1) at rtol 1e-8, atol 1e-12 --
  an integration that loses relative accuracy once C1 decays; granmix's log-variable LSODA
  run at rtol 3e-14 is the measured one.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from timing import median_time

import granmix
from granmix.model import MixingModel


def median_wall(fn, repeats=7):
    return median_time(fn, repeats).wall


def printed_eq30_eq32(theta, alpha=10.0, b=0.05, c00=1e-4):
    e = np.exp(b * theta)
    c0 = c00 * b * e / (b + c00 * alpha * (e - 1))
    c1 = (c00 * (e - 1) * alpha / b + 1) ** (-1 / alpha)
    return c0, c1


def raw_moment_solve(m: MixingModel, grid):
    """Baseline: RK45 on the raw (C0, C1) of Eqs. 23 and 27."""
    b, a, nu, lam = m.beta_eff, m.alpha, m.nu, m.lam

    def rhs(t, y):
        c0, c1 = y
        c_nu = c0 if nu == 0 else c1
        c_lam = c0 if lam == 0 else c1
        return [b * c_nu - a * c0 ** 2, -c1 * c_lam]

    return solve_ivp(rhs, (0, grid[-1]), [m.c00, m.c10], method="RK45", rtol=1e-8, atol=1e-12,
                     t_eval=grid)


def main() -> str:
    model = MixingModel(nu=0, lam=0, alpha=10, beta=0.05, daughters=2)
    n = 100_000
    theta = np.linspace(0, 1e4, n)
    t_ours = median_wall(lambda: granmix.solve(model, theta, method="analytic",
                                               second_moment=False))
    t_base = median_wall(lambda: printed_eq30_eq32(theta))
    rows = [f"| closed forms C0, C1 (ν=λ=0), {n} points | {n / t_ours:,.0f} points/s | "
            f"{n / t_base:,.0f} points/s | {t_ours / t_base:.2f} |"]
    grid = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 200)])
    for nu, lam in ((1, 0), (1, 1), (0, 0)):
        m = model.with_(nu=nu, lam=lam)
        t_m = median_wall(lambda m=m: granmix.solve(m, grid, method="moments"))
        t_r = median_wall(lambda m=m: raw_moment_solve(m, grid))
        rows.append(f"| moment ODEs ν={nu}, λ={lam}, θ to 1e4, 201 points | {t_m * 1e3:.1f} ms "
                    f"| {t_r * 1e3:.1f} ms | {t_m / t_r:.2f} |")
    return "\n".join([
        "## Foundation: closed forms and moment ODEs",
        "",
        "Command: `.venv/bin/python benchmarks/run_all.py foundation` (medians of 7).",
        "",
        "| what | granmix | baseline | time ratio granmix/baseline |",
        "|---|---|---|---|",
        *rows,
    ])


if __name__ == "__main__":
    print(main())
