r"""Data-driven starting points of a case's fit.

For each point of a coarse (α, (N−1)β) grid the model is solved once on a wide θ grid, and
the data are compared with it for 61 values of τ (and a few onsets :math:`t_0`) by
interpolation in :math:`\ln\theta`, with no further solves. The best few grid points start
short local fits (:mod:`granmix.fit.core`).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..errors import GranmixError, ParameterError
from .cases import case_label

#: Bounds of the fitted parameters (tau relative to the last measured time).
BOUNDS = {"tau": (1e-8, 1e8), "alpha": (1e-8, 1e6), "beta_eff": (1e-10, 1e6),
          "c00": (1e-12, 1.0)}
#: Bounds of the exponential baselines' z0 and rate k (k relative to 1/last time).
BASELINE_BOUNDS = {"z0": (1e-12, 1e3), "k": (1e-8, 1e8)}
#: The onset t0 lies in [0, ONSET_MAX * last time].
ONSET_MAX = 0.5
#: Onsets tried by the scan, as fractions of the last time.
ONSET_GRID = (0.0, 0.04, 0.1, 0.2, 0.35)
#: Coarse grids of the starting-point scan.
ALPHA_GRID = (0.01, 0.1, 1.0, 10.0, 100.0)
BETA_GRID = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
#: Coarser grids where each solve integrates ODEs (moments: 4 x 4; qmom: 3 x 3).
SCAN_GRIDS = {"analytic": (ALPHA_GRID, BETA_GRID),
              "moments": ((0.03, 0.3, 3.0, 30.0), (3e-4, 3e-3, 3e-2, 3e-1)),
              "qmom": ((0.1, 1.0, 10.0), (1e-3, 1e-2, 1e-1))}
#: θ grid of the starting-point scan.
SCAN_THETA = np.concatenate([[0.0], np.geomspace(1e-4, 1e6, 241)])


def bounds(free, t_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of x (ln p; t0 itself) for the free parameters."""
    lo, hi = [], []
    for n in free:
        if n == "t0":
            lo.append(0.0)
            hi.append(ONSET_MAX * t_max)
            continue
        a, b = BASELINE_BOUNDS[n.partition(":")[0]] if ":" in n else BOUNDS[n]
        if n.startswith("k:"):
            a, b = a / t_max, b / t_max
        if n == "tau":
            a, b = a * t_max, b * t_max
        lo.append(math.log(a))
        hi.append(math.log(b))
    return np.array(lo), np.array(hi)


def _tau_grid(t: np.ndarray) -> np.ndarray:
    tpos = t[t > 0]
    if tpos.size == 0:
        raise ParameterError("all times are 0; nothing to fit")
    tau_lo = max(tpos.max() / SCAN_THETA[-1], BOUNDS["tau"][0] * tpos.max() * 10)
    tau_hi = min(tpos.min() / SCAN_THETA[1], BOUNDS["tau"][1] * tpos.max() / 10)
    return np.geomspace(tau_lo, max(tau_hi, tau_lo * 10), 61)


def _scan_costs(series, logz: dict, taus, onsets) -> list[tuple[float, float, float]]:
    """(cost, tau, t0) of the interpolated model for every τ and onset."""
    log_theta = np.log(SCAN_THETA[1:])
    t = series.t
    out = []
    for t0 in onsets:
        te = np.maximum(t - t0, 0.0)
        th = te[None, :] / taus[:, None]
        pos = th > 0
        lth = np.log(np.where(pos, th, 1.0))
        z = {q: np.where(pos, np.exp(np.interp(lth, log_theta, lz[1:])), math.exp(lz[0]))
             for q, lz in logz.items()}
        for i, tau in enumerate(taus):
            r = _scan_residuals(series, {q: v[i] for q, v in z.items()})
            if np.all(np.isfinite(r)):
                out.append((float(r @ r), float(tau), float(t0)))
    return out


#: Smallest σ of the linear objective's scan: below it the interpolation error of the scan
#: (about 1e-3 of z) would rank the starts instead of the data.
SCAN_SIGMA_FLOOR = 0.01


def _scan_residuals(series, z: dict) -> np.ndarray:
    if series.objective == "log":
        return series.residuals(z)
    return np.concatenate([(z[c.quantity] - c.z) / np.maximum(c.lin_sigma, SCAN_SIGMA_FLOOR)
                           for c in series.channels])


_SCAN_FAILURES = (GranmixError, RuntimeError, FloatingPointError, ValueError, Warning)


def _scan_predictions(nu, lam, method, values_list, quantities, options) -> list:
    """The model of each grid point on :data:`SCAN_THETA` (None where its solver fails):
    one :func:`~granmix.fit.cases.predict_batch` call (the compiled moment integrator of
    :func:`granmix.solve_batch` for ν = 1), each point alone if that fails."""
    from .cases import predict, predict_batch

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return predict_batch(nu, lam, values_list, [SCAN_THETA] * len(values_list),
                                 quantities, method, options)
        except _SCAN_FAILURES:
            pass
        out = []
        for vals in values_list:
            try:
                out.append(predict(nu, lam, vals, SCAN_THETA, quantities, method, options))
            except _SCAN_FAILURES:
                out.append(None)
        return out


def scan_starts(obj, start_values: dict, n_best: int, scan_options: dict,
                grid: tuple = (ALPHA_GRID, BETA_GRID)) -> list[np.ndarray]:
    """Starting vectors x for the case of ``obj``: best first, at most ``n_best``."""
    series, cand = obj.series, obj.candidate
    nu, lam, method = cand.extra["nu"], cand.extra["lam"], cand.extra["method"]
    try:
        taus = _tau_grid(series.t)
    except ParameterError:
        raise ParameterError(f"{series.source}: all times are 0; nothing to fit") from None
    onsets = [f * float(series.t.max()) for f in ONSET_GRID] if "t0" in cand.free else [
        start_values.get("t0", 0.0)]
    alphas = grid[0] if "alpha" in cand.free else (start_values["alpha"],)
    betas = grid[1] if "beta_eff" in cand.free else (start_values["beta_eff"],)
    grid_points = [(a, b) for a in alphas for b in betas]
    preds = _scan_predictions(nu, lam, method, [dict(start_values, alpha=a, beta_eff=b,
                                                     tau=1.0) for a, b in grid_points],
                              series.quantities, scan_options)
    candidates = []
    for (a, b), pred in zip(grid_points, preds, strict=True):
        if pred is None:
            continue
        logz = {q: np.log(np.maximum(v, 1e-300)) for q, v in pred.z.items()}
        candidates += [(c, a, b, tau, t0) for c, tau, t0 in
                       _scan_costs(series, logz, taus, onsets)]
    if not candidates:
        from .core import CaseFitError

        raise CaseFitError(f"case {case_label(nu, lam)}: the solver failed at every "
                           "starting point of the scan")
    candidates.sort(key=lambda c: c[0])
    starts, seen = [], set()
    for _, a, b, tau, t0 in candidates:
        if (a, b) in seen:
            continue
        seen.add((a, b))
        v = dict(start_values, alpha=a, beta_eff=b, tau=tau, t0=t0)
        starts.append(cand.to_x(v))
        if len(starts) >= n_best:
            break
    return starts
