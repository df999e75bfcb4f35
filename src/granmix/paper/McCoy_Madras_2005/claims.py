r"""The claims of the text of McCoy & Madras (2005), checked against granmix's solutions.

Each check is a function without arguments returning a :class:`Claim`: the paper's words,
where they are, the numbers measured and a pass or fail. Their parameters are the records
of :data:`.settings.CLAIMS`. :data:`CHECKS` lists them in report order.

Local log-log slopes are least-squares slopes of ln y on ln θ
(:func:`granmix.metrics.local_slope`); a "power law" is a window where that slope is
constant.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from ... import metrics
from ...model import DimensionalModel, MixingModel
from ...solvers import solve
from . import settings as S
from .common import solve_quick


@dataclass
class Claim:
    """One claim of the paper, checked.

    Attributes
    ----------
    key : str
        Name of the check (and of its record in :data:`.settings.CLAIMS`).
    claim : str
        The paper's statement, quoted or closely paraphrased.
    source : str
        Where the paper makes it.
    passed : bool
        Whether granmix's solutions bear it out.
    summary : str
        One line with the deciding numbers.
    rows : list of dict
        The measurements behind the verdict, one dict per case.
    """

    key: str
    claim: str
    source: str
    passed: bool
    summary: str
    rows: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"key": self.key, "claim": self.claim, "source": self.source,
                "passed": bool(self.passed), "summary": self.summary, "rows": self.rows}


def _grid(theta_min: float, theta_max: float, points: int) -> np.ndarray:
    return np.concatenate([[0.0], np.geomspace(theta_min, theta_max, points)])


def _slopes(theta: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Pointwise log-log slope on θ > 0 (central differences)."""
    return np.gradient(np.log(y), np.log(theta))


@functools.lru_cache(maxsize=2)
def _fig5_solutions(family: str) -> tuple:
    """Moment ODE solutions of a ν = 1 family on θ in [1e-3, 1e6] (Figs. 5a and 5c).

    Cached: both Fig. 5 checks read them; the solutions are deterministic.
    """
    fam = S.FAMILIES[family]
    theta = _grid(1e-3, 1e6, 1201)
    return tuple(solve_quick(fam.model(curve), theta, method="moments") for curve in fam.curves)


def fig5a_maximum() -> Claim:
    """Fig. 5a: C0 has a maximum, with a power law on either side of it."""
    c = S.CLAIMS["fig5a_maximum"]
    fam = S.FAMILIES[c["family"]]
    rows, ok = [], True
    for curve, res in zip(fam.curves, _fig5_solutions(c["family"]), strict=True):
        k = int(np.argmax(res.C0))
        peak = float(res.theta[k])
        interior = 0 < k < res.theta.size - 1
        rise = metrics.local_slope(res.theta, res.C0, peak / 100, peak / 10)
        fall = metrics.local_slope(res.theta, res.C0, *c["after"])
        theory = metrics.table1(fam.nu, fam.lam)["C0"].value
        good = (interior and abs(rise - 1.0) <= c["rise_tolerance"]
                and abs(fall - theory) <= c["tolerance"])
        ok &= good
        rows.append({"case": fam.label(curve, tex=False), "theta_peak": peak,
                     "C0_peak": float(res.C0[k]), "slope_before": rise,
                     "slope_after": fall, "passed": good})
    peaks = [r["theta_peak"] for r in rows]
    rises = [r["slope_before"] for r in rows]
    falls = [r["slope_after"] for r in rows]
    return Claim(
        "fig5a_maximum",
        "For ν = 1 and λ = 0, the number concentration reaches a maximum with power law "
        "dependency on either side of the maximum.", "Results, Fig. 5a", ok,
        f"maximum at θ = {min(peaks):.3g}-{max(peaks):.3g}; slope "
        f"before (θ_max/100..θ_max/10) {min(rises):+.3f}..{max(rises):+.3f} (C0 ≈ (N−1)βθ, "
        f"+1); after (θ in [{c['after'][0]:g}, {c['after'][1]:g}]) "
        f"{min(falls):+.4f}..{max(falls):+.4f} (Table 1: −1)", rows)


def fig5c_slope() -> Claim:
    """Fig. 5c: C1 decreases with slope -2 on log-log axes."""
    c = S.CLAIMS["fig5c_slope"]
    fam = S.FAMILIES[c["family"]]
    lo, hi = c["window"]
    rows, ok = [], True
    for curve, res in zip(fam.curves, _fig5_solutions(c["family"]), strict=True):
        s = metrics.local_slope(res.theta, res.C1, lo, hi)
        at = float(np.interp(np.log(c["also_at"]), np.log(res.theta[1:]),
                             _slopes(res.theta[1:], res.C1[1:])))
        good = abs(s + 2.0) <= c["tolerance"]
        ok &= good
        rows.append({"case": fam.label(curve, tex=False), "slope": s,
                     f"slope_at_{c['also_at']:g}": at, "horizon": res.horizon,
                     "passed": good})
    s_all = [r["slope"] for r in rows]
    at_all = [r[f"slope_at_{c['also_at']:g}"] for r in rows]
    return Claim(
        "fig5c_slope",
        "The intensity of segregation (Figure 5c) decreases faster with increasing β with "
        "slope −2 on the log-log coordinates.", "Results, Fig. 5c", ok,
        f"slope over θ in [{lo:g}, {hi:g}] (the panel's last decade): "
        f"{min(s_all):.4f}..{max(s_all):.4f}; local slope at θ = {c['also_at']:g}: "
        f"{min(at_all):.3f}..{max(at_all):.3f} — the −2 is approached from above, after the "
        "validity horizon", rows)


def lambda1_independent() -> Claim:
    """λ = 1: C1 = 1/(1+θ) for any α, β, N (and ν)."""
    c = S.CLAIMS["lambda1_independent"]
    theta = _grid(1e-3, c["theta_max"], 400)
    exact = 1.0 / (1.0 + theta)
    rows, worst = [], 0.0
    for nu in c["nu"]:
        for a in c["alpha"]:
            for b in c["beta"]:
                for n in c["daughters"]:
                    m = MixingModel(**{**S.BASE, "alpha": a, "beta": b, "daughters": n,
                                       "nu": nu, "lam": 1.0})
                    res = solve(m, theta)  # the solvers' own accuracy: rtol 3e-14
                    dev = float(np.max(np.abs(res.C1 / exact - 1.0)))
                    worst = max(worst, dev)
                    rows.append({"case": f"ν = {nu:g}, α = {a:g}, β = {b:g}, N = {n}",
                                 "method": res.method, "max_rel_deviation": dev})
    ok = worst <= c["tolerance"]
    return Claim(
        "lambda1_independent",
        "The intensity of segregation, C^(1), Eq. 28, is independent of α, β, and N "
        "(Figure 4b) and also decreases as θ^−1; for λ = 1 it is independent of ν.",
        "Results, Fig. 4b", ok,
        f"{len(rows)} parameter sets (α {min(c['alpha']):g}-{max(c['alpha']):g}, β "
        f"{min(c['beta']):g}-{max(c['beta']):g}, N {min(c['daughters'])}-"
        f"{max(c['daughters'])}, ν = 0 and 1): max |C1(1+θ) − 1| = {worst:.2e} "
        f"(tolerance {c['tolerance']:g})", rows)


def _transition_case(nu, lam, quantity, params, c):
    r"""Transition time and the exponential character before and after it, for one curve.

    With the local log-log slope :math:`s = d\ln y/d\ln\theta`, the exponential character
    :math:`\chi = d\ln|s|/d\ln\theta` is 1 for :math:`e^{-k\theta}` (s = −kθ), 2 for
    :math:`e^{-k\theta^2}` and 0 for a power law. θ_t is the time after which s stays within
    ``band`` of the Table 1 exponent.
    """
    theta = _grid(c["theta_min"], c["theta_max"], c["points"])
    model = MixingModel(**{**S.BASE, "nu": nu, "lam": lam, **params})
    res = solve_quick(model, theta)
    t, y = res.theta[1:], getattr(res, quantity)[1:]
    p = metrics.table1(nu, lam)[quantity].value
    s = _slopes(t, y)
    outside = np.nonzero(np.abs(s / p - 1.0) > c["band"])[0]
    k = int(outside[-1]) + 1 if outside.size else 0
    theta_t = float(t[min(k, t.size - 1)])
    chi = np.gradient(np.log(np.abs(s)), np.log(t))
    decayed = np.nonzero(y / y[0] <= 0.5)[0]
    t_half = float(t[decayed[0]]) if decayed.size else theta_t
    early = (t >= t_half) & (t <= theta_t)
    late = (t >= 10 * theta_t) & (t <= 100 * theta_t)
    return {"theta_t": theta_t, "theta_half": t_half, "horizon": res.horizon,
            "chi_early_max": float(np.max(chi[early])) if np.any(early) else 0.0,
            "chi_late_max": float(np.max(np.abs(chi[late])))}


def _transition_table():
    c = S.CLAIMS["transition"]
    table = []
    for nu, lam, quantity in c["cases"]:
        for name in ("beta", "daughters", "alpha"):
            for v in c[name]:
                row = _transition_case(nu, lam, quantity, {name: v}, c)
                row.update({"nu": nu, "lam": lam, "quantity": quantity, "varied": name,
                            "value": v})
                table.append(row)
    return table


@functools.lru_cache(maxsize=1)
def _transition_rows() -> tuple:
    """The transition measurements, shared by :func:`transition_shape` and
    :func:`transition_time` (computed once per process; the solutions are deterministic)."""
    return tuple(_transition_table())


def transition_shape() -> Claim:
    """Early exponential, late power law: the exponential character before and after θ_t."""
    c = S.CLAIMS["transition"]
    rows = _transition_rows()
    out, ok = [], True
    for r in rows:
        exp_early = r["chi_early_max"] >= c["chi_exponential"]
        pow_late = r["chi_late_max"] <= c["chi_power"]
        ok &= exp_early and pow_late
        out.append({"case": f"ν = {r['nu']:g}, λ = {r['lam']:g}, {r['quantity']}, "
                            f"{S.SYMBOLS[r['varied']]} = {r['value']:g}",
                    "theta_half": r["theta_half"], "theta_t": r["theta_t"],
                    "chi_early_max": r["chi_early_max"], "chi_late_max": r["chi_late_max"],
                    "exponential_early": exp_early, "power_late": pow_late})
    n_early = sum(r["exponential_early"] for r in out)
    n_late = sum(r["power_late"] for r in out)
    chis = [r["chi_early_max"] for r in out]
    groups = {}
    for r, o in zip(rows, out, strict=True):
        g = f"ν = {r['nu']:g}, λ = {r['lam']:g}, {r['quantity']}"
        groups.setdefault(g, []).append(o["exponential_early"] and o["power_late"])
    failing = [f"{g} ({len(v) - sum(v)} of {len(v)})" for g, v in groups.items() if not all(v)]
    return Claim(
        "transition_shape",
        "The metrics show exponential time dependence for early time, transitioning to "
        "power-law dependence.", "Results and Discussion", ok,
        f"exponential character χ = d ln|s|/d ln θ (1: exponential, 0: power law): between "
        f"the half-decay time and θ_t its maximum is {min(chis):.2f}..{max(chis):.2f}, "
        f">= {c['chi_exponential']:g} in {n_early} of {len(out)} curves; over "
        f"[10θ_t, 100θ_t] |χ| <= {c['chi_power']:g} in {n_late} of {len(out)}"
        + (f"; not borne out for {'; '.join(failing)} — there the early decay is itself a "
           "power law (the paper says of Fig. 6b that the scale of segregation decreases in "
           "two power-law regimes)" if failing else ""), out)


def transition_time() -> Claim:
    """Decreasing β or N, or increasing α, increases the time of the transition."""
    c = S.CLAIMS["transition"]
    rows = _transition_rows()
    want = {"beta": -1, "daughters": -1, "alpha": +1}  # sign of d theta_t / d parameter
    out, ok, verdicts = [], True, []
    for nu, lam, quantity in c["cases"]:
        for name, sign in want.items():
            sel = [r for r in rows if (r["nu"], r["lam"], r["quantity"], r["varied"])
                   == (nu, lam, quantity, name)]
            ts = np.array([r["theta_t"] for r in sel])
            steps = np.sign(np.diff(ts))
            good = bool(np.all(steps == sign))
            ok &= good
            verdicts.append(good)
            out.append({"case": f"ν = {nu:g}, λ = {lam:g}, {quantity}",
                        "varied": S.SYMBOLS[name],
                        "values": [r["value"] for r in sel], "theta_t": ts.tolist(),
                        "paper": "decreases" if sign < 0 else "increases",
                        "passed": good})
    failed = [f"{r['case']} vs {r['varied']}" for r in out if not r["passed"]]
    return Claim(
        "transition_time",
        "The time of the transition to power-law dependence depends on the magnitudes of "
        "rate coefficients. Decreasing β or N or increasing α increases the time of the "
        "transition.", "Results and Discussion", ok,
        f"θ_t = time after which the local log-log slope stays within "
        f"{100 * c['band']:g}% of its Table 1 exponent; the paper's direction holds in "
        f"{sum(verdicts)} of {len(verdicts)} series"
        + (f"; not for: {'; '.join(failed)}" if failed else ""), out)


def final_cluster_number() -> Claim:
    """Eq. 37: C0_f = (N-1)β/α for ν = 0, dimensionless and dimensional."""
    c = S.CLAIMS["final_cluster_number"]
    fam = S.FAMILIES[c["family"]]
    theta = np.array([0.0, c["theta"]])
    rows, worst = [], 0.0
    for curve in (*fam.curves, *c["extra"]):
        m = fam.model(curve)
        res = solve_quick(m, theta, method="moments")
        theory = (m.daughters - 1) * m.beta / m.alpha
        err = abs(float(res.C0[-1]) / theory - 1.0)
        worst = max(worst, err)
        rows.append({"case": fam.label(curve, tex=False) + f" (N = {m.daughters}, "
                     f"α = {m.alpha:g})", "C0_final": float(res.C0[-1]), "theory": theory,
                     "rel_error": err})
    # the dimensional form (N-1)(k_b/k_a)(kappa_g/kappa_d): c0_f = C0_f m_f (Eqs. 20, 38)
    dim = DimensionalModel(kappa_d=2.0, kappa_g=5e-3, kappa_b=0.3, k_a=0.8, x_m=1.0,
                           cluster_number=0.1, cluster_mass=4000.0, daughters=3)
    res = solve_quick(dim.to_dimensionless(), theta * 10, method="moments")
    c0f = float(dim.cluster_number_concentration(res.C0[-1]))
    err_dim = abs(c0f / dim.final_cluster_number() - 1.0)
    worst = max(worst, err_dim)
    rows.append({"case": "dimensional: κ_d = 2, κ_g = 5e-3, κ_b = 0.3, k_a = 0.8, N = 3",
                 "C0_final": c0f, "theory": dim.final_cluster_number(), "rel_error": err_dim})
    ok = worst <= c["tolerance"]
    return Claim(
        "final_cluster_number",
        "The final number of tracer clusters is given by the stationary state "
        "C_f^(0) = (N−1)β/α = (N−1)(k_b/k_a)(κ_g/κ_d).", "Eq. 37", ok,
        f"C0 at θ = {c['theta']:g} against (N−1)β/α for {len(rows) - 1} parameter sets, and "
        f"c0 = C0 m_f against (N−1)κ_b/k_a once in physical units: max relative error "
        f"{worst:.1e}", rows)


def michaels_puzinauskas() -> Claim:
    """λ = 1: C1 ~ θ^-1, inside the measured range -0.7 to -1.2."""
    c = S.CLAIMS["michaels_puzinauskas"]
    lo, hi = c["range"]
    theta = _grid(1e-1, max(w[1] for w in c["windows"]), 801)
    rows, ok = [], True
    for nu in c["nu"]:
        res = solve_quick(MixingModel(**{**S.BASE, "nu": nu, "lam": 1.0}), theta)
        for w in c["windows"]:
            s = metrics.local_slope(res.theta, res.C1, *w)
            good = lo <= s <= hi
            ok &= good
            rows.append({"case": f"ν = {nu:g}, λ = 1", "window": list(w), "power": s,
                         "passed": good})
    ss = [r["power"] for r in rows]
    return Claim(
        "michaels_puzinauskas",
        "Michaels and Puzinauskas found the power on time was between −0.7 and −1.2, in "
        "general agreement with our computed results (λ = 1: C^(1) ~ θ^−1).",
        "Results, Fig. 4b", ok,
        f"power of C1 for λ = 1: {min(ss):.4f}..{max(ss):.4f} over θ in "
        + " and ".join(f"[{a:g}, {b:g}]" for a, b in c["windows"])
        + f"; inside [{lo:g}, {hi:g}]", rows)


#: The checks, in report order.
CHECKS = (fig5a_maximum, fig5c_slope, lambda1_independent, transition_shape, transition_time,
          final_cluster_number, michaels_puzinauskas)
