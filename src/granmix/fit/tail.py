r"""The tail check: long-time slopes of the data and of a fit against Table 1.

Only data above the noise floor enter: with a σ, the points where z > 3σ (z = 1 − S for S);
with estimated noise, z above three times the estimated noise level; with the log objective,
the uncensored points. On the last decade of those times (:func:`tail_window`) the log-log
slope :math:`d\ln z/d\ln t` and the exponential rate :math:`-d\ln z/dt` are measured
(:func:`granmix.metrics.local_slope`, :func:`granmix.metrics.exponential_rate`) and set
beside Table 1's law for the case with the fitted parameters. Where too few points lie above
the floor, the entry says so instead of giving a slope. With an onset, times are counted
from it.
"""

from __future__ import annotations

import numpy as np

from .. import metrics
from ..errors import ParameterError
from .cases import is_integer_case
from .data import MeasuredSeries

#: Table 1's names of the fitted quantities.
TABLE1_NAME = {"S": "C1", "intensity": "C1", "scale": "Cavg_norm", "clusters": "C0"}
#: Least points above the noise floor for a tail slope.
MIN_TAIL_POINTS = 4


def tail_window(t: np.ndarray) -> tuple[float, float] | None:
    """The last decade of positive times, or the last half of them if they span less."""
    tpos = np.unique(t[t > 0])
    if tpos.size < 3:
        return None
    hi = float(tpos[-1])
    lo = hi / 10.0
    if np.count_nonzero(tpos >= lo) < MIN_TAIL_POINTS:
        lo = float(tpos[tpos.size // 2])
    return lo, hi


def _measure(t, z, lo, hi):
    try:
        return (metrics.local_slope(t, z, lo, hi), metrics.exponential_rate(t, z, lo, hi))
    except ParameterError:
        return None, None


def _above_floor(series: MeasuredSeries, ch, noise_sd) -> np.ndarray:
    floor = ch.noise_floor(series.objective, noise_sd)
    return (ch.z > floor) & ~series.censored_mask(ch)


def tail_comparison(series: MeasuredSeries, fit=None, noise_sd: dict | None = None
                    ) -> list[dict]:
    """One entry per quantity: window, data and model slopes, Table 1's law (see module)."""
    out = []
    t0 = fit.values.get("t0", 0.0) if fit is not None else 0.0
    te = np.maximum(series.t - t0, 0.0)
    for ch in series.channels:
        keep = _above_floor(series, ch, (noise_sd or {}).get(ch.quantity))
        window = tail_window(te[keep]) if np.count_nonzero(keep) >= MIN_TAIL_POINTS else None
        entry = {"quantity": ch.quantity, "window": list(window) if window else None,
                 "points_above_noise": int(np.count_nonzero(keep))}
        if window is None:
            entry["note"] = ("too few points above the noise floor for a tail slope "
                             f"({entry['points_above_noise']} of {len(te)})")
        else:
            entry["data_power"], entry["data_rate"] = _measure(te[keep], ch.z[keep], *window)
            if fit is not None:
                entry["model_power"], entry["model_rate"] = _measure(te, fit.z[ch.quantity],
                                                                     *window)
        if fit is not None and fit.nu is not None and is_integer_case(fit.nu, fit.lam):
            _table1_entry(entry, fit, ch, te, keep, window)
        out.append(entry)
    return out


def _table1_entry(entry, fit, ch, te, keep, window):
    law = metrics.table1(fit.nu, fit.lam, fit.model())[TABLE1_NAME[ch.quantity]]
    entry["table1"] = {"kind": law.kind, "value": law.value, "text": law.text}
    if law.kind == "exp_rate":
        entry["table1"]["rate_per_time"] = law.value / fit.values["tau"]
    if law.kind == "limit" and window is not None:
        lo, hi = window
        sel = keep & (te >= lo) & (te <= hi)
        entry["data_last"] = float(np.mean(ch.z[sel][-3:])) if np.any(sel) else None
