r"""Fit the model to measured mixing curves, and tell which rate law fits.

McCoy & Madras (2005) propose fitting experimental mixing curves to determine the rate
coefficients, and using the long-time behaviour (Table 1) to tell the mass dependence of the
rates apart. :func:`fit` does both: for each candidate (ν, λ) it fits the time scale τ
(:math:`t = \tau\theta`, Eq. 22), α and :math:`(N-1)\beta` (and optionally
:math:`C^{(0)}_0`) to one or more measured quantities, ranks the candidates by AIC and BIC
against each other and against the exponential mixing curve
:math:`M(t) = 1 - (1 - M_0)e^{-kt}`, reports standard errors, correlations and what the data
cannot identify, and compares the tail slope of the data with Table 1.

>>> from granmix import fit as gf                                         # doctest: +SKIP
>>> series = gf.read_series("curve.csv", "S,scale")                      # doctest: +SKIP
>>> report = gf.fit(series, c00=1e-3)                                    # doctest: +SKIP
>>> print(report.to_text())                                              # doctest: +SKIP

Notes
-----
* :math:`C^{(1)}_0 = 1`: the lump is all tracer, and S = 1 − C^{(1)}.
* Only :math:`(N-1)\beta` enters Eqs. 23-24: N and β are not separately identifiable from S,
  the scale of segregation or the cluster number. The fit uses N = 2 and reports
  ``beta_eff`` = (N−1)β.
* Predictions come from :func:`granmix.solve`: the closed forms (ν = 0), the moment ODEs
  (ν = 1) or QMOM (fractional ν, λ). Where a solver stops early (QMOM past the horizon where
  clusters fall below one particle), later points are predicted as the last computed value
  (a flat tail the data penalise), with a warning; they are not dropped, so that every case
  is ranked on the same points.
* The default objective is a Gaussian likelihood in each quantity's own space with its σ
  (``sigma_*`` columns, found automatically in the output of ``granmix particles``), or
  with a noise level per quantity estimated from the residuals (said in the report).
  ``objective="log"`` keeps the earlier log-space fit, where censored points (S above 1,
  intensities at or below zero or below 2σ) are upper limits: see :mod:`granmix.fit.data`.
* Every fit reports χ², dof, its p-value, the residuals' lag-1 autocorrelation and a runs
  test; standard errors are scaled by max(1, χ²/dof) and by the residual correlation, and
  95 % intervals come from the profile likelihood for τ and the onset
  (:mod:`granmix.fit.uncertainty`).
* The onset :math:`t_0` (``onset="fit"``) delays the start of the model:
  :math:`t = t_0 + \tau\theta`.
"""

from __future__ import annotations

import os

from ..errors import ParameterError
from ..model import check_real
from .baseline import BaselineFit, fit_baseline
from .cases import DEFAULT_CASES, DEGENERACIES, parse_cases, predict, qmom_available
from .core import CaseFit, CaseFitError, Estimate, fit_case
from .data import OBJECTIVES, QUANTITIES, MeasuredSeries, read_series, series_from_arrays
from .report import FitReport
from .tail import tail_comparison

#: The methods whose options ``--option`` may set: the moment cases' and the discrete
#: candidates' (:data:`~granmix.fit.discrete_case.FIT_OPTIONS`).
OPTION_METHODS = ("analytic", "moments", "qmom", "discrete")
#: C0_0 used when neither c00 nor lump_size is given (the paper's 1e-4).
DEFAULT_C00 = 1e-4


def initial_cluster_number(c00: float | None = None, lump_size: float | None = None) -> float:
    """:math:`C^{(0)}_0` from ``c00`` or from the lump size (one over its tracer particles)."""
    if c00 is not None and lump_size is not None:
        raise ParameterError("give --c00 or --lump-size, not both")
    if lump_size is not None:
        n = check_real("lump-size", lump_size, minimum=1.0)
        return 1.0 / n
    if c00 is None:
        return DEFAULT_C00
    c = check_real("c00", c00, minimum=0.0, strict=True)
    if c > 1:
        raise ParameterError(f"c00 = {c:g} > 1 means lumps of less than one particle")
    return c


def parse_onset(onset) -> str | float:
    """``"fit"``, or a delay in the unit of t (>= 0): ``--onset fit|0|SECONDS``."""
    if isinstance(onset, str):
        text = onset.strip().lower()
        if text == "fit":
            return "fit"
        try:
            onset = float(text)
        except ValueError:
            raise ParameterError(f"--onset takes fit, 0 or a time >= 0, got {onset!r}") from None
    return check_real("onset", 0.0 if onset is None else onset, minimum=0.0)


def default_onset(series: MeasuredSeries) -> str | float:
    """``"fit"`` for a series of ``granmix particles`` (it has metadata), else 0."""
    return "fit" if series.metadata else 0.0


def default_candidates(series: MeasuredSeries) -> list:
    """Table 1's four integer cases; of both models for a series of ``granmix particles``."""
    from .discrete_case import CandidateSpec

    models = ("moments", "discrete") if series.metadata else ("moments",)
    return [CandidateSpec(m, nu, lam) for m in models for nu, lam in DEFAULT_CASES]


def fit(series: MeasuredSeries, cases=None, *, c00: float | None = None,
        lump_size: float | None = None, fit_c00: bool = False, onset=None,
        rtol: float = 1e-9, n_starts: int | None = None,
        progress: bool | None = None, options: dict | None = None) -> FitReport:
    r"""Fit each candidate (ν, λ) to ``series`` and rank them.

    Parameters
    ----------
    series : MeasuredSeries
        From :func:`read_series` or :func:`series_from_arrays`.
    cases : sequence of (nu, lam) or str, optional
        Candidates, e.g. ``"0:0,0:1,d1:0,d0.5:0.667"``: a bare or ``m``-prefixed pair is
        the moment model (fractional exponents use the QMOM solver), ``d`` the discrete
        integer-size model at the data's lump (:mod:`granmix.fit.discrete_case`). Default
        (None): :func:`default_candidates`.
    c00 : float, optional
        :math:`C^{(0)}_0`, one over the tracer particles in the initial lump (Eq. 25);
        fixed unless ``fit_c00``, then the starting value. Default 1e-4.
    lump_size : float, optional
        Tracer particles in the initial lump; sets c00 = 1/lump_size.
    fit_c00 : bool
        Fit :math:`C^{(0)}_0` too (see :data:`granmix.fit.cases.DEGENERACIES`).
    onset : "fit", float or None
        The delay :math:`t_0` before mixing starts, :math:`t = t_0 + \tau\theta`:
        ``"fit"``, a fixed time, or 0. Default (None): :func:`default_onset`.
    rtol : float
        Tolerance of the moment ODEs / QMOM during the fit.
    n_starts : int, optional
        Probe fits per case, from the best starting points of a grid scan (default 3 for
        the closed forms, 2 for the ODE solvers).
    progress : bool, optional
        tqdm progress bar on stderr (None: only on a terminal).
    options : dict, optional
        Solver options, checked against the declarations of the methods the cases use
        (:data:`OPTION_METHODS`)
        (:func:`~granmix.solvers.validate_options`); each case's method takes those it
        declares, over the fit's own (``rtol`` included).

    Returns
    -------
    FitReport
    """
    from ..solvers import validate_options
    from .discrete_case import (
        exponential_baselines,
        fit_each,
        fit_settings,
        fit_spec,
        parse_candidates,
    )

    cases = default_candidates(series) if cases is None else parse_candidates(cases)
    if c00 is None and lump_size is None:  # a series of granmix particles knows its lump
        lump_size = series.metadata.get("lump_size")
    c00_given = c00
    c00 = initial_cluster_number(c00, lump_size)
    lump = lump_size if lump_size is not None else (None if c00_given is None else 1.0 / c00)
    onset = default_onset(series) if onset is None else parse_onset(onset)
    rtol = check_real("rtol", rtol, minimum=0.0, strict=True)
    if not rtol < 1e-3:
        raise ParameterError(f"rtol must be below 1e-3, got {rtol:g}")
    options = validate_options(OPTION_METHODS, options)
    if any(spec.model == "discrete" for spec in cases):
        fit_settings(options)  # refuse a discrete option a fit cannot use, before any work
    moment_fits: dict = {}  # the warm starts of the discrete cases
    fits, failed = fit_each(cases, lambda spec: fit_spec(
        series, spec, moment_fits, c00=c00, lump_size=lump, fit_c00=fit_c00, onset=onset,
        rtol=rtol, n_starts=n_starts, options=options), desc="granmix fit", progress=progress)
    baselines = exponential_baselines(series, onset)
    report = FitReport(series=series, cases=fits, baselines=baselines, failed=failed)
    if not series.has_sigma:
        report.notes.insert(0, "no sigma given: the noise of each quantity was estimated from "
                               "the residuals, so no goodness-of-fit test is possible")
    if onset == "fit":
        report.notes.insert(0, "onset t0 fitted (t = t0 + tau theta): the time before the "
                               "lump starts to mix")
    return report


def run(path: str | os.PathLike, *, quantity="S", time_column: str = "t",
        sigma_columns=None, cases=None, c00: float | None = None,
        lump_size: float | None = None, fit_c00: bool = False, onset=None,
        objective: str = "linear", rtol: float = 1e-9, json_path=None, plot_path=None,
        progress: bool | None = None, options: dict | None = None) -> FitReport:
    """Read ``path``, fit, and write the JSON report and the figure if asked: ``granmix fit``.

    Returns the :class:`FitReport`; its :meth:`~FitReport.to_text` is the terminal table.
    Both files are written atomically, after every fit succeeded.
    """
    from pathlib import Path

    from .. import io
    from ..errors import GranmixError

    for out in (json_path, plot_path):  # refuse a bad output path before the fits, not after
        if out is not None and not (Path(out).parent if str(Path(out).parent) else
                                    Path(".")).is_dir():
            raise GranmixError(f"cannot write {out}: directory {Path(out).parent} does not exist")
    if plot_path is not None:
        from ..plotting.fit import check_plot_path

        check_plot_path(plot_path)
    if cases is not None:
        from .discrete_case import parse_candidates

        cases = parse_candidates(cases)
    series = read_series(path, quantity, time_column=time_column, sigma_columns=sigma_columns,
                         objective=objective)
    report = fit(series, cases, c00=c00, lump_size=lump_size, fit_c00=fit_c00, onset=onset,
                 rtol=rtol, progress=progress, options=options)
    if c00 is None and lump_size is None:
        meta_lump = series.metadata.get("lump_size")
        if meta_lump is not None:
            report.notes.append(f"c00 = 1/{meta_lump} from the metadata of {path} (lump of "
                                f"{meta_lump} tracers, "
                                f"{series.metadata.get('lump_size_from', 'granmix particles')})")
        else:
            report.notes.append(f"c00 = {DEFAULT_C00:g} (the paper's value) was used; give "
                                "--c00 or --lump-size for your lump")
            report.user_warnings.append(f"no --c00, --lump-size or metadata: the paper's c00 = "
                                        f"{DEFAULT_C00:g} is used; give your lump's size")
    if json_path is not None:
        io.atomic_write_text(json_path, io.to_json(report.to_dict()))
    if plot_path is not None:
        from ..plotting.fit import plot_fit

        plot_fit(report, plot_path)
    return report


__all__ = ["fit", "run", "fit_case", "fit_baseline", "read_series", "series_from_arrays",
           "parse_cases", "predict", "tail_comparison", "initial_cluster_number",
           "MeasuredSeries", "FitReport", "CaseFit", "BaselineFit", "Estimate",
           "DEFAULT_CASES", "DEGENERACIES", "QUANTITIES", "OBJECTIVES", "qmom_available",
           "parse_onset", "default_onset", "default_candidates", "CaseFitError"]
