"""The ranking of the candidates: :class:`FitReport`, its verdict, JSON and terminal table.

Every candidate, the exponential baselines included, stands in one table ranked by QAIC, with
Akaike weights :math:`w_i = e^{-\\Delta_i/2}/\\sum_j e^{-\\Delta_j/2}`. ``best`` is whatever
ranks first, a baseline included; candidates within Δ ≤ 2 of it (or with identical
predictions) are listed as indistinguishable from it.

QAIC (Burnham & Anderson, *Model Selection and Multimodel Inference*, 2002, §2.5) is
:math:`-2\\ln L/\\hat c + 2K`. AIC counts every point as independent evidence; measured
mixing curves have serially correlated noise (a DEM series' lag-1 correlation is 0.3-0.9),
so AIC differences overstate the evidence by about :math:`(1+\\rho)/(1-\\rho)` and pick a
"winner" among curves that the data cannot tell apart. One ĉ serves every candidate: that of
the candidate with the lowest AIC, :math:`\\hat c = \\max(1, \\chi^2/\\mathrm{dof})
(1+\\rho)/(1-\\rho)` with ρ the noise's lag-1 correlation
(:func:`granmix.fit.uncertainty.noise_lag1`; the χ²/dof factor only where sigma is given),
the same variance inflation the standard errors carry. With ĉ = 1 (independent noise that
the best candidate fits) QAIC is AIC. The verdict is one sentence on whether
the best candidate describes the data within their noise
(:func:`granmix.fit.uncertainty.goodness`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .baseline import FORMULA, FORMULA_ONSET
from .core import CaseFit
from .data import MeasuredSeries
from .uncertainty import P_WITHIN_NOISE, RHO_MAX

#: ΔQAIC at or below which two fits cannot be told apart.
DELTA_AIC_INDISTINGUISHABLE = 2.0
#: Largest |z_a - z_b| (relative) at which two candidates' predictions count as identical.
IDENTICAL_TOL = 1e-6
#: Runs-test z below which (too few sign runs) residuals count as systematic.
RUNS_Z_SYSTEMATIC = -2.58

NOTE_N_BETA = ("N and beta are not separately identifiable from S, the scale of segregation or "
               "the cluster number: only (N-1) beta enters Eqs. 23-24, reported as beta_eff "
               "(fitted with N = 2)")


@dataclass
class FitReport:
    """Fits of every candidate to one series, ranked by QAIC together with the baselines.

    Attributes
    ----------
    series : MeasuredSeries
    cases : list of CaseFit
        The rate laws, in the order given.
    baselines : list of CaseFit
        The exponential curve and its delayed form (:mod:`granmix.fit.baseline`).
    ranked : list of CaseFit
        Cases and baselines by increasing QAIC.
    c_hat : float
        The variance inflation ĉ of QAIC (1: QAIC is AIC).
    best : CaseFit
        The first of ``ranked`` (may be a baseline).
    indistinguishable : list of dict
        The others with ΔQAIC ≤ 2 or identical predictions.
    notes : list of str
        Warnings that concern the whole comparison.
    failed : list of dict
        Candidates that could not be fitted at all (``nu``, ``lam``, ``message``).
    """

    series: MeasuredSeries
    cases: list[CaseFit]
    baselines: list[CaseFit]
    notes: list[str] = field(default_factory=list)
    failed: list[dict] = field(default_factory=list)
    #: Warnings for stderr (the CLI prints them), e.g. the paper's c00 used by default.
    user_warnings: list[str] = field(default_factory=list)
    ranked: list[CaseFit] = field(init=False)
    c_hat: float = field(init=False)
    best: CaseFit = field(init=False)
    indistinguishable: list[dict] = field(init=False)

    def __post_init__(self):
        self.c_hat = self._c_hat()
        self.ranked = sorted(self.cases + self.baselines, key=self.qaic)
        self.best = self.ranked[0]
        d = np.array([self.delta_aic(c) for c in self.ranked])
        w = np.exp(-0.5 * d)
        for c, wi in zip(self.ranked, w / w.sum(), strict=True):
            c.aic_weight = float(wi)
        self.indistinguishable = [self._tie(c) for c in self.ranked[1:]]
        self.indistinguishable = [t for t in self.indistinguishable if t is not None]
        lam1 = [c for c in self.cases if c.lam == 1.0 and c.model_kind == "moments"]
        if len(lam1) > 1 and set(self.series.quantities) <= {"S", "intensity"}:
            self.notes.append("for lam = 1, C1 = 1/(1 + theta) whatever nu, alpha, beta and N "
                              "(Eq. 28): S alone cannot tell the cases "
                              f"{', '.join(c.label for c in lam1)} apart; the scale of "
                              "segregation can")
        self.notes.append(NOTE_N_BETA)

    def _tie(self, c: CaseFit) -> dict | None:
        b = self.best
        d_aic = self.delta_aic(c)
        diff = max(float(np.max(np.abs(c.z[q] - b.z[q]) / np.maximum(np.abs(b.z[q]), 1e-300)))
                   for q in self.series.quantities)
        identical = diff < IDENTICAL_TOL
        if not (identical or d_aic <= DELTA_AIC_INDISTINGUISHABLE):
            return None
        return {"nu": c.nu, "lam": c.lam, "label": c.label, "model": c.model_kind,
                "delta_aic": d_aic, "identical_predictions": identical,
                "max_relative_difference": diff}

    @property
    def baseline(self) -> CaseFit:
        """The plain exponential curve."""
        return self.baselines[0]

    def _c_hat(self) -> float:
        """ĉ of the candidate with the lowest AIC (see the module docstring)."""
        ref = min(self.cases + self.baselines, key=lambda c: c.criteria.aic)
        g = ref.gof
        rho = min(max(float(g.get("rho_noise", g["lag1"])), 0.0), RHO_MAX)
        base = max(1.0, float(g["chi2_dof"])) if self.series.has_sigma else 1.0
        c_hat = base * (1 + rho) / (1 - rho)
        return c_hat if math.isfinite(c_hat) else 1.0

    def qaic(self, case: CaseFit) -> float:
        """The candidate's QAIC at the report's ĉ."""
        return case.criteria.qaic(self.c_hat)

    def delta_aic(self, case: CaseFit) -> float:
        """ΔQAIC to the best candidate (ΔAIC where ĉ = 1)."""
        return self.qaic(case) - self.qaic(self.best)

    # --- the verdict ------------------------------------------------------------------------
    @property
    def within_noise(self) -> bool | None:
        return self.best.gof.get("within_noise")

    def _correlated(self, c: CaseFit) -> bool:
        n = len(self.series.t)
        return (c.gof["lag1"] > 2.0 / math.sqrt(n)) or (c.gof["runs_z"] < RUNS_Z_SYSTEMATIC)

    @property
    def verdict(self) -> str:
        """One sentence: does the best candidate describe the data within their noise?"""
        b = self.best
        g = b.gof
        what = f"the best case {b.label}" if not b.is_baseline else (
            f"the best candidate, the exponential curve {b.label},")
        if g.get("within_noise") is None:
            return (f"{what} cannot be tested against the noise, which was estimated from the "
                    "residuals (chi2/dof = 1 by construction); give sigma columns (granmix "
                    "particles writes them)")
        p = g["p_value"]
        p_text = "p < 1e-6" if p < 1e-6 else f"p = {p:.2g}"
        stats_text = f"chi2/dof = {g['chi2_dof']:.3g}, {p_text}"
        if self._correlated(b):
            stats_text += (f"; residuals correlated: lag-1 {g['lag1']:.2f}, runs z "
                           f"{g['runs_z']:.1f}")
        if g["within_noise"]:
            return f"{what} describes the data within its noise ({stats_text})" + (
                self._noise_too_large(g))
        others = [c for c in self.ranked[1:] if c.gof.get("within_noise")]
        tail = ("; no candidate does" if not others else
                f"; {', '.join(c.label for c in others)} would, at a higher QAIC")
        return f"{what} does not describe the data within its noise ({stats_text}){tail}"

    @staticmethod
    def _noise_too_large(g: dict) -> str:
        """The verdict's warning where χ² is far below its dof (lower-tail p small)."""
        p_low = g.get("p_value_low")
        if p_low is None or p_low >= P_WITHIN_NOISE:
            return ""
        p_text = "p < 1e-6" if p_low < 1e-6 else f"p = {p_low:.2g}"
        return ("; but the noise columns look too large: the residuals are smaller than "
                f"sigma allows (lower-tail {p_text}), so the chi2 test and the intervals "
                "are conservative (sigma from random relabellings overstates the noise "
                "of a partly mixed state)")

    def curves(self, points: int = 200):
        """Smooth fitted curves for a figure: (t, {label: {q: z}}), "baseline" for exp.

        On ``points`` times geometric over the positive measured times; a candidate whose
        solver fails there is left out.
        """
        from ..errors import GranmixError

        t = self.series.t
        tpos = t[t > 0]
        grid = (np.geomspace(tpos.min(), tpos.max(), points) if tpos.size > 1 and
                tpos.max() > tpos.min() else tpos.copy())
        out = {}
        for c in self.cases + self.baselines:
            try:
                out[c.label] = c.predict_at(grid)
            except (GranmixError, RuntimeError):
                continue
        out["baseline"] = out[self.baseline.label]
        return grid, out

    # --- JSON ------------------------------------------------------------------------------
    def to_dict(self, *, arrays: bool = True) -> dict:
        """Everything: best, verdict, within_noise, onset, indistinguishable, cases, baseline."""
        s = self.series
        b = self.best
        plain, *delayed = self.baselines
        base = self._case_dict(plain, arrays)
        base["formula"] = FORMULA
        if delayed:
            base["delayed"] = dict(self._case_dict(delayed[0], arrays), formula=FORMULA_ONSET)
        onset = b.onset
        out = {
            "best": {"nu": b.nu, "lam": b.lam, "label": b.label, "model": b.model_kind},
            "verdict": self.verdict,
            "within_noise": self.within_noise,
            "onset": (None if onset is None else {"value": onset.value,
                                                  "stderr": onset.stderr,
                                                  "ci95": list(onset.ci95)}),
            "indistinguishable": self.indistinguishable,
            "ranking_criterion": "QAIC" if self.c_hat > 1.0 else "AIC",
            "c_hat": self.c_hat,
            "ranking": [{"label": c.label, "model": c.model_kind, "aic": c.criteria.aic,
                         "qaic": self.qaic(c), "delta_aic": self.delta_aic(c),
                         "aic_weight": c.aic_weight}
                        for c in self.ranked],
            "cases": [self._case_dict(c, arrays) for c in self.cases],
            "baseline": base,
            "data": {"source": s.source, "time_column": s.time_column,
                     "quantities": s.quantities,
                     "columns": {c.quantity: c.column for c in s.channels},
                     "objective": s.objective, "sigma_given": s.has_sigma,
                     "sigma_source": s.sigma_source, "metadata": s.metadata,
                     "n_times": int(len(s.t)), "n_points": s.n_points,
                     "n_censored": s.n_censored},
            "notes": self.notes,
            "failed": self.failed,
        }
        if arrays:
            out["data"]["t"] = s.t
            out["data"]["measured"] = {c.quantity: c.measured for c in s.channels}
            out["data"]["censored"] = {c.quantity: s.censored_mask(c).tolist()
                                       for c in s.channels}
        return out

    def _case_dict(self, c: CaseFit, arrays: bool) -> dict:
        crit = c.criteria
        names = list(c.params)
        g = c.gof
        d = {"nu": c.nu, "lam": c.lam, "label": c.label, "model": c.model_kind,
             "aic": crit.aic, "qaic": self.qaic(c), "bic": crit.bic, "rss": crit.rss,
             "n_points": crit.n_points, "params": {k: v.to_dict() for k, v in c.params.items()},
             "fixed": c.fixed, "delta_aic": self.delta_aic(c), "aic_weight": c.aic_weight,
             "k": crit.k, "chi2": g["chi2"], "dof": g["dof"], "chi2_dof": g["chi2_dof"],
             "p_value": g["p_value"], "p_value_low": g.get("p_value_low"),
             "lag1": g["lag1"], "rho_noise": g.get("rho_noise", g["lag1"]),
             "runs_z": g["runs_z"],
             "within_noise": g["within_noise"], "covariance_scale": g["s2"],
             "residual_sd": crit.residual_sd,
             "residual_sd_by_quantity": crit.residual_sd_by_quantity,
             "n_censored": self.series.n_censored,
             "method": c.method, "solver_options": c.solver_options,
             "not_identifiable": c.not_identifiable,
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

    # --- terminal ------------------------------------------------------------------------
    def to_text(self) -> str:
        """The ranking as a plain-text table, then the verdict, warnings and notes."""
        s = self.series
        params = ["tau", "alpha", "beta_eff"] + (
            ["c00"] if any("c00" in c.params for c in self.cases) else []) + (
            ["t0"] if any("t0" in c.params for c in self.ranked) else [])
        head = ["case", "method", "k", "QAIC", "dQAIC", "weight", "chi2/dof", "p", "lag1",
                "runs z"] + params + [f"tail {q}" for q in s.quantities]
        rows = [self._row(c, params) for c in self.ranked]
        widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(head))]
        noise = (("sigma given" if s.sigma_source in (None, "given") else
                  f"sigma from {s.sigma_source}") if s.has_sigma
                 else "noise of each quantity estimated from the residuals (no sigma given)")
        lines = [f"granmix fit: {s.source}: {', '.join(s.quantities)} at {len(s.t)} times; "
                 f"{s.objective} objective; {noise}"
                 + (f"; {s.n_censored} censored point(s)" if s.objective == "log" else ""),
                 "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)),
                 "  ".join("-" * w for w in widths)]
        for r in rows:
            lines.append("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip())
        lines.append("  (parameters: value ± standard error [95 % interval]; '?' not "
                     "determined, 'open' an interval end the data do not reach)")
        lines.append(f"  (ranked by QAIC = -2 ln L/c + 2k with c = {self.c_hat:.3g}, the "
                     "variance inflation of the lowest-AIC candidate's noise correlation"
                     + (" and chi2/dof" if s.has_sigma else "") + "; QAIC = AIC at c = 1)")
        lines.append("  (tail: log-log slope d ln z/d ln t of the data above the noise over "
                     "the last decade, or its rate 1/t, vs Table 1's law; z = 1 - S for S)")
        lines.append("")
        lines += self._summary_lines()
        return "\n".join(lines) + "\n"

    def _row(self, c: CaseFit, params) -> list[str]:
        g = c.gof
        p = g["p_value"]
        row = [c.label, c.method, str(c.criteria.k), _g(self.qaic(c)),
               _g(self.delta_aic(c), 3), f"{c.aic_weight:.3f}", _g(g["chi2_dof"], 3),
               "-" if p is None else ("<1e-6" if p < 1e-6 else f"{p:.2g}"),
               f"{g['lag1']:+.2f}", f"{g['runs_z']:+.1f}"]
        for name in params:
            if name in c.params:
                row.append(_pm(c.params[name]))
            elif name in c.fixed and name in ("c00", "t0"):
                row.append(f"{c.fixed[name]:.3g} fixed")
            else:
                row.append("-")
        if c.is_baseline:
            row += ["; ".join(f"{k} = {_pm(v)}" for k, v in c.params.items() if k != "t0")]
            row += [""] * (len(self.series.quantities) - 1)
        else:
            row += [_tail_text(e) for e in c.tail]
        return row

    def _summary_lines(self) -> list[str]:
        best = self.best
        kind = "an exponential curve" if best.is_baseline else "lowest QAIC"
        lines = [f"best: {best.label} ({kind}, weight {best.aic_weight:.2f})",
                 f"verdict: {self.verdict}"]
        names = list(best.params)
        pairs = [f"{names[i]}-{names[j]} "
                 + (f"{best.correlation[i, j]:+.3f}" if math.isfinite(best.correlation[i, j])
                    else "undetermined")
                 for i in range(len(names)) for j in range(i + 1, len(names))]
        if pairs and not best.is_baseline:
            lines.append("correlations of its estimates: " + ", ".join(pairs))
        if self.indistinguishable:
            parts = [f"{d['label']} (" + ("identical predictions" if d["identical_predictions"]
                                          else f"dQAIC = {d['delta_aic']:.2g}") + ")"
                     for d in self.indistinguishable]
            lines.append("indistinguishable from it (dQAIC <= 2): " + ", ".join(parts))
        elif len(self.ranked) > 1:
            lines.append(f"every other candidate has dQAIC >= {self.delta_aic(self.ranked[1]):.3g}")
        for c in self.ranked:
            lines += [f"warning: {c.label}: {w}" for w in c.warnings]
        lines += [f"note: {note}" for note in self.notes]
        lines += [f"not fitted: case {f['nu']:g}:{f['lam']:g}: {f['message']}"
                  for f in self.failed]
        return lines


def _g(v: float, digits: int = 6) -> str:
    if v is None or not math.isfinite(v):
        return "-inf" if v == -math.inf else ("inf" if v == math.inf else "nan")
    return f"{v:.{digits}g}"


def _pm(e) -> str:
    lo, hi = e.ci95
    ci = f" [{'open' if lo is None else f'{lo:.3g}'}, {'open' if hi is None else f'{hi:.3g}'}]"
    if e.stderr is None or not math.isfinite(e.stderr):
        return f"{e.value:.4g} ± ?{ci}"
    return f"{e.value:.4g} ± {e.stderr:.2g}{ci}"


def _tail_text(e: dict) -> str:
    law = e.get("table1")
    if e.get("note"):
        return "below noise"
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
