r"""Table 1 revisited: the long-time laws in the particle-resolved (discrete) model.

Table 1 of McCoy & Madras (2005) gives the long-time laws of :math:`C^{(0)}`,
:math:`C^{(1)}` and :math:`C^{avg}` for ν, λ ∈ {0, 1}, from the moment equations
(Eqs. 23-27). Those equations treat cluster mass as continuous. Here the same four cases are
solved at the paper's base parameters and initial state (α = 10, β = 0.05, N = 2,
:math:`C^{(0)}_0 = 10^{-4}`, :math:`C^{(1)}_0 = 1`, so :math:`C^{avg}_0 = 10^4`) in the
particle-resolved model, whose clusters hold whole particles (``method="discrete"``), and
each quantity's late behaviour is measured:

* **kind and value** (:func:`classify`): over the late window (:func:`late_window`) the
  quantity *levels off* (``plateau``: ln y varies by less than ``flat``; the value is its
  mean), or decays as a *power law* (``power``: least-squares slope of ln y on ln θ) or
  *exponentially* (``exp_rate``: minus the slope of ln y on θ), whichever of the two straight
  lines fits ln y better;
* **departure**: the first θ where the discrete :math:`C^{(0)}` differs from the moment
  model's by 1 % and by 10 % (:func:`departure`), with the solver's own error estimate there;
* **finite batch** (:func:`kmc_check`): the ensemble mean of the exact stochastic simulation
  (``method="kmc"``) of P = 10⁶ tracers, over the window where a batch still holds tens to
  hundreds of clusters, measured with the same law as the discrete model over the same
  window, with a bootstrap (over runs) Monte Carlo error.

Why the laws change: once clusters are rare (C → 0) the free-particle fraction is
:math:`S \to C^{(1)}_0` and aggregation, quadratic in C, stops. What is left is linear in the
cluster numbers :math:`C_i`: detachment, attachment and breakage. Its leading eigenpair sets
the late state: every :math:`C_i` decays as :math:`e^{-\mu\theta}`, so :math:`C^{(0)}` and
:math:`C^{(1)}` decay exponentially at the same rate μ, and :math:`C^{avg}` levels off at
the eigenvector's mean size. In the moment model a fragment is always a cluster, and the
number of clusters never falls by detachment; in the discrete model parts of zero or one
particle are not clusters, and a pair that loses a particle is gone.

All parameters are in :data:`.settings.TABLE1_PARTICLE_RESOLVED`; :func:`run` computes
everything and writes nothing (:mod:`.report` writes ``table1_particle_resolved.csv`` and the
report's section).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ... import metrics
from ...errors import ParameterError
from ...solvers import solve
from . import settings as S

#: The quantities measured, with their names in the report.
QUANTITIES = {"C0": "C^(0)", "C1": "C^(1)", "Cavg": "C^avg"}
#: Law kinds of the particle-resolved table.
KINDS = ("power", "exp_rate", "plateau")


@dataclass(frozen=True)
class LawFit:
    """A law measured over a window: its ``kind`` (:data:`KINDS`), ``value`` (exponent,
    decay rate or level), the window and the rms residual of ln y about the fitted line."""

    kind: str
    value: float
    window: tuple[float, float]
    rms: float


def _window(theta, y, lo: float, hi: float):
    theta = np.asarray(theta, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = (theta >= lo) & (theta <= hi) & (theta > 0) & (y > 0) & np.isfinite(y)
    if np.count_nonzero(keep) < 3:
        raise ParameterError(f"need at least 3 positive points in theta in [{lo:g}, {hi:g}]")
    return theta[keep], np.log(y[keep])


def _line_rms(x, ly) -> float:
    coef = np.polyfit(x, ly, 1)
    return float(np.sqrt(np.mean((ly - np.polyval(coef, x)) ** 2)))


def measure(kind: str, theta, y, lo: float, hi: float) -> float:
    """The value of a law of ``kind`` over θ ∈ [lo, hi]: the log-log slope (``power``), the
    decay rate (``exp_rate``, positive for decay) or the mean level (``plateau``)."""
    if kind == "power":
        return metrics.local_slope(theta, y, lo, hi)
    if kind == "exp_rate":
        return metrics.exponential_rate(theta, y, lo, hi)
    if kind == "plateau":
        _, ly = _window(theta, y, lo, hi)
        return float(np.exp(ly).mean())
    raise ParameterError(f"invalid law kind {kind!r}: choose from {', '.join(KINDS)}")


def classify(theta, y, lo: float, hi: float, flat: float | None = None) -> LawFit:
    """Whether ``y`` levels off, decays as a power of θ or decays exponentially on [lo, hi].

    Plateau when ln y varies by less than ``flat`` over the window (default
    :data:`.settings.TABLE1_PARTICLE_RESOLVED` ``["flat"]``); otherwise the straight line in
    (ln θ, ln y) or in (θ, ln y) with the smaller rms residual decides between ``power`` and
    ``exp_rate``.
    """
    flat = S.TABLE1_PARTICLE_RESOLVED["flat"] if flat is None else flat
    t, ly = _window(theta, y, lo, hi)
    if np.ptp(ly) < flat:
        kind, rms = "plateau", float(np.std(ly))
    else:
        rms_power, rms_exp = _line_rms(np.log(t), ly), _line_rms(t, ly)
        kind, rms = ("power", rms_power) if rms_power <= rms_exp else ("exp_rate", rms_exp)
    return LawFit(kind, measure(kind, theta, y, lo, hi), (float(lo), float(hi)), rms)


def _log_interp(theta, k: int, w: float) -> float:
    a, b = theta[k - 1], theta[k]
    if a <= 0:
        return float(b)
    return float(np.exp(np.log(a) + w * (np.log(b) - np.log(a))))


def crossing(theta, y, level: float, *, falling: bool = False, start: int = 0) -> float | None:
    """First θ (from index ``start``) where y reaches ``level`` (y ≥ level, or y ≤ level with
    ``falling``), interpolated linearly in (log θ, y); None if it never does."""
    theta = np.asarray(theta, dtype=float)
    y = np.asarray(y, dtype=float)
    hit = np.nonzero((y <= level) if falling else (y >= level))[0]
    hit = hit[hit >= start]
    if hit.size == 0:
        return None
    k = int(hit[0])
    if k == 0 or k == start:
        return float(theta[k])
    w = (level - y[k - 1]) / (y[k] - y[k - 1])
    return _log_interp(theta, k, float(w))


def late_window(theta, C0, drop: float | None = None, span: float | None = None):
    """The late window: it ends where C0 first falls to ``drop`` times its maximum (or at the
    last θ) and spans a factor ``span`` in θ. Returns (lo, hi, reached)."""
    cfg = S.TABLE1_PARTICLE_RESOLVED
    drop = cfg["late_drop"] if drop is None else drop
    span = cfg["late_span"] if span is None else span
    C0 = np.asarray(C0, dtype=float)
    peak = int(np.argmax(C0))
    hi = crossing(theta, np.log(C0), float(np.log(drop * C0[peak])), falling=True, start=peak)
    reached = hi is not None
    hi = float(theta[-1]) if hi is None else hi
    return hi / span, hi, reached


def departure(theta, c0_discrete, c0_moments, level: float) -> float | None:
    """First θ where the discrete C0 differs from the moment model's by ``level`` (relative)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(np.asarray(c0_discrete) / np.asarray(c0_moments) - 1.0)
    return crossing(theta, np.nan_to_num(rel, nan=0.0), level)


def _at(theta, y, t: float) -> float:
    """y at θ = t, linear in log θ between neighbouring rows."""
    k = int(np.searchsorted(theta, t))
    if k == 0 or theta[k] == t or theta[k - 1] <= 0:
        return float(y[k])
    w = (np.log(t) - np.log(theta[k - 1])) / (np.log(theta[k]) - np.log(theta[k - 1]))
    return float(y[k - 1] + w * (y[k] - y[k - 1]))


@dataclass
class KMCCheck:
    """One law of the discrete model checked against the kmc ensemble mean.

    ``kind`` is the discrete model's late law, measured over the kmc ``window`` on both
    curves (``discrete``, ``kmc``, with the bootstrap standard error ``se``);
    ``discrete_kind`` is what :func:`classify` calls the discrete curve over that window
    (the window may come before the law is reached).
    """

    quantity: str
    kind: str
    window: tuple[float, float]
    discrete: float
    kmc: float
    se: float
    discrete_kind: str = ""

    @property
    def z(self) -> float:
        """(kmc - discrete) in Monte Carlo standard errors."""
        return (self.kmc - self.discrete) / self.se if self.se > 0 else float("inf")

    @property
    def agrees(self) -> bool:
        return abs(self.z) <= S.TABLE1_PARTICLE_RESOLVED["kmc"]["z_max"]


def _quantity(C0, C1, name):
    if name == "C0":
        return C0
    if name == "C1":
        return C1
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(C0 > 0, C1 / np.where(C0 > 0, C0, 1.0), 0.0)


def kmc_window(theta, C0, omega: float, counts=None):
    """Where the discrete model's batch of system size Ω holds from ``counts[0]`` down to
    ``counts[1]`` clusters, after the maximum of C0; None if it never falls so far."""
    counts = S.TABLE1_PARTICLE_RESOLVED["kmc"]["counts"] if counts is None else counts
    C0 = np.asarray(C0, dtype=float)
    peak = int(np.argmax(C0))
    n = C0 * omega
    lo = crossing(theta, n, counts[0], falling=True, start=peak)
    hi = crossing(theta, n, counts[1], falling=True, start=peak)
    return None if lo is None or hi is None else (lo, hi)


def kmc_check(model, discrete, kinds: dict, window, cfg=None, seed_offset: int = 0):
    """The discrete model's laws (``kinds``: quantity → kind) against the mean of a kmc
    ensemble over ``window``, with bootstrap standard errors.

    Returns (checks, info), info holding the run count, P, the seconds and extinctions.
    """
    cfg = S.TABLE1_PARTICLE_RESOLVED["kmc"] if cfg is None else cfg
    lo, hi = window
    theta = np.concatenate([[0.0], np.linspace(lo, hi, cfg["points"])])
    t0 = time.perf_counter()
    res = solve(model, theta, method="kmc", particles=cfg["particles"], runs=cfg["runs"],
                seed=cfg["seed"] + seed_offset, trajectories=True, progress=False)
    seconds = time.perf_counter() - t0
    tr = res.trajectories
    c0_runs, c1_runs = tr["C0"].values[:, 1:], tr["C1"].values[:, 1:]
    t = theta[1:]
    rng = np.random.default_rng(cfg["seed"] + seed_offset)
    picks = rng.integers(0, cfg["runs"], size=(cfg["bootstrap"], cfg["runs"]))
    checks = []
    for q, kind in kinds.items():
        yd = _quantity(discrete.C0, discrete.C1, q)
        # the discrete curve on the kmc points (log-log interpolation of its dense grid):
        # the same points give both measures the same weights
        on_t = np.exp(np.interp(np.log(t), np.log(discrete.theta[1:]), np.log(yd[1:])))
        d = measure(kind, t, on_t, lo, hi)
        k = measure(kind, t, _quantity(c0_runs.mean(0), c1_runs.mean(0), q), lo, hi)
        boot = []
        for idx in picks:
            y = _quantity(c0_runs[idx].mean(0), c1_runs[idx].mean(0), q)
            if np.all(y > 0):
                boot.append(measure(kind, t, y, lo, hi))
        se = float(np.std(boot, ddof=1)) if len(boot) > 1 else float("inf")
        checks.append(KMCCheck(q, kind, (float(lo), float(hi)), d, k, se,
                               classify(discrete.theta, yd, lo, hi).kind))
    info = {"particles": cfg["particles"], "runs": cfg["runs"],
            "seed": cfg["seed"] + seed_offset, "seconds": seconds,
            "extinct_runs": res.counters["extinct_runs"],
            "clusters_per_batch": [float(c0_runs[:, 0].mean() * res.settings["omega"]),
                                   float(c0_runs[:, -1].mean() * res.settings["omega"])]}
    return checks, info


@dataclass
class CaseResult:
    """Table 1's column (ν, λ) in the particle-resolved model."""

    nu: float
    lam: float
    laws: dict[str, LawFit]
    moment_laws: dict[str, metrics.Law]
    reached: bool
    departures: list[dict]
    kmc: list[KMCCheck] = field(default_factory=list)
    kmc_info: dict = field(default_factory=dict)
    seconds: float = 0.0
    error_estimate: float | None = None
    discrete_status: str = ""

    def to_dict(self) -> dict:
        return {"nu": self.nu, "lam": self.lam, "late_window_reached": self.reached,
                "laws": {q: {"kind": f.kind, "value": f.value, "window": list(f.window),
                             "rms": f.rms} for q, f in self.laws.items()},
                "moment_laws": {q: {"kind": law.kind, "value": float(law.value),
                                    "law": law.text} for q, law in self.moment_laws.items()},
                "departures": self.departures,
                "kmc": [{"quantity": c.quantity, "kind": c.kind, "window": list(c.window),
                         "discrete": c.discrete, "kmc": c.kmc, "se": c.se, "z": c.z,
                         "agrees": c.agrees, "discrete_kind": c.discrete_kind}
                        for c in self.kmc],
                "kmc_runs": {k: v for k, v in self.kmc_info.items() if k != "seconds"},
                "error_estimate": self.error_estimate, "discrete_status": self.discrete_status}


def grid() -> np.ndarray:
    """θ = 0, then geometric points (:data:`.settings.TABLE1_PARTICLE_RESOLVED` ``["grid"]``)."""
    g = S.TABLE1_PARTICLE_RESOLVED["grid"]
    decades = np.log10(g["theta_max"] / g["theta_min"])
    n = int(round(decades * g["points_per_decade"])) + 1
    return np.concatenate([[0.0], np.geomspace(g["theta_min"], g["theta_max"], n)])


def base_model(nu: float, lam: float):
    """The paper's base case (:data:`.settings.BASE`) for Table 1's column (ν, λ)."""
    return S.Family("table1", nu, lam).model({})


def measure_departures(model, discrete, moments) -> list[dict]:
    """The θ where the discrete C0 first differs from the moment model's by each level of
    :data:`.settings.TABLE1_PARTICLE_RESOLVED` ``["departures"]``.

    ``discrete`` is the long solve; the departures are measured again on a finer solve
    (``departure_solver``) up to ``departure_span`` times the last of them. Each row gives the
    finer θ, the coarser one (their difference is the discretisation's uncertainty), both
    models' C^avg there and the finer solve's own error estimate.
    """
    cfg = S.TABLE1_PARTICLE_RESOLVED
    n = discrete.theta.size
    coarse = [departure(discrete.theta, discrete.C0, moments.C0[:n], lv)
              for lv in cfg["departures"]]
    found = [t for t in coarse if t is not None]
    fine = None
    if found:
        theta = moments.theta[moments.theta <= cfg["departure_span"] * max(found)]
        fine = solve(model, theta, method="discrete", **cfg["departure_solver"])
    out = []
    for level, at_coarse in zip(cfg["departures"], coarse, strict=True):
        row = {"level": level, "theta": at_coarse, "theta_coarse": at_coarse}
        if fine is not None and at_coarse is not None:
            m = fine.theta.size
            at = departure(fine.theta, fine.C0, moments.C0[:m], level)
            if at is not None:
                row.update(theta=at, cavg_discrete=_at(fine.theta, fine.Cavg, at),
                           cavg_moments=_at(fine.theta, moments.Cavg[:m], at),
                           error_estimate=fine.counters.get("error_estimate"),
                           sections_per_doubling=fine.settings.get("sections_per_doubling"))
        out.append(row)
    return out


def measure_case(nu: float, lam: float, *, kmc: bool = True, model=None,
                 kmc_cfg=None) -> CaseResult:
    """Solve one case with the discrete and moment models and measure the laws (module
    docstring); ``kmc=False`` leaves out the finite-batch check. ``model`` (default: the
    paper's base case, :func:`base_model`) and ``kmc_cfg`` (default: the settings' ``kmc``
    record) let a smaller case run through the same code."""
    cfg = S.TABLE1_PARTICLE_RESOLVED
    kmc_cfg = cfg["kmc"] if kmc_cfg is None else kmc_cfg
    model = base_model(nu, lam) if model is None else model
    theta = grid()
    t0 = time.perf_counter()
    disc = solve(model, theta, method="discrete", **cfg["solver"])
    mom = solve(model, theta, method="moments")
    th = disc.theta
    lo, hi, reached = late_window(th, disc.C0)
    laws = {q: classify(th, _quantity(disc.C0, disc.C1, q), lo, hi) for q in QUANTITIES}
    departures = measure_departures(model, disc, mom)
    moment = metrics.table1(nu, lam, model)
    out = CaseResult(nu, lam, laws, {"C0": moment["C0"], "C1": moment["C1"],
                                     "Cavg": moment["Cavg_norm"]},
                     reached, departures, error_estimate=disc.counters.get("error_estimate"),
                     discrete_status=str(disc.status))
    if kmc:
        omega = kmc_cfg["particles"] / model.c10
        window = kmc_window(th, disc.C0, omega, kmc_cfg["counts"])
        if window is not None:
            out.kmc, out.kmc_info = kmc_check(model, disc, {q: f.kind for q, f in laws.items()},
                                              window, kmc_cfg)
    out.seconds = time.perf_counter() - t0
    return out


def run(cases=None, *, kmc: bool = True,
        progress: Callable[[str], None] | None = None) -> list[CaseResult]:
    """:func:`measure_case` for every (ν, λ) of Table 1 (:data:`.settings.TABLE1_CASES`)."""
    tick = progress or (lambda step: None)
    out = []
    for nu, lam in (S.TABLE1_CASES if cases is None else cases):
        out.append(measure_case(nu, lam, kmc=kmc))
        tick(f"particle-resolved nu={nu:g} lam={lam:g}")
    return out


def rows(cases: list[CaseResult]) -> list[dict]:
    """The rows of ``table1_particle_resolved.csv``: nu, lam, quantity, kind, value, window."""
    return [{"nu": c.nu, "lam": c.lam, "quantity": q, "kind": f.kind, "value": f.value,
             "window_lo": f.window[0], "window_hi": f.window[1]}
            for c in cases for q, f in c.laws.items()]


def _moment_kind(law: metrics.Law) -> str:
    return "plateau" if law.kind == "limit" else law.kind


def survival(cases: list[CaseResult]) -> dict:
    """How many of Table 1's entries keep their kind, and their value within 1 %."""
    kept, same = [], []
    for c in cases:
        for q, f in c.laws.items():
            law = c.moment_laws[q]
            if _moment_kind(law) == f.kind:
                kept.append((c.nu, c.lam, q))
                ref = float(law.value)
                if f.kind == "plateau" and q == "Cavg":
                    continue  # the moment limit is of C^avg/C^avg_0
                if abs(f.value - ref) <= 0.01 * abs(ref):
                    same.append((c.nu, c.lam, q))
    return {"entries": sum(len(c.laws) for c in cases), "kind_kept": kept, "value_kept": same}


def sentence(cases: list[CaseResult]) -> str:
    """One sentence on what survives of the paper's table, from the numbers."""
    s = survival(cases)
    kinds = {f.kind for c in cases for f in c.laws.values()}
    plateaus = [c.laws["Cavg"].value for c in cases if c.laws["Cavg"].kind == "plateau"]
    rates = [c.laws["C0"].value for c in cases if c.laws["C0"].kind == "exp_rate"]
    kept = ", ".join(f"{QUANTITIES[q]} at ν = {nu:g}, λ = {lam:g}" for nu, lam, q in s["kind_kept"])
    text = (f"Of the {s['entries']} entries of Table 1, {len(s['kind_kept'])} keep their kind "
            f"in the particle-resolved model{' (' + kept + ')' if kept else ''} and "
            f"{len(s['value_kept'])} their value within 1 %.")
    if kinds <= {"exp_rate", "plateau"} and plateaus and rates:
        text += (f" Instead of power laws and a finite number of clusters, every case ends the "
                 f"same way: all clusters dissolve, C^(0) and C^(1) decay exponentially (rates "
                 f"{min(rates):.3g} to {max(rates):.3g}), and the mean cluster size levels off "
                 f"at {min(plateaus):.3g} to {max(plateaus):.3g} particles.")
    return text
