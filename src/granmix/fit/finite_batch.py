r"""Fits to a finite batch: one stochastic run of P tracers as a DEM-like series.

A DEM lump of a few hundred tracers is one realisation of a finite batch, not the mean
field. :func:`kmc_series` makes such a series from one run of the exact stochastic
simulation (``method="kmc"``, :mod:`granmix.solvers.kmc`) of the particle-resolved model
(the integer-size form of Eqs. 3-4 and 9 of McCoy & Madras 2005) at P tracers in one lump
of P particles, and adds the measurement noise of a drum series
(:data:`granmix.fit.synthetic.DRUM_NOISE`: additive Gaussian noise of the ``sigma_*``
columns, AR(1)-correlated in time). The series carries those σ, as the output of
``granmix particles`` does: σ is the measurement's noise floor from random relabellings
(:mod:`granmix.particles.noise`), with no term for the run's own kinetic fluctuations.

The missing term is :mod:`granmix.fit.kinetic`: the variance of the measured quantity over
independent runs of the batch at the fitted parameters, added to σ² in a second fit
(:func:`fit_both` with ``kinetic=True``, the default of the coverage study).

:func:`finite_batch_coverage` fits each such series with the discrete candidate of the
generating (ν, λ) (warm-started from the moment fit, as ``granmix fit`` does) and with the
moment candidate of the same (ν, λ) at :math:`C^{(0)}_0 = 1/P`, both with the same noise
model, and counts how often each 95 % interval holds the generating parameters.
:func:`kinetic_scatter` measures the scatter of S over independent runs at the truth.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..model import MixingModel
from .data import series_from_arrays
from .synthetic import DRUM_NOISE, ar1_noise

#: Generating parameters of the studies (the paper's base rates, τ = 2 time units).
TRUTH = {"tau": 2.0, "alpha": 10.0, "beta_eff": 0.05}
#: Times of the studies: 41 points to t = 60 (θ = 30), the length of the drum's series.
TIMES = np.linspace(0.0, 60.0, 41)


def with_noise(exact: dict, noise: dict, rng) -> tuple[dict, dict]:
    """(values, σ): ``exact`` values per quantity plus the AR(1) noise of ``noise``
    (``{"sigma": {q: σ}, "rho": ρ}``), none where ``rng`` is None; σ as arrays."""
    values, sig = {}, {}
    for q, v in exact.items():
        sig[q] = np.full(v.size, float(noise["sigma"][q]))
        values[q] = v if rng is None else v + sig[q] * ar1_noise(rng, v.size, noise["rho"])
    return values, sig


def _kmc_run(nu: float, lam: float, truth: dict, theta: np.ndarray, particles: int, seed):
    """(C0, C1, S) of one kmc run of ``particles`` tracers in one lump (Eq. 13)."""
    from ..solvers import solve

    model = MixingModel(alpha=truth["alpha"], beta=truth["beta_eff"], daughters=2, nu=nu,
                        lam=lam, c00=1.0 / particles, c10=1.0)
    r = solve(model, theta, method="kmc", particles=particles, runs=1, seed=seed, workers=1,
              progress=False)
    return np.asarray(r.C0), np.asarray(r.C1), np.asarray(r.S)


def kmc_series(nu: float, lam: float, *, seed: int, particles: int = 400, truth=None, t=None,
               quantities=("S",), noise: dict | None = None):
    """One kmc run of ``particles`` tracers as a measured series with drum noise.

    Parameters
    ----------
    nu, lam : float
        The generating mass exponents (Eq. 8).
    seed : int
        Seeds both the run and the added measurement noise.
    particles : int
        P, the tracers, all in one initial lump (C1_0 = 1, C0_0 = 1/P).
    truth : dict, optional
        tau, alpha, beta_eff (default :data:`TRUTH`); t = τθ.
    t : array_like, optional
        Measurement times (default :data:`TIMES`).
    quantities : sequence of str
        ``S`` and/or ``scale`` (C^avg/C^avg_0 = (C1/C0)/P). The times after the run's
        last cluster has dissolved are dropped when ``scale`` is asked for (no clusters,
        no mean size).
    noise : dict, optional
        ``{"sigma": {q: σ}, "rho": ρ}``; default :data:`~granmix.fit.synthetic.DRUM_NOISE`.

    Returns
    -------
    MeasuredSeries
        With the σ columns of the noise model (``objective="linear"``).
    """
    truth = dict(TRUTH if truth is None else truth)
    noise = DRUM_NOISE if noise is None else noise
    t = TIMES if t is None else np.asarray(t, dtype=float)
    C0, C1, S = _kmc_run(nu, lam, truth, t / truth["tau"], particles, seed)
    keep = np.ones(t.size, dtype=bool) if "scale" not in quantities else C0 > 0
    exact = {"S": S, "scale": np.divide(C1, C0, out=np.zeros_like(C1), where=C0 > 0)
             / particles}
    values, sig = with_noise({q: exact[q][keep] for q in quantities}, noise,
                             np.random.default_rng([int(seed), 7]))
    return series_from_arrays(t[keep], values, sig, source=f"kmc {nu:g}:{lam:g} P={particles} "
                              f"seed {seed}", objective="linear")


def fit_both(series, nu: float, lam: float, n0: int, onset=0.0, kinetic: bool = False):
    """The moment and the discrete fit of (ν, λ), the discrete one warm-started from the
    moment fit (as ``granmix fit`` does): ``{"moments": CaseFit, "discrete": CaseFit}``.

    ``kinetic``: the two-stage fit of :mod:`granmix.fit.kinetic`. Both models are fitted
    again to the series whose σ adds the batch's run-to-run scatter, computed at the first
    discrete fit's estimates; the same σ for both models (one noise model of the data).
    The result then has ``"sigma_kin"``, the kinetic term of each quantity.
    """
    from . import fit_case
    from .discrete_case import CandidateSpec, fit_discrete_case, fit_spec, warm_start
    from .kinetic import with_kinetic_noise

    moment_fits: dict = {}
    # with ``kinetic`` the first discrete fit only gives the kinetic term's parameters: its
    # intervals go unchecked (its values are the same either way)
    out = {model: fit_spec(series, CandidateSpec(model, nu, lam), moment_fits, c00=1.0 / n0,
                           lump_size=n0, fit_c00=False, onset=onset, rtol=1e-9,
                           intervals=not kinetic)
           for model in ("moments", "discrete")}
    if kinetic:  # the second stage, each model from its first fit
        total, sd = with_kinetic_noise(series, nu, lam, out["discrete"].values, n0)
        out = {"moments": fit_case(total, nu, lam, c00=1.0 / n0, onset=onset, rtol=1e-9),
               "discrete": fit_discrete_case(total, nu, lam, n0=n0, onset=onset,
                                             start=warm_start(out["discrete"], total, onset),
                                             generic_starts=False),
               "sigma_kin": sd}
    return out


def binomial_p(inside: int, trials: int, level: float = 0.95) -> float:
    """P(X <= inside) for X ~ Binomial(trials, level): the one-sided test of "coverage is
    not below ``level``" (rejected at the 1 % level when below 0.01)."""
    from scipy import stats

    return float(stats.binom.cdf(inside, trials, level))


def coverage_trial(nu: float, lam: float, seed: int, *, particles: int = 400,
                   quantities=("S",), t=None, kinetic: bool = True) -> dict:
    """One trial of :func:`finite_batch_coverage`: per model, each parameter's
    ``[value, lo, hi, identified]`` (an open end is None) and ``chi2_dof``; with
    ``kinetic``, ``sigma_kin_ratio``: per quantity, the median over times of the kinetic
    term over the measurement's σ."""
    s = kmc_series(nu, lam, seed=seed, particles=particles, quantities=quantities, t=t)
    out: dict = {"case": f"{nu:g}:{lam:g}", "seed": int(seed)}
    fits = fit_both(s, nu, lam, particles, kinetic=kinetic)
    if kinetic:
        out["sigma_kin_ratio"] = {c.quantity: float(np.median(
            fits.pop("sigma_kin")[c.quantity] / c.sigma)) for c in s.channels}
    for model, f in fits.items():
        out[model] = {"params": {n: [e.value, e.ci95[0], e.ci95[1], bool(e.identified)]
                                 for n, e in f.params.items()},
                      "chi2_dof": float(f.gof["chi2"]) / max(1, int(f.gof["dof"]))}
    return out


def summarise(records, truth=None) -> dict:
    """Coverage counts of the :func:`coverage_trial` records.

    Per model: ``inside`` and ``identified`` (counts per parameter), ``p_binomial`` (per
    parameter, :func:`binomial_p`) and ``chi2_dof`` (per trial); and ``trials``.
    """
    truth = dict(TRUTH if truth is None else truth)
    out: dict = {"trials": len(records)}
    for model in ("discrete", "moments"):
        rec = {"inside": {}, "identified": {}, "chi2_dof": []}
        for r in records:
            for name, (_, lo, hi, ident) in r[model]["params"].items():
                inside = (lo is None or lo <= truth[name]) and (hi is None or truth[name] <= hi)
                rec["inside"][name] = rec["inside"].get(name, 0) + bool(inside)
                rec["identified"][name] = rec["identified"].get(name, 0) + bool(ident)
            rec["chi2_dof"].append(r[model]["chi2_dof"])
        rec["p_binomial"] = {n: binomial_p(v, len(records)) for n, v in rec["inside"].items()}
        out[model] = rec
    return out


def coverage_table(summary: dict) -> list[str]:
    """The lines of a :func:`summarise` as a table: per model and parameter, the trials
    whose interval holds the truth, the binomial p of "not below 95 %" and how often the
    fit called the parameter identified."""
    n = summary["trials"]
    rows = ["| model | parameter | inside | coverage | binomial p | identified |",
            "|---|---|---|---|---|---|"]
    for model in ("discrete", "moments"):
        rec = summary[model]
        for name, k in rec["inside"].items():
            rows.append(f"| {model} | {name} | {k}/{n} | {k / max(n, 1):.1%} | "
                        f"{rec['p_binomial'][name]:.3g} | {rec['identified'][name]}/{n} |")
    return rows


def read_records(paths) -> list[dict]:
    """The trials of the ``--record`` files ``paths``, in order (a partial run's too)."""
    import json

    out = []
    for path in paths:
        with open(path) as fh:
            out += [json.loads(line) for line in fh if line.strip()]
    return out


def finite_batch_coverage(nu: float, lam: float, *, trials: int = 200, seed: int = 0,
                          particles: int = 400, quantities=("S",), t=None,
                          kinetic: bool = True, progress: bool | None = None,
                          record=None) -> dict:
    """Coverage of the discrete and the moment candidates' 95 % intervals on kmc series.

    Each trial is :func:`kmc_series` (seed ``seed + k``) fitted by :func:`fit_both` with
    the onset fixed at 0 (the truth) (:func:`coverage_trial`), with the kinetic noise term
    of :mod:`granmix.fit.kinetic` unless ``kinetic`` is False. A parameter counts for a
    model where that model's interval holds the truth; it is also reported how often the
    fit called the parameter identified (an interval spanning decades covers almost
    anything). ``record``: a file to which each trial is appended as one JSON line.
    ``progress``: one line per trial on stderr (the running counts).

    Returns
    -------
    dict
        :func:`summarise` of the trials, with ``cpu_seconds``.
    """
    import json
    import sys

    cpu0 = time.process_time()
    records = []
    for k in range(trials):
        records.append(coverage_trial(nu, lam, seed + k, particles=particles,
                                      quantities=quantities, t=t, kinetic=kinetic))
        if record is not None:
            with open(record, "a") as fh:
                fh.write(json.dumps(records[-1]) + "\n")
        if progress:
            now = summarise(records)
            print(f"kmc coverage {nu:g}:{lam:g} trial {k + 1}/{trials} (seed {seed + k}): "
                  + "; ".join(f"{m} " + ", ".join(f"{n} {v}" for n, v in
                                                  now[m]["inside"].items())
                              for m in ("discrete", "moments"))
                  + f"; cpu {time.process_time() - cpu0:.0f} s", file=sys.stderr, flush=True)
    out = summarise(records)
    out["cpu_seconds"] = time.process_time() - cpu0
    return out


def kinetic_scatter(nu: float, lam: float, *, runs: int = 50, particles: int = 400, t=None,
                    seed: int = 1000) -> dict:
    """The scatter of S between independent runs (no measurement noise), against σ_S.

    Returns ``{"t", "sd_S", "mean_S", "sigma_S"}``: the standard deviation and mean over
    ``runs`` runs at each time, and the drum noise's σ_S, which leaves that scatter out.
    """
    t = TIMES if t is None else np.asarray(t, dtype=float)
    S = np.array([_kmc_run(nu, lam, TRUTH, t / TRUTH["tau"], particles, seed + r)[2]
                  for r in range(runs)])
    return {"t": t, "sd_S": S.std(axis=0, ddof=1), "mean_S": S.mean(axis=0),
            "sigma_S": float(DRUM_NOISE["sigma"]["S"]), "runs": runs}


def quantile_band(values, level: float = 0.95) -> tuple[float, float]:
    """The central ``level`` band of ``values`` (for reports)."""
    a = (1.0 - level) / 2.0
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return (math.nan, math.nan)
    return float(np.quantile(v, a)), float(np.quantile(v, 1.0 - a))


def main(argv=None) -> int:
    """``python -m granmix.fit.finite_batch OUT.json [--trials N] [--cases 1:0,0:1]
    [--quantity S,scale]``: run :func:`finite_batch_coverage` per case, writing OUT.json
    after each (the study behind the slow test and the numbers in RELIABILITY notes)."""
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m granmix.fit.finite_batch")
    p.add_argument("out")
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--cases", default="1:0,0:1,0:0,1:1")
    p.add_argument("--quantity", default="S")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", default=None, help="append each trial to this JSON-lines file")
    p.add_argument("--no-kinetic", action="store_true",
                   help="the sigma columns alone, without the batch's kinetic scatter")
    p.add_argument("--from-records", default=None, metavar="F.jsonl[,G.jsonl]",
                   help="run no trial: summarise the trials of these --record files (of one "
                   "case) into OUT.json and print the coverage table")
    args = p.parse_args(argv)
    if args.from_records:
        summary = summarise(read_records(args.from_records.split(",")))
        with open(args.out, "w") as fh:
            json.dump({"records": args.from_records, "truth": TRUTH, "summary": summary}, fh,
                      indent=1)
        print("\n".join(coverage_table(summary)))
        return 0
    results = {}
    for case in args.cases.split(","):
        nu, lam = (float(v) for v in case.split(":"))
        r = finite_batch_coverage(nu, lam, trials=args.trials, seed=args.seed,
                                  quantities=tuple(args.quantity.split(",")), progress=True,
                                  record=args.record, kinetic=not args.no_kinetic)
        results[case] = r
        with open(args.out, "w") as fh:
            json.dump({"quantities": args.quantity, "particles": 400, "truth": TRUTH,
                       "kinetic": not args.no_kinetic,
                       "times": TIMES.tolist(), "results": results}, fh, indent=1)
        print(case, {m: (r[m]["inside"], r[m]["identified"]) for m in ("discrete", "moments")},
              round(r["cpu_seconds"], 1), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
