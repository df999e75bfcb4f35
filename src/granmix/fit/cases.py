r"""Candidate rate laws (ν, λ), their predictions, and what the data can identify.

Each candidate is a pair of mass exponents: breakage :math:`k_b \propto x^\nu` and
attachment/detachment :math:`k_{g,d} \propto x^\lambda` (Eq. 8). Its free parameters are the
time scale :math:`\tau` (:math:`t = \tau\theta`, Eq. 22), :math:`\alpha`,
:math:`(N-1)\beta` (``beta_eff``) and optionally :math:`C^{(0)}_0`; the initial mass
:math:`C^{(1)}_0 = 1` (the whole lump is tracer).

Only :math:`(N-1)\beta` enters Eqs. 23-24, so N and β are not separately identifiable from
S, the scale of segregation or the cluster number: the fit uses N = 2 internally and reports
``beta_eff``.

Exact degeneracies
------------------
With :math:`C^{(1)}_0 = 1`, Eq. 24 reads :math:`dC^{(1)}/d\theta = -C^{(1)}C^{(\lambda)}`.

* λ = 1 (any ν): :math:`C^{(1)} = 1/(1+\theta)` (Eq. 28), whatever α, β, N and
  :math:`C^{(0)}_0`. From S (or the intensity) alone only τ is identifiable.
* With :math:`C^{(0)}_0` free, substituting :math:`C^{(0)} = kC'^{(0)}` and, for λ = 0,
  :math:`\theta = \theta'/k` into Eqs. 23-24 leaves them unchanged under the maps of
  :data:`DEGENERACIES`; S and :math:`C^{avg}/C^{avg}_0 = C^{(1)}C^{(0)}_0/C^{(0)}` are
  invariant, the cluster number :math:`C^{(0)}` is not (it scales by k). So these hold
  unless ``clusters`` is measured.
* Where the initial cluster number is negligible next to the clusters breakage makes, the
  same maps hold approximately with :math:`C^{(0)}_0` fixed; the fit then reports the two
  parameters as strongly correlated and names the combination the data fix (for ν = 1,
  λ = 0 from S alone: ``beta_eff/tau^2``).
* For fractional ν or λ the attachment and detachment terms, :math:`(\xi \pm 1)^n - \xi^n`,
  break the scaling; no exact invariance is known, and near ones are found numerically
  (small singular values of the Jacobian, :mod:`granmix.fit.core`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model import MixingModel
from ..result import STOPPED_OVERFLOW, SUCCESS
from ..solvers import choose_method, declared_options, get_solver, solve
from .data import model_value

#: The four integer cases of the paper (Table 1), as (ν, λ).
DEFAULT_CASES = ((0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0))

#: Fitted parameter names, in vector order.
PARAMETERS = ("tau", "alpha", "beta_eff", "c00")

#: Exact invariances with C0_0 free (integer cases; S and scale only): the exponents of k
#: in the map p -> k^e p, the map as text, and the combinations that stay identifiable.
DEGENERACIES = {
    (0.0, 0.0): ({"tau": 1, "beta_eff": 1, "c00": 1},
                 "(tau, beta_eff, c00) -> (k tau, k beta_eff, k c00)",
                 {"alpha": {"alpha": 1}, "beta_eff/tau": {"beta_eff": 1, "tau": -1},
                  "c00/tau": {"c00": 1, "tau": -1}}),
    (1.0, 0.0): ({"tau": 1, "beta_eff": 2, "c00": 1},
                 "(tau, beta_eff, c00) -> (k tau, k^2 beta_eff, k c00)",
                 {"alpha": {"alpha": 1}, "beta_eff/tau^2": {"beta_eff": 1, "tau": -2},
                  "c00/tau": {"c00": 1, "tau": -1}}),
    (0.0, 1.0): ({"alpha": -1, "c00": 1},
                 "(alpha, c00) -> (alpha/k, k c00)",
                 {"tau": {"tau": 1}, "beta_eff": {"beta_eff": 1},
                  "alpha*c00": {"alpha": 1, "c00": 1}}),
    (1.0, 1.0): ({"alpha": -1, "beta_eff": 1, "c00": 1},
                 "(alpha, beta_eff, c00) -> (alpha/k, k beta_eff, k c00)",
                 {"tau": {"tau": 1}, "alpha*beta_eff": {"alpha": 1, "beta_eff": 1},
                  "alpha*c00": {"alpha": 1, "c00": 1}}),
}


def parse_cases(text) -> list[tuple[float, float]]:
    """``"0:0,0:1,0.5:0.667"`` → [(0.0, 0.0), (0.0, 1.0), (0.5, 0.667)], validated."""
    items = text.split(",") if isinstance(text, str) else list(text)
    out = []
    for item in items:
        if isinstance(item, str):
            item = item.strip()
            if not item:
                continue
            nu_s, sep, lam_s = item.partition(":")
            if not sep:
                raise ParameterError(f"--cases takes nu:lam pairs such as 0:1, got {item!r}")
            try:
                nu, lam = float(nu_s), float(lam_s)
            except ValueError:
                raise ParameterError(f"--cases: {item!r} is not a pair of numbers nu:lam") \
                    from None
        else:
            nu, lam = (float(v) for v in item)
        for name, v in (("nu", nu), ("lam", lam)):
            if not math.isfinite(v) or v < 0:
                raise ParameterError(f"--cases: {name} must be a finite number >= 0, got {v}")
        if (nu, lam) in out:
            raise ParameterError(f"--cases: case {nu:g}:{lam:g} given twice")
        out.append((nu, lam))
    if not out:
        raise ParameterError("--cases needs at least one nu:lam pair")
    return out


def is_integer_case(nu: float, lam: float) -> bool:
    return nu in (0.0, 1.0) and lam in (0.0, 1.0)


def case_label(nu: float, lam: float) -> str:
    return f"{nu:g}:{lam:g}"


def qmom_available() -> bool:
    """True when the quadrature method of moments (``method="qmom"``) is installed."""
    try:
        get_solver("qmom")
    except ParameterError:
        return False
    return True


def method_for(nu: float, lam: float) -> str:
    """The method :func:`~granmix.solvers.choose_method` takes for the case ν:λ."""
    return choose_method(MixingModel(nu=nu, lam=lam))


def solver_options(method: str, rtol: float, given: dict | None = None) -> dict:
    """Solver options used while fitting: no C2 for the closed forms, ``rtol`` otherwise
    (and no error-estimate rerun for QMOM); then the ``given`` options (validated by
    :func:`~granmix.solvers.validate_options`) that ``method`` declares."""
    if method == "analytic":
        out = {"second_moment": False}
    else:
        declared = get_solver(method).options
        out = {k: rtol for k in ("rtol", "atol") if k in declared}
        if "error_estimate" in declared:  # QMOM's K+1-node rerun: not needed for a fit
            out["error_estimate"] = False
    return {**out, **declared_options(method, given or {})}


def structural_parameters(nu: float, lam: float, quantities, fit_c00: bool) -> tuple[list, list]:
    """(free, absent): the parameters that enter the fitted quantities, and those that do not.

    For λ = 1 and only S or the intensity measured, :math:`C^{(1)} = 1/(1+\\theta)`
    (Eq. 28) and only τ enters.
    """
    names = ["tau", "alpha", "beta_eff"] + (["c00"] if fit_c00 else [])
    if lam == 1.0 and set(quantities) <= {"S", "intensity"}:
        return ["tau"], [n for n in names if n != "tau"]
    return names, []


def exact_degeneracy(nu: float, lam: float, quantities, free) -> tuple | None:
    """The exact invariance of :data:`DEGENERACIES` that applies, or None.

    It applies to integer cases with :math:`C^{(0)}_0` among the free parameters and no
    measured cluster number.
    """
    if "c00" not in free or "clusters" in quantities or not is_integer_case(nu, lam):
        return None
    exps, text, combos = DEGENERACIES[(nu, lam)]
    if not set(exps) <= set(free):
        return None
    return exps, text, combos


@dataclass
class Prediction:
    """Model values z of each quantity at the data times, and how many were held."""

    z: dict[str, np.ndarray]
    held: int = 0
    stopped_at: float | None = None
    status: str = "success"


def _model(nu: float, lam: float, values: dict[str, float]) -> MixingModel:
    return MixingModel(alpha=values["alpha"], beta=values["beta_eff"], daughters=2, nu=nu,
                       lam=lam, c00=values["c00"], c10=1.0)


#: For ν = 1 the relaxation rate of ln C0 near the balance of breakage and aggregation is
#: :math:`2\sqrt{\alpha (N-1)\beta C^{(1)}} \le 2\sqrt{\alpha (N-1)\beta}` (Eq. 23); an
#: explicit integrator needs about a fifth of that rate times θ_max in steps. Above this
#: product the problem is stiff and is solved by the scalar moment solver (LSODA) instead.
STIFF_SPAN = 3e4
#: Most LSODA steps between two output times of a stiff set (:func:`_predict_stiff`).
STIFF_MXSTEP = 100_000
#: z of each quantity from the moments of :func:`granmix.solve_batch`.
_BATCH_FIELDS = {"S": "C1", "intensity": "C1", "scale": "Cavg_norm", "clusters": "C0"}


def is_stiff(model: MixingModel, theta_max: float) -> bool:
    """Whether the moment ODEs of ``model`` to ``theta_max`` are stiff (:data:`STIFF_SPAN`)."""
    return theta_max * 2.0 * math.sqrt(model.alpha_eff * model.beta_eff) > STIFF_SPAN


def predict(nu: float, lam: float, values: dict[str, float], t: np.ndarray, quantities,
            method: str, options: dict) -> Prediction:
    r"""Solve the case at times ``t`` (θ = t/τ) and return the fitted variables.

    ``values`` holds tau, alpha, beta_eff and c00. Where a solver stops before the last
    θ (QMOM past its horizon, a moment overflow), the points after the stop are predicted
    as the last computed value and counted in ``held``. The moment ODEs (ν = 1) go through
    :func:`predict_batch`.
    """
    if method == "moments":
        return predict_batch(nu, lam, [values], [t], quantities, method, options)[0]
    return _predict_one(_model(nu, lam, values), np.asarray(t, dtype=float) / values["tau"],
                        quantities, method, options)


def _predict_one(model, theta, quantities, method, options) -> Prediction:
    """One solve of :func:`granmix.solve` on ``theta``, with the rows past a stop held."""
    result = solve(model, theta, method=method, **options)
    n = len(result.theta)
    if n == 0:
        raise ParameterError("the solver returned no rows")
    return _held({q: np.asarray(model_value(q, result), dtype=float) for q in quantities},
                 theta, n, result.status)


def _held(z: dict, theta: np.ndarray, n: int, status: str) -> Prediction:
    """The first n rows of z, and the last of them repeated to the size of ``theta``."""
    if n < theta.size:
        z = {q: np.concatenate([v[:n], np.full(theta.size - n, v[n - 1])])
             for q, v in z.items()}
    return Prediction(z=z, held=theta.size - n,
                      stopped_at=float(theta[n]) if n < theta.size else None, status=status)


def predict_batch(nu: float, lam: float, values_list, t_list, quantities, method: str,
                  options: dict) -> list[Prediction]:
    r""":func:`predict` for many parameter sets of one case at once.

    For the moment ODEs (``method="moments"``, ν = 1) the sets are integrated in one call of
    :func:`granmix.solve_batch` (the compiled Dormand-Prince 5(4) integrator of Eqs. 23-24
    in log variables, at ``options["rtol"]``) on the union of their θ = t/τ grids; each set
    then reads its own θ. Stiff sets (:func:`is_stiff`), moment solves given options other
    than the tolerances (``--option integrator=...``) and other methods are solved one after
    the other by :func:`granmix.solve`.
    """
    models = [_model(nu, lam, v) for v in values_list]
    thetas = [np.asarray(t, dtype=float) / v["tau"] for v, t in zip(values_list, t_list,
                                                                   strict=True)]
    compiled = method == "moments" and set(options) <= {"rtol", "atol"}  # no other option
    batch = [i for i, (m, th) in enumerate(zip(models, thetas, strict=True))
             if compiled and not is_stiff(m, float(th[-1]))]
    out: list[Prediction | None] = [None] * len(models)
    if batch:
        from ..solvers.batch import solve_batch

        grid = np.unique(np.concatenate([thetas[i] for i in batch]))
        ds = solve_batch([models[i] for i in batch], grid, method="moments",
                         rtol=options.get("rtol", 1e-9), second_moment=False)
        arrays = {name: ds[name].values for name in {_BATCH_FIELDS[q] for q in quantities}}
        for row, i in enumerate(batch):
            cols = np.searchsorted(grid, thetas[i])
            z = {q: arrays[_BATCH_FIELDS[q]][row, cols] for q in quantities}
            bad = np.zeros(thetas[i].size, dtype=bool)
            for v in z.values():
                bad |= ~np.isfinite(v)
            n = int(np.argmax(bad)) if bad.any() else thetas[i].size
            if n == 0:
                raise ParameterError("the moments overflow the floating-point range at the "
                                     "first theta")
            out[i] = _held(z, thetas[i], n, SUCCESS if not bad.any() else STOPPED_OVERFLOW)
    for i, m in enumerate(models):
        if out[i] is None:
            stiff = _predict_stiff(m, thetas[i], quantities, options) if compiled else None
            out[i] = stiff or _predict_one(m, thetas[i], quantities, method, options)
    return out


def _predict_stiff(model: MixingModel, theta: np.ndarray, quantities,
                   options: dict) -> Prediction | None:
    r"""A stiff set of the moment ODEs by LSODA in compiled code (``scipy.integrate.odeint``).

    The same equations, variables and method as the moment solver
    (:class:`~granmix.solvers.moments.MomentSystem`, LSODA at ``options["rtol"]``), but
    stepped by ODEPACK itself rather than in Python, about three times faster. There are no
    events: this serves the fit's sets, C1_0 = 1 with ν = 1 (no dispersal, no C2), where
    the horizon is not needed; a moment leaving the float range holds the rest, as for the
    batch. None where it does not apply or LSODA reports a failure (then the moment solver
    is used).
    """
    from scipy.integrate import odeint

    from ..solvers.moments import MomentSystem

    system = MomentSystem(model)
    if system.has_c2 or system.i_disp is not None or theta.size == 0 or theta[0] < 0:
        return None
    rtol = options.get("rtol", 1e-9)
    grid = np.concatenate([[0.0], theta])
    with warnings.catch_warnings(record=True) as caught, np.errstate(
            over="ignore", under="ignore", invalid="ignore"):
        warnings.simplefilter("always")
        y, info = odeint(system.rhs, system.initial_state(), grid, tfirst=True, rtol=rtol,
                         atol=options.get("atol", rtol), mxstep=STIFF_MXSTEP,
                         full_output=True)
        if caught or info["message"] != "Integration successful.":
            return None
        log_c0, log_c1, _ = system.log_moments(y[1:].T)
        c0, c1 = np.exp(log_c0), np.exp(log_c1)
        fields = {"C1": c1, "C0": c0, "Cavg_norm": np.exp(log_c1 - log_c0) / model.cavg0}
    z = {q: np.asarray(fields[_BATCH_FIELDS[q]], dtype=float) for q in quantities}
    bad = np.zeros(theta.size, dtype=bool)
    for v in z.values():
        bad |= ~np.isfinite(v)
    n = int(np.argmax(bad)) if bad.any() else theta.size
    if n == 0:
        return None
    return _held(z, theta, n, SUCCESS if not bad.any() else STOPPED_OVERFLOW)
