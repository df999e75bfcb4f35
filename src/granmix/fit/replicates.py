r"""Replicate runs of one condition, fitted jointly: ``granmix fit A1.csv A2.csv A3.csv``.

Each candidate is fitted to all series at once: the rate parameters τ, α and
:math:`\beta_\mathrm{eff} = (N-1)\beta` are shared, while every series keeps its own onset
:math:`t_0^{(k)}` (:math:`t = t_0^{(k)} + \tau\theta`) and its own lump size (from its
metadata, or one ``--lump-size`` for all). The residuals of all series form one likelihood
(each in its own space with its σ, as for one series, :mod:`granmix.fit.data`); the
goodness of fit, the covariance scale :math:`\max(1, \chi^2/\mathrm{dof})(1+\rho)/(1-\rho)`
and the ranking with the exponential baselines (one exponential for all series) are those
of a single fit. The 95 % intervals are Wald intervals in ln p (linear for the onsets).

The noise from the scatter between replicates (:func:`replicate_noise`)
--------------------------------------------------------------------------
With K ≥ 2 series, each series is shifted by the difference of the fitted onsets, so that
a run whose lump reached the flowing layer later is compared at the same stage, and its
point nearest each time of the first series (within half a sampling interval) is taken. At
each time with values from two or more series the sample variance
:math:`s_t^2 = \sum_k (y_k - \bar y)^2/(K_t - 1)` estimates the variance of one run's
value; the pooled run-to-run standard deviation is :math:`\sqrt{\sum_t (K_t-1)s_t^2 /
\sum_t (K_t-1)}`. It is reported beside the root-mean-square of the ``sigma_*`` columns on
the same points: their ratio says how much of the real scatter between runs the
one-configuration noise columns of ``granmix particles`` capture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..errors import ParameterError
from . import uncertainty as unc
from .core import (
    CaseFit,
    Estimate,
    _correlation_warnings,
    information_criteria,
    model_candidate,
    split,
)
from .data import Channel, MeasuredSeries
from .discrete_case import (
    FD_STEP,
    CandidateSpec,
    DiscreteObjective,
    discrete_candidate,
    exponential_baselines,
    fit_each,
    fit_settings,
    fit_spec,
    lump_particles,
    parse_candidates,
)
from .objective import Objective
from .report import FitReport
from .starts import bounds


def series_name(series: MeasuredSeries, k: int) -> str:
    """A short name of the k-th replicate: its file name without folders."""
    from pathlib import Path

    name = Path(str(series.source)).name
    return name or f"series{k + 1}"


def series_names(series_list) -> list[str]:
    """Distinct short names of the replicates: their file names, or as many of their paths'
    last parts as tell them apart (``cohesive/rep1/series.csv``, ``.../rep2/series.csv``)."""
    from pathlib import PurePath

    parts = [PurePath(str(s.source)).parts for s in series_list]
    names = [series_name(s, k) for k, s in enumerate(series_list)]
    for depth in range(2, max(map(len, parts), default=0) + 1):
        if len(set(names)) == len(names):
            break
        names = ["/".join(p[-depth:]) or n for p, n in zip(parts, names, strict=True)]
    if len(set(names)) < len(names):
        names = [f"{n} ({k + 1})" for k, n in enumerate(names)]
    return names


def pooled_series(series_list) -> MeasuredSeries:
    """All replicates as one series: their rows one after another (each in time order)."""
    first = series_list[0]
    qs = first.quantities
    for s in series_list[1:]:
        if s.quantities != qs:
            raise ParameterError(f"{s.source}: quantities {', '.join(s.quantities)} differ from "
                                 f"{first.source}'s {', '.join(qs)}")
        if s.objective != first.objective:
            raise ParameterError("all replicates must be fitted with the same objective")
        if s.has_sigma != first.has_sigma:
            raise ParameterError(f"{s.source}: give sigma for every replicate or for none")
    channels = []
    for i, q in enumerate(qs):
        parts = [s.channels[i] for s in series_list]
        sigma = (np.concatenate([c.sigma for c in parts]) if first.has_sigma else None)
        channels.append(Channel(q, parts[0].column, np.concatenate([c.measured for c in parts]),
                                np.concatenate([c.z for c in parts]), sigma))
    return MeasuredSeries(t=np.concatenate([s.t for s in series_list]), channels=channels,
                          source=" + ".join(str(s.source) for s in series_list),
                          time_column=first.time_column, objective=first.objective,
                          metadata=dict(first.metadata), sigma_source=first.sigma_source)


class JointObjective:
    """Residuals of all replicates for one candidate, in the pooled series' order.

    x = [shared ln τ, ln α, ln β_eff ..., then one t0 per series when the onset is fitted].
    """

    def __init__(self, objectives: list[Objective], shared: list[str], onset: bool):
        self.objectives, self.shared, self.onset = objectives, shared, onset
        self.sizes = [o.n for o in objectives]
        self.n = sum(self.sizes)
        q_n = len(objectives[0].series.channels)
        # pooled order: quantity-major over all series; each objective is quantity-major
        idx, offset = [], 0
        blocks = []
        for o in objectives:
            m = len(o.series.t)
            blocks.append([offset + i * m + np.arange(m) for i in range(q_n)])
            offset += o.n
        for i in range(q_n):
            for b in blocks:
                idx.append(b[i])
        self.order = np.concatenate(idx)
        self.n_shared = len(shared)
        self.free = list(shared) + ([f"t0:{k}" for k in range(len(objectives))] if onset
                                    else [])

    def part(self, x, k) -> np.ndarray:
        xs = list(x[:self.n_shared])
        if self.onset:
            xs.append(x[self.n_shared + k])
        return np.array(xs)

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        r = np.concatenate([o(self.part(x, k)) for k, o in enumerate(self.objectives)])
        return r[self.order]

    def jacobian(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        J = np.zeros((self.n, x.size))
        row = 0
        for k, o in enumerate(self.objectives):
            Jk = o.jacobian(self.part(x, k))
            J[row:row + o.n, :self.n_shared] = Jk[:, :self.n_shared]
            if self.onset:
                J[row:row + o.n, self.n_shared + k] = Jk[:, self.n_shared]
            row += o.n
        return J[self.order]

    def z(self, x) -> dict:
        out: dict[str, list] = {}
        for k, o in enumerate(self.objectives):
            zk = o.predict(self.part(x, k), o.series.t)
            if zk is None:
                raise ParameterError("the solver fails at the joint fit")
            for q, v in zk.items():
                out.setdefault(q, []).append(v)
        return {q: np.concatenate(v) for q, v in out.items()}


def _candidate(series, spec: CandidateSpec, *, c00, n0, onset, rtol, options=None):
    if spec.model == "discrete":
        return (discrete_candidate(series, spec.nu, spec.lam, n0=n0, onset=onset,
                                   settings=fit_settings(options)), [], FD_STEP)
    cand, absent = model_candidate(series, spec.nu, spec.lam, c00=c00, fit_c00=False,
                                   onset=onset, rtol=rtol, given=options)
    h = 1e-7 if cand.extra["method"] == "analytic" else max(3.0 * math.sqrt(rtol), 1e-6)
    return cand, absent, h


def joint_objective(series_list, spec: CandidateSpec, *, c00s, lumps, onset,
                    rtol: float = 1e-9, options: dict | None = None):
    """The :class:`JointObjective` of one candidate over every replicate, with the first
    series' candidate and the parameters it cannot fit: ``(joint, candidate, absent)``."""
    built = [_candidate(s, spec, c00=c, n0=n, onset=onset, rtol=rtol, options=options)
             for s, c, n in zip(series_list, c00s, lumps, strict=True)]
    # a discrete case's onset column comes from its base solve, as in its single fits
    kind = DiscreteObjective if spec.model == "discrete" else Objective
    objs = [kind(s, cand, h) for s, (cand, _, h) in zip(series_list, built, strict=True)]
    cand0, absent, _ = built[0]
    shared = [n for n in cand0.free if n != "t0"]
    return JointObjective(objs, shared, "t0" in cand0.free), cand0, absent


def joint_bounds(joint: JointObjective, series_list) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the joint objective's x: the shared rates', then each series' onset."""
    lo_s, hi_s = bounds(joint.shared, max(float(s.t.max()) for s in series_list))
    ends = [bounds(["t0"], float(s.t.max())) for s in series_list] if joint.onset else []
    return (np.concatenate([lo_s, [e[0][0] for e in ends]]),
            np.concatenate([hi_s, [e[1][0] for e in ends]]))


def fit_joint(series_list, spec: CandidateSpec, individual: list[CaseFit], *, c00s, lumps,
              onset, rtol: float = 1e-9, max_nfev: int = 60,
              options: dict | None = None) -> CaseFit:
    """The joint fit of one candidate to every replicate, started from the ``individual``
    fits (shared parameters at their geometric mean, each onset at its own value).
    ``options``: validated solver options, as :func:`granmix.fit.fit` takes them."""
    joint, cand0, absent = joint_objective(series_list, spec, c00s=c00s, lumps=lumps,
                                           onset=onset, rtol=rtol, options=options)
    objs, shared, fit_onset = joint.objectives, joint.shared, joint.onset
    x_ind = np.array([cand0.to_x({n: f.values[n] for n in cand0.free}) for f in individual])
    x0 = np.concatenate([x_ind[:, :len(shared)].mean(axis=0),
                         x_ind[:, len(shared)] if fit_onset else []])
    lo, hi = joint_bounds(joint, series_list)
    res = least_squares(joint, np.clip(x0, lo + 1e-9, hi - 1e-9), jac=joint.jacobian,
                        bounds=(lo, hi), method="trf", x_scale="jac", ftol=1e-6, xtol=1e-10,
                        gtol=1e-13, max_nfev=max_nfev)
    pooled = pooled_series(series_list)
    return _joint_casefit(pooled, spec, joint, res, lo, absent, series_list, objs[0])


def _joint_casefit(pooled, spec, joint, res, lo, absent, series_list, obj0) -> CaseFit:
    x = res.x
    r = joint(x)
    k = x.size
    q_n = len(pooled.channels)
    m = len(pooled.t)
    rss_q = [float(v @ v) for v in split(pooled, r).values()]
    crit = information_criteria(rss_q, [m] * q_n, k, pooled.has_sigma)
    dof = pooled.n_points - k
    crit.residual_sd = math.sqrt(sum(rss_q) / max(dof, 1))
    gof = unc.goodness(list(split(pooled, r).values()), dof - (0 if pooled.has_sigma else q_n),
                       pooled.has_sigma)
    s2 = unc.inflation(gof, None if pooled.has_sigma else float(r @ r) / max(dof, 1))
    gof["s2"] = s2
    cov, undetermined, v_drop = unc.covariance(joint.jacobian(x), None)
    se = np.where(undetermined, np.inf, np.sqrt(np.maximum(np.diag(cov) * s2, 0.0)))
    params, warnings = {}, []
    names = series_names(series_list)
    for j, name in enumerate(joint.free):
        if name.startswith("t0:"):
            label = f"t0:{names[int(name[3:])]}"
            ci = unc.wald_interval(float(x[j]), float(se[j]), True, float(lo[j]))
            params[label] = Estimate(float(x[j]), float(se[j]), ci, unc.identified(ci, True))
        else:
            value = math.exp(x[j])
            ci = unc.wald_interval(float(x[j]), float(se[j]), False, 0.0)
            params[name] = Estimate(value, value * float(se[j]), ci, unc.identified(ci, False))
            unc.open_unidentified(params, [name])  # as a single fit reports it
            if not params[name].identified:
                warnings.append(f"{name} is not identified by the joint data: its 95 % "
                                "interval is [open, open]")
    warnings += _correlation_warnings(list(params), _Cov(cov, unc.correlation(cov, undetermined)))
    if absent:
        warnings.append(f"{', '.join(absent)} do not enter the measured quantities for lam = 1 "
                        "(Eq. 28): not fitted")
    if not res.success:
        warnings.append(f"least squares did not converge: {res.message}")
    fixed = {key: v for key, v in obj0.candidate.fixed.items()
             if key not in ("alpha", "beta_eff", "c00", "t0")}
    fit = CaseFit(nu=spec.nu, lam=spec.lam, method=obj0.candidate.extra["method"],
                  params=params, fixed=fixed, not_identifiable=absent, criteria=crit,
                  correlation=unc.correlation(cov, undetermined), z=joint.z(x),
                  residuals=split(pooled, r), gof=gof, warnings=warnings,
                  success=bool(res.success), message=str(res.message),
                  nfev=sum(o.nfev for o in joint.objectives), starts=1,
                  model_kind=spec.model, name=spec.label,
                  solver_options=_solver_options(obj0.candidate))
    fit.tail = [{"quantity": q, "window": None, "note_pooled": "no tail check of pooled "
                 "replicates"} for q in pooled.quantities]
    fit.onsets = {names[int(n[3:])]: float(x[j]) for j, n in enumerate(joint.free)
                  if n.startswith("t0:")}
    fit.x = np.array(x, dtype=float)  # the joint objective's solution, for compare's tests
    return fit


def _solver_options(cand) -> dict:
    """The solver options a candidate's predictions use (as the single fits report them)."""
    if "settings" in cand.extra:  # a discrete candidate: its grid and integration
        return {k: v for k, v in cand.extra["settings"].items() if v is not None}
    return dict(cand.extra.get("options", {}))


@dataclass
class _Cov:
    """The covariance and correlation that :func:`~.core._correlation_warnings` reads."""

    cov: np.ndarray
    corr: np.ndarray


def _nearest(tk: np.ndarray, t_ref: np.ndarray):
    """Index of the point of ``tk`` nearest each ``t_ref``, and whether it lies within half
    a sampling interval (a value taken as measured, not interpolated: interpolation would
    average neighbouring noise and understate the scatter)."""
    j = np.clip(np.searchsorted(tk, t_ref), 1, max(tk.size - 1, 1))
    j = np.where(np.abs(tk[j - 1] - t_ref) <= np.abs(tk[np.minimum(j, tk.size - 1)] - t_ref),
                 j - 1, np.minimum(j, tk.size - 1))
    step = float(np.median(np.diff(tk))) if tk.size > 1 else 0.0
    return j, np.abs(tk[j] - t_ref) <= 0.5 * step + 1e-12 * max(1.0, float(tk.max()))


def replicate_noise(series_list, onsets: dict | None = None) -> dict:
    """Run-to-run standard deviation of each quantity, beside the sigma columns' (module doc).

    ``onsets`` maps each series' name to its fitted onset (the shift that aligns them).
    """
    names = series_names(series_list)
    shift = [0.0] * len(series_list)
    if onsets:
        ref = onsets.get(names[0], 0.0)
        shift = [onsets.get(n, 0.0) - ref for n in names]
    t_ref = series_list[0].t
    out = {}
    for i, q in enumerate(series_list[0].quantities):
        rows, sig = [], []
        for k, s in enumerate(series_list):
            j, inside = _nearest(s.t - shift[k], t_ref)
            rows.append(np.where(inside, s.channels[i].measured[j], np.nan))
            if s.channels[i].sigma is not None:
                sig.append(np.where(inside, s.channels[i].sigma[j], np.nan))
        y = np.array(rows)
        n_t = np.sum(np.isfinite(y), axis=0)
        use = n_t >= 2
        if not np.any(use):
            out[q] = {"replicate_sd": None, "sigma_columns_rms": None, "ratio": None,
                      "points": 0}
            continue
        dev = np.nansum((y[:, use] - np.nanmean(y[:, use], axis=0)) ** 2, axis=0)
        sd = math.sqrt(float(dev.sum()) / float(np.sum(n_t[use] - 1)))
        rms = (math.sqrt(float(np.nanmean(np.array(sig)[:, use] ** 2)))
               if len(sig) == len(series_list) else None)
        out[q] = {"replicate_sd": sd, "sigma_columns_rms": rms,
                  "ratio": (sd / rms if rms else None), "points": int(np.count_nonzero(use))}
    return out


@dataclass
class ReplicateReport(FitReport):
    """A :class:`FitReport` of joint fits, with each series' own fit and the noise estimate."""

    members: list = field(default_factory=list)
    individual: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)

    def to_dict(self, *, arrays: bool = True) -> dict:
        out = super().to_dict(arrays=arrays)
        b = next(c for c in self.ranked if not c.is_baseline)
        out["replicates"] = {
            "series": [str(s.source) for s in self.members],
            "onsets_case": b.label,
            "onsets": getattr(b, "onsets", {}),
            "noise": self.noise,
            "individual": {label: [{"source": str(s.source),
                                    "params": {k: v.to_dict() for k, v in f.params.items()}}
                                   for s, f in zip(self.members, fits, strict=True)]
                           for label, fits in self.individual.items()},
        }
        return out

    def to_text(self) -> str:
        lines = [super().to_text().rstrip("\n"), "",
                 f"replicates: {len(self.members)} series fitted jointly (shared tau, alpha, "
                 "beta_eff; an onset and a lump per series)"]
        b = next(c for c in self.ranked if not c.is_baseline)
        onsets = getattr(b, "onsets", {})
        if onsets:
            lines.append(f"onsets of {b.label}, the best rate law: " + ", ".join(
                f"{k} {v:.4g}" for k, v in onsets.items()))
        for q, n in self.noise.items():
            if n["replicate_sd"] is None:
                lines.append(f"noise of {q}: the replicates share no times")
                continue
            cols = ("" if n["sigma_columns_rms"] is None else
                    f"; sigma columns {n['sigma_columns_rms']:.3g} (ratio {n['ratio']:.2f})")
            lines.append(f"noise of {q} from the scatter between replicates: sd "
                         f"{n['replicate_sd']:.3g} over {n['points']} times{cols}")
        return "\n".join(lines) + "\n"


def series_lumps(series_list, c00=None, lump_size=None) -> tuple[list, list]:
    """Each series' lump (particles, or None) and C0_0: ``lump_size`` or ``c00`` for all,
    else each series' metadata (the paper's 1e-4 where there is none)."""
    from . import initial_cluster_number

    lumps, c00s = [], []
    for s in series_list:
        lump = lump_size if lump_size is not None or c00 is not None else s.metadata.get(
            "lump_size")
        c00s.append(initial_cluster_number(c00, lump))
        lumps.append(lump if lump is not None else (None if c00 is None else 1.0 / c00))
    return lumps, c00s


def fit_replicates(series_list, cases=None, *, c00: float | None = None,
                   lump_size: float | None = None, onset=None, rtol: float = 1e-9,
                   progress: bool | None = None, options: dict | None = None,
                   single_profiles: bool = True) -> ReplicateReport:
    """Fit every candidate jointly to the replicates ``series_list`` (module docstring).

    Parameters are those of :func:`granmix.fit.fit` (``options`` included: the solver
    options of each case's method, for the single fits and the joint one); ``lump_size``
    (or ``c00``) applies to every series, else each series' metadata gives its own lump.
    ``single_profiles``: the moment cases' single-series fits (the joint fit's starts,
    reported under ``individual``) take the profile intervals of τ and t0, and the discrete
    ones their checked intervals, as ``granmix fit`` does; False gives them Wald intervals
    (compare, which uses their values and χ², not their intervals: the profiles were a
    quarter of its time).
    """
    from ..solvers import validate_options
    from . import OPTION_METHODS, default_candidates, default_onset, parse_onset

    options = validate_options(OPTION_METHODS, options)
    if len(series_list) < 2:
        raise ParameterError("give two or more replicate series for a joint fit")
    pooled = pooled_series(series_list)
    specs = default_candidates(pooled) if cases is None else parse_candidates(cases)
    if any(spec.model == "discrete" for spec in specs):
        fit_settings(options)  # refuse a discrete option a fit cannot use, before any work
    onset = default_onset(pooled) if onset is None else parse_onset(onset)
    lumps, c00s = series_lumps(series_list, c00, lump_size)
    individual: dict = {}
    warm: list[dict] = [{} for _ in series_list]

    def fit_single(k, s, spec):
        return fit_spec(s, spec, warm[k], c00=c00s[k], lump_size=lumps[k], fit_c00=False,
                        onset=onset, rtol=rtol, options=options, intervals=single_profiles)

    def fit_one(spec):
        n0s = [lump_particles(n) if spec.model == "discrete" else None for n in lumps]
        ind = [fit_single(k, s, spec) for k, s in enumerate(series_list)]
        individual[spec.label] = ind
        return fit_joint(series_list, spec, ind, c00s=c00s, lumps=n0s, onset=onset, rtol=rtol,
                         options=options)

    fits, failed = fit_each(specs, fit_one, desc="granmix fit (replicates)", progress=progress)
    baselines = exponential_baselines(pooled, onset)
    report = ReplicateReport(series=pooled, cases=fits, baselines=baselines, failed=failed,
                             members=list(series_list), individual=individual)
    rates = [c for c in report.ranked if not c.is_baseline]
    report.noise = replicate_noise(series_list, getattr(rates[0], "onsets", None))
    report.notes.insert(0, "replicates fitted jointly: tau, alpha and beta_eff shared, an "
                           "onset per series; the exponential baselines are one curve for "
                           "all series")
    return report


def run(paths, *, quantity="S", time_column: str = "t", sigma_columns=None, cases=None,
        c00: float | None = None, lump_size: float | None = None, onset=None,
        objective: str = "linear", rtol: float = 1e-9, json_path=None,
        progress: bool | None = None, options: dict | None = None) -> ReplicateReport:
    """Read the replicate series ``paths``, fit them jointly, write the JSON if asked
    (``options``: solver options, ``--option``)."""
    from .. import io
    from .data import read_series

    if cases is not None:
        cases = parse_candidates(cases)
    series = [read_series(p, quantity, time_column=time_column, sigma_columns=sigma_columns,
                          objective=objective) for p in paths]
    report = fit_replicates(series, cases, c00=c00, lump_size=lump_size, onset=onset,
                            rtol=rtol, progress=progress, options=options)
    if c00 is None and lump_size is None and any(not s.metadata.get("lump_size")
                                                 for s in series):
        report.user_warnings.append("a series without metadata and no --c00 or --lump-size: "
                                    "the paper's c00 = 1e-4 is used for it")
    if json_path is not None:
        io.atomic_write_text(json_path, io.to_json(report.to_dict()))
    return report
