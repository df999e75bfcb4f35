r"""Checks of the discrete candidates on data of the discrete model itself.

:func:`discrete_series` makes the measured series of a lump of :math:`n_0` tracers from the
particle-resolved model (:mod:`granmix.solvers.discrete`, the integer form of Eqs. 3-4 and
9 of McCoy & Madras 2005) on a grid four times finer than the fit's (32 section pivots per
doubling, rtol 1e-8), with the drum noise of :data:`granmix.fit.synthetic.DRUM_NOISE` or
none. :func:`moment_gap` says how far the moment model of the same (ν, λ) is from those
data without noise, in units of the noise: the χ² of its best fit to the noise-free
series. Where that gap is well above the few units of χ² by which noise moves a fit, the
ranking of :func:`ranking_study` should put the discrete case first; where it is not, the
two models do not differ by more than the noise and no ranking can tell them apart.
"""

from __future__ import annotations

import time

import numpy as np

from .data import series_from_arrays
from .finite_batch import TIMES, TRUTH, with_noise
from .synthetic import DRUM_NOISE

#: The reference grid of the generated data (four times the fit's section density).
REFERENCE = {"sections_per_doubling": 32, "rtol": 1e-8}


def discrete_values(nu: float, lam: float, n0: int, t, truth=None, reference=None) -> dict:
    """S and scale (:math:`C^{avg}/C^{avg}_0`) of the discrete model at times ``t``.

    ``reference``: the discrete solver's options (default :data:`REFERENCE`; full mode,
    every integer size, for lumps of 50 or fewer).
    """
    from ..model import MixingModel
    from ..solvers import solve

    truth = dict(TRUTH if truth is None else truth)
    m = MixingModel(alpha=truth["alpha"], beta=truth["beta_eff"], daughters=2, nu=nu,
                    lam=lam, c00=1.0 / n0, c10=1.0)
    opts = dict(REFERENCE if reference is None else reference)
    if reference is None and n0 <= 50:
        opts = {"mode": "full", "rtol": REFERENCE["rtol"]}
    r = solve(m, np.asarray(t, dtype=float) / truth["tau"], method="discrete", **opts)
    if r.theta.size != np.size(t):
        raise RuntimeError(f"the discrete solver stopped early: {r.message}")
    return {"S": np.asarray(r.extra["S_free"]), "scale": np.asarray(r.C1 / r.C0 / n0)}


def discrete_series(nu: float, lam: float, *, n0: int = 400, t=None, quantities=("S", "scale"),
                    seed=None, truth=None, reference=None, noise: dict | None = None,
                    exact: dict | None = None):
    """A series of the discrete model with the σ columns of ``noise`` (default drum noise).

    ``seed=None``: no noise added (the σ are still the series' columns). ``exact``: the
    noise-free values at ``t`` if already solved (:func:`discrete_values`), so that trials
    of one case solve the model once.
    """
    noise = DRUM_NOISE if noise is None else noise
    t = TIMES if t is None else np.asarray(t, dtype=float)
    exact = discrete_values(nu, lam, n0, t, truth, reference) if exact is None else exact
    values, sig = with_noise({q: exact[q] for q in quantities}, noise,
                             None if seed is None else np.random.default_rng([int(seed), 11]))
    return series_from_arrays(t, values, sig, objective="linear",
                              source=f"discrete {nu:g}:{lam:g} n0={n0} seed {seed}")


def moment_gap(nu: float, lam: float, *, n0: int = 400, t=None, quantities=("S", "scale"),
               reference=None) -> dict:
    """χ² of the best moment fit and of the discrete fit to the noise-free discrete data.

    Returns ``{"moments": χ², "discrete": χ², "k": parameters of the moment case}``: the
    moment model differs from the discrete one by more than the noise where its χ² is well
    above its spread under noise (a few units).
    """
    from .finite_batch import fit_both

    s = discrete_series(nu, lam, n0=n0, t=t, quantities=quantities, reference=reference)
    fits = fit_both(s, nu, lam, n0)
    return {m: float(f.gof["chi2"]) for m, f in fits.items()} | {
        "k": len(fits["moments"].params)}


def rank_trial(series, nu: float, lam: float, n0: int) -> dict:
    """One trial of :func:`ranking_study`: ``series`` fitted with the moment and the discrete
    case of (ν, λ) and ranked as ``granmix fit`` ranks them.

    The two cases and the exponential baseline make one
    :class:`~granmix.fit.report.FitReport`: QAIC with the report's own ĉ (that of the
    candidate of lowest AIC, :math:`\\max(1, \\chi^2/\\mathrm{dof})(1+\\rho)/(1-\\rho)`).

    Returns
    -------
    dict
        ``delta_qaic`` (moment minus discrete: > 0 ranks the discrete case ahead),
        ``delta_aic`` (the same in plain AIC), ``c_hat``, ``best`` (the label ranked first,
        the baseline included), ``chi2_dof_discrete`` and ``chi2_dof_moments``.
    """
    from .discrete_case import exponential_baselines
    from .finite_batch import fit_both
    from .report import FitReport

    fits = fit_both(series, nu, lam, n0)
    m, d = fits["moments"], fits["discrete"]
    report = FitReport(series=series, cases=[m, d], baselines=exponential_baselines(series, 0.0))
    return {"delta_qaic": float(report.qaic(m) - report.qaic(d)),
            "delta_aic": float(m.criteria.aic - d.criteria.aic),
            "c_hat": float(report.c_hat), "best": report.best.label,
            "chi2_dof_discrete": float(d.gof["chi2_dof"]),
            "chi2_dof_moments": float(m.gof["chi2_dof"])}


def ranking_study(nu: float, lam: float, *, trials: int = 50, n0: int = 400, t=None,
                  quantities=("S", "scale"), seed: int = 0,
                  progress: bool | None = None, record=None) -> dict:
    """How often noisy discrete data rank the discrete case ahead of the moment case.

    Each trial is :func:`discrete_series` (seed ``seed + k``) fitted with both models of the
    generating (ν, λ) (:func:`~granmix.fit.finite_batch.fit_both`, onset fixed at 0) and
    ranked by :func:`rank_trial` (QAIC at the report's ĉ, as ``granmix fit`` ranks).
    ``record``: a file to which each trial is appended as one JSON line (with its seed and
    CPU seconds). ``progress``: one line per trial on stderr (the running count).

    Returns
    -------
    dict
        ``wins`` (trials with the discrete QAIC lower), ``trials``, ``wins_aic`` (the same by
        plain AIC), ``delta_qaic``, ``delta_aic``, ``c_hat`` and ``chi2_dof_discrete`` (per
        trial), ``cpu_seconds``.
    """
    import json
    import sys

    cpu0 = time.process_time()
    t = TIMES if t is None else np.asarray(t, dtype=float)
    exact = discrete_values(nu, lam, n0, t)  # the same noise-free data in every trial
    rows = []
    for k in range(trials):
        c0 = time.process_time()
        s = discrete_series(nu, lam, n0=n0, t=t, quantities=quantities, seed=seed + k,
                            exact=exact)
        rows.append(rank_trial(s, nu, lam, n0) | {"seed": seed + k,
                                                  "cpu": time.process_time() - c0})
        if record is not None:
            with open(record, "a") as fh:
                fh.write(json.dumps(rows[-1]) + "\n")
        if progress:
            r = rows[-1]
            wins = sum(x["delta_qaic"] > 0 for x in rows)
            print(f"ranking {nu:g}:{lam:g} trial {k + 1}/{trials} (seed {seed + k}): "
                  f"dQAIC {r['delta_qaic']:.4g} (c {r['c_hat']:.3g}), best {r['best']}, "
                  f"discrete chi2/dof {r['chi2_dof_discrete']:.3g}; wins {wins}/{k + 1}; "
                  f"cpu {r['cpu']:.1f} s", file=sys.stderr, flush=True)
    col = {key: [r[key] for r in rows] for key in
           ("delta_qaic", "delta_aic", "c_hat", "chi2_dof_discrete")}
    return {"wins": int(np.sum(np.asarray(col["delta_qaic"]) > 0)), "trials": trials,
            "wins_aic": int(np.sum(np.asarray(col["delta_aic"]) > 0)), **col,
            "cpu_seconds": time.process_time() - cpu0}


#: The grids of :func:`recovery_convergence`: section pivots per doubling above the exact
#: classes (32), each with the stiff integration's rtol, and the reference of the data.
LADDER = ((8, 1e-5), (16, 1e-7), (32, 1e-8), (64, 1e-9))
RECOVERY_REFERENCE = {"sections_per_doubling": 128, "rtol": 1e-10}


def recovery_convergence(nu: float, lam: float, *, n0: int = 400, t=None, ladder=LADDER,
                         reference=None, progress: bool = False) -> dict:
    """Noise-free recovery of the discrete fit against its grid's section density.

    The data (S and scale at 200 times to t = 60, the drum's σ as weights) come from the
    discrete solver on a grid finer than every fit's (:data:`RECOVERY_REFERENCE`); each fit
    of ``ladder`` starts near the truth. If the error is the fit grid's, it falls with the
    density at the grid's order (about 2: the pivots' midpoint rule) and the sequence
    extrapolates to the density that meets a target; the reference's own error is that of
    the next rung, below the last one measured.

    Returns
    -------
    dict
        ``errors`` (density → {parameter: |estimate/truth − 1|}), ``cpu`` (density → CPU s
        of the fit), ``order`` (parameter → observed order log2(e(s)/e(2s)) of the last
        two rungs).
    """
    import sys

    from .discrete_case import fit_discrete_case

    t = np.linspace(0.0, 60.0, 200) if t is None else np.asarray(t, dtype=float)
    s = discrete_series(nu, lam, n0=n0, t=t,
                        reference=RECOVERY_REFERENCE if reference is None else reference)
    start = {k: v * f for (k, v), f in zip(TRUTH.items(), (0.9, 1.2, 0.8), strict=True)}
    errors, cpu = {}, {}
    for sections, rtol in ladder:
        c0 = time.process_time()
        f = fit_discrete_case(s, nu, lam, n0=n0, onset=0.0, start=start,
                              generic_starts=False,
                              options={"sections_per_doubling": sections, "rtol": rtol})
        cpu[sections] = time.process_time() - c0
        errors[sections] = {k: abs(f.params[k].value / v - 1) for k, v in TRUTH.items()}
        if progress:
            print(f"recovery {nu:g}:{lam:g} at {sections} sections per doubling: "
                  + ", ".join(f"{k} {e:.3g}" for k, e in errors[sections].items())
                  + f" ({cpu[sections]:.0f} s CPU)", file=sys.stderr, flush=True)
    d = [sec for sec, _ in ladder]
    order = {k: float(np.log2(errors[d[-2]][k] / errors[d[-1]][k])) if len(d) > 1 and
             errors[d[-1]][k] > 0 else float("nan") for k in TRUTH}
    return {"errors": errors, "cpu": cpu, "order": order}


def main(argv=None) -> int:
    """``python -m granmix.fit.discrete_checks NU:LAM --trials N --seed K --record F``:
    :func:`ranking_study` of one case, each trial appended to F, the gap printed first."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m granmix.fit.discrete_checks")
    p.add_argument("case")
    p.add_argument("--trials", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quantity", default="S,scale")
    p.add_argument("--record", default=None)
    p.add_argument("--gap", action="store_true", help="print moment_gap first")
    p.add_argument("--recovery", action="store_true",
                   help="only the noise-free recovery against the section density")
    args = p.parse_args(argv)
    nu, lam = (float(v) for v in args.case.split(":"))
    if args.recovery:
        r = recovery_convergence(nu, lam, progress=True)
        print(args.case, "errors", r["errors"], "order", r["order"], "cpu", r["cpu"],
              flush=True)
        return 0
    q = tuple(args.quantity.split(","))
    if args.gap:
        print("gap", moment_gap(nu, lam, quantities=q), flush=True)
    r = ranking_study(nu, lam, trials=args.trials, seed=args.seed, quantities=q,
                      progress=True, record=args.record)
    print(args.case, r["wins"], r["trials"], max(r["chi2_dof_discrete"]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
