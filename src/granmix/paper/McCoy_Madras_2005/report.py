"""Tables and report of the reproduction: table1.csv, table1.md, index.html, summary.json.

Every writer takes the :class:`~.simulation.PaperRun` of :func:`.simulation.run` and writes
one file atomically (:func:`granmix.io.atomic_write_text`). The HTML report is
self-contained: the figures are embedded as base64 PNG, and nothing is read from outside the
package (the typo list is :data:`.settings.TYPOS`).
"""

from __future__ import annotations

import base64
import html
import platform
from pathlib import Path

import numpy as np

from ... import io
from . import particle_resolved as PR
from . import settings as S
from .figures import panel_caption

QUANTITY_TEXT = {"C0": "C^(0)", "C1": "C^(1)", "Cavg_norm": "C^avg/C^avg_0"}
KIND_TEXT = {"power": "exponent", "exp_rate": "decay rate", "limit": "limit"}

HORIZON_NOTE = (
    "A dot on each curve marks its validity horizon, the θ where the mean cluster size "
    "C^avg = C^(1)/C^(0) falls below one particle. The moment equations treat cluster mass "
    "as continuous, so past that point they describe clusters lighter than one particle: the "
    "model no longer describes whole particles, and the paper's remark that the discrete "
    "nature of granular systems places an upper limit on θ applies there.")

TABLE1_NOTE = (
    "The laws of Table 1 are properties of the moment equations, reached only far past the "
    "validity horizon (θ ≈ 190-1140 at the base parameters): the local slope of C^(1) for "
    "ν = 1, λ = 0 is still about −1.95 at θ = 10³. They are therefore measured over "
    "θ ∈ [10⁴, 10⁶] (power laws, least-squares slope of ln y on ln θ) and θ ∈ [10⁴, 10⁵] "
    "(exponentials, slope of ln y on θ; the values underflow beyond), with limits read at the "
    "end of the window. This range lies beyond the point where clusters hold whole particles.")


def versions() -> dict:
    """Versions of Python and of the packages the reproduction used."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for name in ("granmix", "numpy", "scipy", "matplotlib", "pandas", "tqdm"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:  # pragma: no cover - all are dependencies
            out[name] = None
    return out


def parameters() -> dict:
    """The run's parameter data (from :mod:`.settings`), JSON-ready."""
    return {
        "base": dict(S.BASE),
        "families": {name: {"nu": f.nu, "lam": f.lam, "fixed": f.fixed,
                            "curves": list(f.curves), "method": f.method,
                            "fractional_method": f.fractional_method, "note": f.note}
                     for name, f in S.FAMILIES.items()},
        "figures": {key: {"number": f.number, "caption": f.caption,
                          "extension": f.extension,
                          "panels": [{"letter": p.letter, "family": p.family,
                                      "quantity": p.quantity, "xscale": p.xscale,
                                      "yscale": p.yscale, "theta_min": p.theta_min,
                                      "theta_max": p.theta_max, "ylim": p.ylim,
                                      "points": p.points} for p in f.panels]}
                    for key, f in S.FIGURES.items()},
        "table1": {"cases": [list(c) for c in S.TABLE1_CASES],
                   "windows": dict(S.TABLE1_WINDOWS), "tolerance": dict(S.TABLE1_TOLERANCE),
                   "grid": dict(S.TABLE1_GRID), "method": "moments"},
        "claims": {k: v for k, v in S.CLAIMS.items()},
    }


# --- Table 1 ----------------------------------------------------------------------------
def table1_csv(run) -> str:
    """``nu,lam,quantity,kind,theory,measured`` at full precision."""
    rows = run.table1
    return io.table_to_csv({
        "nu": np.array([r.nu for r in rows]), "lam": np.array([r.lam for r in rows]),
        "quantity": [r.quantity for r in rows], "kind": [r.kind for r in rows],
        "theory": np.array([r.theory for r in rows]),
        "measured": np.array([r.measured for r in rows])})


def table1_markdown(run) -> str:
    """Table 1 for people: the law, its value and the measurement, one row per cell."""
    lines = ["# Table 1 of McCoy & Madras (2005), measured by granmix", "",
             "Long-time laws at the base parameters (N = 2, α = 10, β = 0.05, "
             "C0_0 = 1e-4, C1_0 = 1), measured from the moment ODE solution.", "",
             "| ν | λ | quantity | law | kind | theory | measured | window (θ) | error | "
             "agrees |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in run.table1:
        err = f"{r.error:.2g}" + (" (abs)" if r.kind == "power" else " (rel)")
        lines.append(f"| {r.nu:g} | {r.lam:g} | {QUANTITY_TEXT[r.quantity]} | {r.law} | "
                     f"{KIND_TEXT[r.kind]} | {r.theory:.6g} | {r.measured:.6g} | "
                     f"[{r.window[0]:g}, {r.window[1]:g}] | {err} | "
                     f"{'yes' if r.passed else 'no'} |")
    lines += ["", TABLE1_NOTE, ""]
    return "\n".join(lines)


def table1_particle_resolved_csv(run) -> str:
    """``nu,lam,quantity,kind,value,window_lo,window_hi``: Table 1's laws in the
    particle-resolved model (kind: power, exp_rate or plateau; C^avg in particles)."""
    rows = PR.rows(run.particle_resolved)
    return io.table_to_csv({k: (np.array([r[k] for r in rows]) if k not in ("quantity", "kind")
                                else [r[k] for r in rows])
                            for k in ("nu", "lam", "quantity", "kind", "value", "window_lo",
                                      "window_hi")})


PR_KIND_TEXT = {"power": "power law, exponent", "exp_rate": "exponential, rate",
                "plateau": "levels off at", "limit": "levels off at"}

PR_NOTE = (
    "Particle-resolved: the integer-size population balance (method discrete, sectional) at "
    "the paper's base parameters and C^avg_0 = 10^4. Each late window ends where C^(0) has "
    "fallen to 1e-20 of its maximum and spans a factor 3 in θ; a quantity levels off when "
    "ln y varies by less than 1e-3 there, and is otherwise a power law or an exponential, "
    "whichever straight line (ln y against ln θ or against θ) fits better. C^avg is in "
    "particles; the moment model's entry for it is Table 1's law for C^avg/C^avg_0. Once "
    "clusters are rare, aggregation stops and S = C^(1)_0: what is left is linear in the "
    "cluster numbers, and its leading eigenpair makes every C_i decay at one rate and fixes "
    "the mean cluster size.")


PR_SHAPE_TEXT = {"power": "a power law", "exp_rate": "an exponential", "plateau": "flat"}


def _pr_kmc_cell(c, info) -> str:
    """One law's finite-batch check, as HTML (the text escaped, the verdict marked up)."""
    if c is None:
        return "—"
    text = (f"θ ∈ [{c.window[0]:.4g}, {c.window[1]:.4g}] ({info['clusters_per_batch'][0]:.0f} "
            f"→ {info['clusters_per_batch'][1]:.0f} clusters per batch): kmc {c.kmc:.4g} ± "
            f"{c.se:.2g}, discrete {c.discrete:.4g} (z = {c.z:+.2f}, ")
    shape = f"); the discrete curve there is {PR_SHAPE_TEXT[c.discrete_kind]}"
    return _e(text) + _verdict(c.agrees, "agrees", "differs") + _e(shape)


def _table1_pr_html(run) -> str:
    cases = run.particle_resolved
    if not cases:
        return ("<p>Not measured in this run (the particle-resolved section runs with the "
                "checks of the text).</p>")
    cfg = S.TABLE1_PARTICLE_RESOLVED["kmc"]
    body = ""
    for c in cases:
        checks = {k.quantity: k for k in c.kmc}
        for q, f in c.laws.items():
            law = c.moment_laws[q]
            body += (f"<tr><td>{c.nu:g}</td><td>{c.lam:g}</td><td>{_e(PR.QUANTITIES[q])}</td>"
                     f"<td>{_e(law.text)} ({_e(PR_KIND_TEXT[law.kind])} {law.value:.6g})</td>"
                     f"<td>{_e(PR_KIND_TEXT[f.kind])} {f.value:.6g}</td>"
                     f"<td>[{f.window[0]:.4g}, {f.window[1]:.4g}]</td>"
                     f"<td>{_pr_kmc_cell(checks.get(q), c.kmc_info)}</td></tr>")
    dep = ""
    for c in cases:
        cells = ""
        for d in c.departures:
            if d["theta"] is None:
                cells += "<td>never</td>"
                continue
            extra = (f" (coarser sections: {d['theta_coarse']:.4g}); C^avg there "
                     f"{d['cavg_discrete']:.4g} discrete, {d['cavg_moments']:.4g} moments"
                     if "cavg_discrete" in d else "")
            cells += f"<td>{d['theta']:.4g}{_e(extra)}</td>"
        h = run.horizons.get(f"nu={c.nu:g},lam={c.lam:g}")
        dep += (f"<tr><td>{c.nu:g}</td><td>{c.lam:g}</td>{cells}"
                f"<td>{'—' if h is None else f'{h:.4g}'}</td></tr>")
    heads = "".join(f"<th>θ where C^(0) departs by {lv:.0%}</th>"
                    for lv in S.TABLE1_PARTICLE_RESOLVED["departures"])
    n_ok = sum(k.agrees for c in cases for k in c.kmc)
    n_k = sum(len(c.kmc) for c in cases)
    mc = (f"Finite batch: the ensemble mean of {cfg['runs']} exact stochastic runs (kmc) of "
          f"P = {cfg['particles']:.0e} tracers (100 initial clusters of 10^4), over the "
          f"window where the discrete model holds {cfg['counts'][0]:g} down to "
          f"{cfg['counts'][1]:g} clusters per batch (later, a batch has lost its clusters). "
          f"The late law of the discrete model is measured the same way on both curves (the "
          f"window may come before the curve has reached that law); the Monte "
          f"Carlo error is the standard error over {cfg['bootstrap']} bootstrap resamples of "
          f"the runs, and 'agrees' means within {cfg['z_max']:g} of them: {n_ok} of {n_k}.")
    return (f"<p><b>{_e(PR.sentence(cases))}</b></p><table><tr><th>ν</th><th>λ</th>"
            f"<th>quantity</th><th>moment model (Table 1)</th><th>particle-resolved</th>"
            f"<th>window (θ)</th><th>check against kmc</th></tr>{body}</table>"
            f"<p class='note'>{_e(PR_NOTE)}</p><p class='note'>{_e(mc)}</p>"
            f"<p>Where the particle-resolved C^(0) leaves the moment model, beside the moment "
            f"model's validity horizon (C^avg = 1):</p><table><tr><th>ν</th><th>λ</th>{heads}"
            f"<th>moment horizon</th></tr>{dep}</table>")


# --- HTML ---------------------------------------------------------------------------------
_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1300px;
margin:1.5em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.5em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f3f3f3}.pass{color:#0a6a0a;font-weight:bold}.fail{color:#8a4b00;font-weight:bold}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.9em;color:#333}.note{background:#f7f7e8;padding:.5em .8em;
border-left:4px solid #cc9}code{background:#f3f3f3;padding:0 .2em}
details{margin:.3em 0}summary{cursor:pointer}
"""


def _e(x) -> str:
    return html.escape(str(x))


def _verdict(ok: bool, yes: str = "borne out", no: str = "not borne out by the equations") -> str:
    """A claim's verdict: the equations bear it out, or they do not (not a tool failure)."""
    return f'<span class="pass">{yes}</span>' if ok else f'<span class="fail">{no}</span>'


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    if v is None:
        return "—"
    return str(v)


def _rows_table(rows: list[dict]) -> str:
    if not rows:
        return ""
    keys = list(rows[0])
    head = "".join(f"<th>{_e(k)}</th>" for k in keys)
    body = "".join("<tr>" + "".join(f"<td>{_e(_fmt(r.get(k)))}</td>" for k in keys) + "</tr>"
                   for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _figure_html(run, key, files, out_dir) -> str:
    spec = S.FIGURES[key]
    name = ("Figure " if not spec.extension else "Extension ") + spec.number
    skipped = run.figure_skipped(key)
    if skipped:
        return (f"<h3>{_e(name)}</h3><p class='note'>Not drawn: {_e(skipped)}</p>")
    png = Path(out_dir) / f"{key}.png"
    data = base64.b64encode(png.read_bytes()).decode("ascii")
    panels = "<br>".join(_e(panel_caption(p)) for p in spec.panels)
    links = " · ".join(f'<a href="{_e(Path(p).name)}">{fmt.upper()}</a>'
                       for fmt, p in files.get(key, {}).items())
    stops = [f"{c.label.replace('$', '')} stopped at θ = {c.stopped_at:.4g} ({c.status})"
             for fam in spec.families for c in run.families[fam].curves
             if c.stopped_at is not None]
    stop_text = ("<br>× marks where a solver stopped before the end of its grid: "
                 + _e("; ".join(stops)) + ".") if stops else ""
    return (f"<h3>{_e(name)}</h3><figure><img alt='{_e(name)}' "
            f"src='data:image/png;base64,{data}'><figcaption><b>{_e(name)}.</b> "
            f"{_e(spec.caption)}<br>{panels}<br>● validity horizon: the mean cluster size "
            f"C^avg falls below one particle; past it the moment model no longer describes "
            f"whole particles.{stop_text}<br>Files: "
            f"{links}</figcaption></figure>")


def _table1_html(run) -> str:
    cases = S.TABLE1_CASES
    head = "".join(f"<th>ν = {nu:g}, λ = {lam:g}</th>" for nu, lam in cases)
    body = ""
    for q in ("C0", "C1", "Cavg_norm"):
        cells = ""
        for nu, lam in cases:
            r = next(r for r in run.table1 if (r.nu, r.lam, r.quantity) == (nu, lam, q))
            cells += (f"<td>{_e(r.law)}<br>theory {KIND_TEXT[r.kind]} {r.theory:.6g}<br>"
                      f"measured {r.measured:.6g}<br>"
                      f"{_verdict(r.passed, 'agrees', 'outside the tolerance')} "
                      f"(error {r.error:.2g})</td>")
        body += f"<tr><th>{_e(QUANTITY_TEXT[q])}</th>{cells}</tr>"
    hz = "".join(f"<tr><td>{_e(k)}</td><td>{v:.6g}</td></tr>"
                 for k, v in run.horizons.items() if v is not None)
    return (f"<table><tr><th></th>{head}</tr>{body}</table><p class='note'>{_e(TABLE1_NOTE)}"
            f"</p><p>Validity horizons of these solutions (C^avg = 1):</p>"
            f"<table><tr><th>case</th><th>θ</th></tr>{hz}</table>")


def _parameters_html() -> str:
    rows = ""
    for fig in S.FIGURES.values():
        for p in fig.panels:
            fam = S.FAMILIES[p.family]
            values = "; ".join(fam.label(c, tex=False) for c in fam.curves)
            rows += (f"<tr><td>{_e(fig.number)}{_e(p.letter)}</td><td>{_e(p.family)}</td>"
                     f"<td>{_e(QUANTITY_TEXT[p.quantity])}</td><td>{_e(fam.describe_fixed())}"
                     f"</td><td>{_e(values)}</td><td>{_e(p.axes_text)}, θ ≤ {p.theta_max:g}"
                     f"</td></tr>")
    base = ", ".join(f"{S.SYMBOLS[k]} = {v:g}" for k, v in S.BASE.items())
    return (f"<p>Base parameters: {_e(base)}; fragmentation kernel: power-law product, "
            f"q = 1 (only (N−1)β enters C^(0) and C^(1)). Methods: closed forms "
            f"(Eqs. 28-33) for ν = 0, the moment ODEs (Eqs. 23-27, 34-36; LSODA in log "
            f"variables, rtol = atol = 1e-12) for ν = 1 and for Table 1, the quadrature "
            f"method of moments for λ = 2/3.</p><table><tr><th>panel</th><th>family</th>"
            f"<th>quantity</th><th>fixed</th><th>curves</th><th>axes</th></tr>{rows}</table>")


def _claims_html(run) -> str:
    if not run.claims:
        return "<p>Not checked in this run (<code>claims=False</code>).</p>"
    rows = ""
    for c in run.claims:
        rows += (f"<tr><td>{_verdict(c.passed)}</td><td>{_e(c.source)}</td><td>"
                 f"<i>{_e(c.claim)}</i></td><td>{_e(c.summary)}<details><summary>"
                 f"{len(c.rows)} measurements</summary>{_rows_table(c.rows)}</details>"
                 f"</td></tr>")
    return ("<table><tr><th>verdict</th><th>where</th><th>the paper says</th>"
            f"<th>granmix measures</th></tr>{rows}</table>")


def _typos_html() -> str:
    rows = "".join(f"<tr><td>{_e(w)}</td><td>{_e(p)}</td><td>{_e(c)}</td><td>{_e(r)}</td></tr>"
                   for w, p, c, r in S.TYPOS)
    return ("<p>Where the printed paper (as extracted) has typos; granmix follows the "
            "derivations.</p><table><tr><th>where</th><th>printed</th><th>correct</th>"
            f"<th>why</th></tr>{rows}</table>")


def index_html(run, files: dict, out_dir, timings: dict) -> str:
    """The self-contained HTML report."""
    n_t1 = sum(r.passed for r in run.table1)
    n_cl = sum(c.passed for c in run.claims)
    ver = versions()
    figs = "".join(_figure_html(run, key, files, out_dir) for key in run.figures)
    tim = ", ".join(f"{k} {v:.1f} s" for k, v in timings.items())
    pr_link = (' <a href="table1_particle_resolved.csv">table1_particle_resolved.csv</a>,'
               if run.particle_resolved else "")
    claims_text = (f"Claims of the text: {n_cl} of {len(run.claims)} borne out."
                   if run.claims else "The claims of the text were not checked in this run.")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>granmix: McCoy &amp; Madras (2005)
reproduced</title><style>{_CSS}</style></head><body>
<h1>Cluster kinetics of granular mixing — the paper reproduced</h1>
<p>{_e(S.CITATION)}: Figures 2-6 and Table 1 recomputed by granmix {_e(ver['granmix'])}
from its own solvers, with the claims of the text checked.
Table 1: {n_t1} of {len(run.table1)} cells within tolerance.
{claims_text}</p>
<p class="note">{_e(HORIZON_NOTE)}</p>
<h2>Figures</h2>{figs}
<h2>Table 1: long-time behaviour</h2>{_table1_html(run)}
<h2>Table 1 in the particle-resolved model</h2>{_table1_pr_html(run)}
<h2>Claims of the text, checked</h2>{_claims_html(run)}
<h2>Parameters</h2>{_parameters_html()}
<h2>Typos in the printed paper</h2>{_typos_html()}
<h2>This run</h2><p>Versions: {_e(', '.join(f'{k} {v}' for k, v in ver.items()))}.
Timings: {_e(tim)}. Files: <a href="table1.csv">table1.csv</a>,{pr_link}
<a href="table1.md">table1.md</a>, <a href="summary.json">summary.json</a>.</p>
</body></html>
"""


def summary(run, files: dict, timings: dict) -> dict:
    """The run's parameters, package versions, timings and numbers (JSON-ready)."""
    return {"source": S.SOURCE, "citation": S.CITATION, "versions": versions(),
            "parameters": parameters(), "timings_s": timings,
            "files": sorted(Path(p).name for v in files.values() for p in v.values())
            + ["index.html", "summary.json", "table1.csv", "table1.md"]
            + (["table1_particle_resolved.csv"] if run.particle_resolved else []),
            "passed": {"table1": all(r.passed for r in run.table1),
                       "table1_particle_resolved_kmc": [k.agrees for c in run.particle_resolved
                                                        for k in c.kmc],
                       "claims": {c.key: c.passed for c in run.claims}},
            "numbers": run.numbers()}


def write_tables(run, out_dir) -> None:
    """table1.csv and table1.md (and table1_particle_resolved.csv when measured)."""
    out = Path(out_dir)
    io.atomic_write_text(out / "table1.csv", table1_csv(run))
    io.atomic_write_text(out / "table1.md", table1_markdown(run))
    if run.particle_resolved:
        io.atomic_write_text(out / "table1_particle_resolved.csv",
                             table1_particle_resolved_csv(run))


def write_report(run, files: dict, out_dir, timings: dict) -> dict:
    """index.html and summary.json; returns the summary."""
    out = Path(out_dir)
    io.atomic_write_text(out / "index.html", index_html(run, files, out, timings))
    summ = summary(run, files, timings)
    io.atomic_write_text(out / "summary.json", io.to_json(summ))
    return summ
