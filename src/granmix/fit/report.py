"""The ranking of the candidates: :class:`FitReport`, its JSON and its terminal table."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .cases import case_label
from .core import BaselineFit, CaseFit
from .data import MeasuredSeries

#: ΔAIC below which two fits cannot be told apart.
DELTA_AIC_INDISTINGUISHABLE = 2.0
#: Largest |ln z_a - ln z_b| at which two cases' predictions count as identical.
IDENTICAL_TOL = 1e-6

NOTE_N_BETA = ("N and beta are not separately identifiable from S, the scale of segregation or "
               "the cluster number: only (N-1) beta enters Eqs. 23-24, reported as beta_eff "
               "(fitted with N = 2)")


@dataclass
class FitReport:
    """Fits of every candidate to one series, ranked by AIC, with the exponential baseline.

    Attributes
    ----------
    series : MeasuredSeries
    cases : list of CaseFit
        In the order given.
    baseline : BaselineFit
    best : CaseFit
        The lowest-AIC case.
    indistinguishable : list of dict
        The other cases with ΔAIC < 2 or identical predictions.
    notes : list of str
        Warnings that concern the whole comparison.
    failed : list of dict
        Candidates that could not be fitted at all (``nu``, ``lam``, ``message``); they are
        left out of the ranking, and the others are still reported.
    """

    series: MeasuredSeries
    cases: list[CaseFit]
    baseline: BaselineFit
    best: CaseFit = field(init=False)
    indistinguishable: list[dict] = field(init=False)
    notes: list[str] = field(default_factory=list)
    failed: list[dict] = field(default_factory=list)

    def __post_init__(self):
        self.best = min(self.cases, key=lambda c: c.criteria.aic)
        self.indistinguishable = []
        b = self.best
        for c in self.cases:
            if c is b:
                continue
            d_aic = c.criteria.aic - b.criteria.aic
            diff = max(float(np.max(np.abs(np.log(np.maximum(c.z[q], 1e-300))
                                           - np.log(np.maximum(b.z[q], 1e-300)))))
                       for q in self.series.quantities)
            identical = diff < IDENTICAL_TOL
            if identical or d_aic < DELTA_AIC_INDISTINGUISHABLE:
                self.indistinguishable.append(
                    {"nu": c.nu, "lam": c.lam, "delta_aic": d_aic,
                     "identical_predictions": identical, "max_log_difference": diff})
        lam1 = [c for c in self.cases if c.lam == 1.0]
        if len(lam1) > 1 and set(self.series.quantities) <= {"S", "intensity"}:
            self.notes.append("for lam = 1, C1 = 1/(1 + theta) whatever nu, alpha, beta and N "
                              "(Eq. 28): S alone cannot tell the cases "
                              f"{', '.join(c.label for c in lam1)} apart; the scale of "
                              "segregation can")
        self.notes.append(NOTE_N_BETA)

    def delta_aic(self, case: CaseFit) -> float:
        return case.criteria.aic - self.best.criteria.aic

    def curves(self, points: int = 200):
        """Smooth fitted curves for a figure: (t, {case label or "baseline": {q: z}}).

        On ``points`` times geometric over the positive measured times; a case whose solver
        fails there is left out.
        """
        from ..errors import GranmixError

        t = self.series.t
        tpos = t[t > 0]
        grid = (np.geomspace(tpos.min(), tpos.max(), points) if tpos.size > 1 and
                tpos.max() > tpos.min() else tpos.copy())
        out = {}
        for c in self.cases:
            try:
                out[c.label] = c.predict_at(grid)
            except (GranmixError, RuntimeError):
                continue
        out["baseline"] = self.baseline.predict_at(grid)
        return grid, out

    # --- JSON ------------------------------------------------------------------------------
    def to_dict(self, *, arrays: bool = True) -> dict:
        """Everything, with the keys of the issue: best, indistinguishable, cases, baseline."""
        s = self.series
        out = {
            "best": {"nu": self.best.nu, "lam": self.best.lam},
            "indistinguishable": self.indistinguishable,
            "cases": [self._case_dict(c, arrays) for c in self.cases],
            "baseline": self._baseline_dict(arrays),
            "data": {"source": s.source, "time_column": s.time_column,
                     "quantities": s.quantities,
                     "columns": {c.quantity: c.column for c in s.channels},
                     "sigma_given": s.has_sigma, "n_times": int(len(s.t)),
                     "n_points": s.n_points, "n_censored": s.n_censored},
            "notes": self.notes,
            "failed": self.failed,
        }
        if arrays:
            out["data"]["t"] = s.t
            out["data"]["measured"] = {c.quantity: c.measured for c in s.channels}
            out["data"]["censored"] = {c.quantity: c.censored.tolist() for c in s.channels}
        return out

    def _case_dict(self, c: CaseFit, arrays: bool) -> dict:
        crit = c.criteria
        names = list(c.params)
        d = {"nu": c.nu, "lam": c.lam, "aic": crit.aic, "bic": crit.bic, "rss": crit.rss,
             "n_points": crit.n_points, "params": {k: v.to_dict() for k, v in c.params.items()},
             "fixed": c.fixed, "delta_aic": self.delta_aic(c), "k": crit.k,
             "residual_sd": crit.residual_sd,
             "residual_sd_by_quantity": crit.residual_sd_by_quantity,
             "n_censored": self.series.n_censored,
             "method": c.method, "not_identifiable": c.not_identifiable,
             "degeneracy": c.degeneracy,
             "correlation": {"names": names,
                             "matrix": [[(None if not math.isfinite(v) else float(v))
                                         for v in row] for row in c.correlation]},
             "tail": c.tail, "warnings": c.warnings, "success": c.success,
             "message": c.message, "nfev": c.nfev, "starts": c.starts,
             "held_points": c.held}
        if arrays:
            d["prediction"] = {q: (1.0 - v if q == "S" else v) for q, v in c.z.items()}
            d["residuals"] = c.residuals
        return d

    def _baseline_dict(self, arrays: bool) -> dict:
        b = self.baseline
        crit = b.criteria
        d = {"formula": b.formula, "aic": crit.aic, "bic": crit.bic, "rss": crit.rss,
             "n_points": crit.n_points, "k": crit.k, "residual_sd": crit.residual_sd,
             "residual_sd_by_quantity": crit.residual_sd_by_quantity,
             "params": {k: v.to_dict() for k, v in b.params.items()},
             "delta_aic": crit.aic - self.best.criteria.aic}
        if arrays:
            d["prediction"] = {q: (1.0 - v if q == "S" else v) for q, v in b.z.items()}
            d["residuals"] = b.residuals
        return d

    # --- terminal ------------------------------------------------------------------------
    def to_text(self) -> str:
        """The ranking as a plain-text table, then warnings and the verdict."""
        s = self.series
        params = ["tau", "alpha", "beta_eff"] + (
            ["c00"] if any("c00" in c.params for c in self.cases) else [])
        head = ["case", "method", "k", "AIC", "dAIC", "BIC", "RSS", "s"] + params + [
            f"tail {q}" for q in s.quantities]
        rows = []
        order = sorted(self.cases, key=lambda c: c.criteria.aic)
        for c in order:
            crit = c.criteria
            row = [c.label, c.method, str(crit.k), _g(crit.aic), _g(self.delta_aic(c), 3),
                   _g(crit.bic), _g(crit.rss, 4), _g(crit.residual_sd, 3)]
            for p in params:
                if p in c.params:
                    row.append(_pm(c.params[p].value, c.params[p].stderr))
                elif p == "c00" and "c00" in c.fixed:
                    row.append(f"{c.fixed['c00']:.3g} fixed")
                else:
                    row.append("-")
            row += [_tail_text(e) for e in c.tail]
            rows.append(row)
        b = self.baseline
        crit = b.criteria
        brow = ["exp", "baseline", str(crit.k), _g(crit.aic),
                _g(crit.aic - self.best.criteria.aic, 3), _g(crit.bic), _g(crit.rss, 4),
                _g(crit.residual_sd, 3)]
        brow += ["; ".join(f"{k} = {_pm(v.value, v.stderr)}" for k, v in b.params.items())]
        brow += [""] * (len(head) - len(brow))
        rows.append(brow)
        widths = [max(len(r[i]) for r in [head] + rows[:-1]) for i in range(len(head))]
        lines = [f"granmix fit: {s.source}: {', '.join(s.quantities)} at {len(s.t)} times "
                 f"({s.n_censored} censored point(s)); "
                 + ("sigma given" if s.has_sigma
                    else "noise of each quantity estimated from the residuals"),
                 "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)),
                 "  ".join("-" * w for w in widths)]
        for r in rows[:-1]:
            lines.append("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip())
        lines.append("  ".join(v.ljust(w) for v, w in zip(brow[:8], widths[:8], strict=True))
                     + "  " + brow[8])
        lines.append("  (s: residual standard deviation of ln z, the relative noise; with sigma, "
                     "sqrt(chi2/dof))")
        lines.append("  (tail: log-log slope d ln z/d ln t of the data over the last decade, "
                     "or its rate 1/t, vs Table 1's law for the case; z = 1 - S for S)")
        lines.append("")
        best = self.best
        lines.append(f"best: nu = {best.nu:g}, lam = {best.lam:g} (lowest AIC)")
        names = list(best.params)
        pairs = [f"{names[i]}-{names[j]} "
                 + (f"{best.correlation[i, j]:+.3f}" if math.isfinite(best.correlation[i, j])
                    else "undetermined")
                 for i in range(len(names)) for j in range(i + 1, len(names))]
        if pairs:
            lines.append("correlations of its estimates: " + ", ".join(pairs))
        if self.indistinguishable:
            parts = []
            for d in self.indistinguishable:
                why = ("identical predictions" if d["identical_predictions"]
                       else f"dAIC = {d['delta_aic']:.2g}")
                parts.append(f"{case_label(d['nu'], d['lam'])} ({why})")
            lines.append("indistinguishable from it: " + ", ".join(parts))
        else:
            others = [self.delta_aic(c) for c in self.cases if c is not best]
            if others:
                lines.append(f"every other case has dAIC >= {min(others):.3g}")
        for c in order:
            for w in c.warnings:
                lines.append(f"warning: case {c.label}: {w}")
        for note in self.notes:
            lines.append(f"note: {note}")
        for f in self.failed:
            lines.append(f"not fitted: case {case_label(f['nu'], f['lam'])}: {f['message']}")
        return "\n".join(lines) + "\n"


def _g(v: float, digits: int = 6) -> str:
    if v is None or not math.isfinite(v):
        return "-inf" if v == -math.inf else ("inf" if v == math.inf else "nan")
    return f"{v:.{digits}g}"


def _pm(value: float, stderr: float) -> str:
    if stderr is None or not math.isfinite(stderr):
        return f"{value:.4g} ± ?"
    return f"{value:.4g} ± {stderr:.2g}"


def _tail_text(e: dict) -> str:
    law = e.get("table1")
    if e.get("data_power") is None and law is None:
        return "n/a"
    if law is not None and law["kind"] == "exp_rate":
        data = e.get("data_rate")
        d = "n/a" if data is None else f"rate {data:.3g}"
        return f"{d} (T1 {law['rate_per_time']:.3g}: {law['text']})"
    data = e.get("data_power")
    d = "n/a" if data is None else f"{data:+.2f}"
    if law is None:
        return f"{d} (no Table 1 law)"
    if law["kind"] == "power":
        return f"{d} (T1 {law['text']})"
    last = e.get("data_last")
    last = "n/a" if last is None else f"{last:.3g}"
    return f"last {last} (T1 -> {law['value']:.3g}: {law['text']})"
