r"""Physical units end to end: a mixer in SI units, solved against seconds.

:class:`~granmix.model.DimensionalModel` holds the paper's rate coefficients and converts them
with Eq. 22 (and back with Eqs. 37-39). This module adds what a process engineer needs around
it:

* :func:`mixer` builds a :class:`DimensionalModel` from the quantities one measures: the
  particles' size and density (or mass), the tracer lump (particles per lump, how many lumps),
  the bulk volume and the four rate coefficients, all in SI units;
* :func:`solve_dimensional` solves it on a grid of seconds (``granmix.solve(model, t=...)``
  calls it), and the result carries ``t`` [s] and the dimensional concentrations beside θ;
* :func:`dimensional_from` is the reverse of Eq. 22: physical coefficients that give a chosen
  :class:`~granmix.model.MixingModel`;
* :func:`check_measures` warns when the dimensionless initial state makes the paper's mixing
  measures meaningless.

Notes
-----
With Eq. 22 (corrected as in :mod:`granmix.model`): :math:`\theta = t\kappa_d x_m^\lambda`,
:math:`m^{(0)}_f = \kappa_d/\kappa_g`, :math:`C^{(0)}_0 = c^{(0)}_0/m^{(0)}_f` and
:math:`C^{(1)}_0 = c^{(0)}_0 c^{avg}_0/(m^{(0)}_f x_m)`. The mixing effectiveness
:math:`S = C^{(1)}_0 - C^{(1)}` (Eqs. 15, 16, 26) runs from 0 to 1 only when
:math:`C^{(1)}_0 = 1`, that is when the final free-particle concentration
:math:`m^{(0)}_f = \kappa_d/\kappa_g` equals the tracer particles per volume: then full mixing
frees every tracer. With any other :math:`\kappa_d/\kappa_g`, S is bounded by
:math:`C^{(1)}_0` (below 1), or never reaches 1 (above 1; for λ = 0 the clusters keep
:math:`C^{(1)}_0 - 1`). :func:`mixer` therefore derives :math:`\kappa_g` from the bulk volume
unless it is given, and :func:`check_measures` warns when it is given inconsistently.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .errors import ParameterError
from .model import DimensionalModel, MixingModel, check_real
from .result import declare_column

#: Relative departure of C^(1)_0 from 1 above which :func:`check_measures` warns.
C10_TOLERANCE = 0.01

#: Column names, units and long names of the dimensional columns a solve adds.
PHYSICAL_COLUMNS = {
    "t": ("s", "time"),
    "c0": ("m-3", "number concentration of tracer clusters c^(0)"),
    "c1": ("kg m-3", "mass concentration of tracer clusters c^(1)"),
    "m0": ("m-3", "number concentration of free tracer particles m^(0)"),
}


class PhysicalUnitsWarning(UserWarning):
    """The physical inputs give a dimensionless state where a mixing measure loses its meaning."""


def sphere_mass(diameter: float, density: float) -> float:
    """Mass x_m [kg] of a sphere of ``diameter`` [m] and ``density`` [kg/m³]."""
    d = check_real("particle diameter [m]", diameter, minimum=0.0, strict=True)
    rho = check_real("particle density [kg/m^3]", density, minimum=0.0, strict=True)
    return rho * math.pi * d ** 3 / 6.0


def mixer(*, lump_size: float, bulk_volume: float, kappa_d: float, kappa_b: float,
          k_a: float, kappa_g: float | None = None, particle_mass: float | None = None,
          particle_diameter: float | None = None, particle_density: float | None = None,
          lumps: float = 1.0, nu: float = 0.0, lam: float = 0.0, daughters: int = 2,
          kernel: str = "product", q: float = 1.0) -> DimensionalModel:
    r"""A :class:`DimensionalModel` of a batch mixer described in SI units.

    Parameters
    ----------
    lump_size : float
        Tracer particles in each initial lump (the initial cluster size, Eq. 13).
    bulk_volume : float
        Volume of the bed the tracers mix into [m³].
    kappa_d : float
        Detachment coefficient :math:`\kappa_d` [1/(s kg^λ)]: a cluster of mass x loses
        particles at the rate :math:`\kappa_d x^\lambda` (Eq. 8).
    kappa_b : float
        Breakage coefficient :math:`\kappa_b` [1/(s kg^ν)] (rate :math:`\kappa_b x^\nu`).
    k_a : float
        Aggregation coefficient :math:`k_a` [m³/s] per cluster number concentration.
    kappa_g : float, optional
        Attachment coefficient :math:`\kappa_g` [m³/(s kg^λ)]. By default
        :math:`\kappa_d V/(\text{lumps}\cdot\text{lump size})`, so that the final free-particle
        concentration :math:`m^{(0)}_f = \kappa_d/\kappa_g` (Eq. 21, corrected) is the tracer
        concentration and :math:`C^{(1)}_0 = 1`, as in the paper.
    particle_mass : float, optional
        Mass of one particle x_m [kg]; or give ``particle_diameter`` [m] and
        ``particle_density`` [kg/m³] of spheres.
    lumps : float
        Number of initial lumps in the bed (default 1).
    nu, lam, daughters, kernel, q
        As in :class:`~granmix.model.MixingModel`.
    """
    if particle_mass is None:
        if particle_diameter is None or particle_density is None:
            raise ParameterError("give the particle mass, or its diameter and density")
        x_m = sphere_mass(particle_diameter, particle_density)
    else:
        if particle_diameter is not None or particle_density is not None:
            raise ParameterError("give the particle mass or its diameter and density, not both")
        x_m = check_real("particle mass [kg]", particle_mass, minimum=0.0, strict=True)
    size = check_real("lump size [particles]", lump_size, minimum=0.0, strict=True)
    if size < 1:
        raise ParameterError(f"lump size must be at least one particle, got {size:g}")
    n_lumps = check_real("lumps", lumps, minimum=0.0, strict=True)
    volume = check_real("bulk volume [m^3]", bulk_volume, minimum=0.0, strict=True)
    kd = check_real("kappa_d", kappa_d, minimum=0.0, strict=True)
    if kappa_g is None:
        kappa_g = kd * volume / (n_lumps * size)
    return DimensionalModel(kappa_d=kd, kappa_g=kappa_g, kappa_b=kappa_b, k_a=k_a, x_m=x_m,
                            cluster_number=n_lumps / volume, cluster_mass=size * x_m,
                            nu=nu, lam=lam, daughters=daughters, kernel=kernel, q=q)


def dimensional_from(model: MixingModel, *, x_m: float, kappa_d: float,
                     free_particles_final: float) -> DimensionalModel:
    r"""Physical coefficients that give ``model`` under Eq. 22: the reverse conversion.

    The dimensionless model fixes ratios only; the particle mass ``x_m`` [kg], the detachment
    coefficient ``kappa_d`` [1/(s kg^λ)] (the time scale, θ = t κ_d x_m^λ) and the final
    free-particle concentration :math:`m^{(0)}_f` [1/m³] choose the units. Then
    :math:`\kappa_g = \kappa_d/m^{(0)}_f`, :math:`k_a = \alpha\kappa_g x_m^\lambda`,
    :math:`\kappa_b = \beta\kappa_d x_m^{\lambda-\nu}`, :math:`c^{(0)}_0 = C^{(0)}_0 m^{(0)}_f`
    and :math:`c^{avg}_0 = x_m C^{(1)}_0/C^{(0)}_0` (Eqs. 13, 22, 38).
    """
    x_m = check_real("x_m", x_m, minimum=0.0, strict=True)
    kd = check_real("kappa_d", kappa_d, minimum=0.0, strict=True)
    mf = check_real("free_particles_final", free_particles_final, minimum=0.0, strict=True)
    kg = kd / mf
    return DimensionalModel(
        kappa_d=kd, kappa_g=kg, kappa_b=model.beta * kd * x_m ** (model.lam - model.nu),
        k_a=model.alpha * kg * x_m ** model.lam, x_m=x_m,
        cluster_number=model.c00 * mf, cluster_mass=x_m * model.c10 / model.c00,
        nu=model.nu, lam=model.lam, daughters=model.daughters, kernel=model.kernel,
        q=model.q)


def check_measures(dimensional: DimensionalModel, model: MixingModel | None = None) -> list[str]:
    """Warn (:class:`PhysicalUnitsWarning`) where the initial state voids a mixing measure:
    :math:`C^{(1)}_0` off 1 by more than :data:`C10_TOLERANCE` (S is then not a 0 → 1
    measure), or initial clusters of fewer than two particles.

    Returns the messages. A lump lighter than one particle (C^avg_0 < 1) is refused with a
    :class:`~granmix.errors.ParameterError`: the model's clusters are made of particles.
    """
    m = model if model is not None else dimensional.to_dimensionless()
    if dimensional.cluster_mass < dimensional.x_m * (1 - 1e-12):
        raise ParameterError(
            f"initial cluster mass {dimensional.cluster_mass:g} kg is below one particle "
            f"({dimensional.x_m:g} kg): C^avg_0 = C1_0/C0_0 = {m.cavg0:g} particles")
    messages = []
    tracers = dimensional.cluster_number * dimensional.cluster_mass / dimensional.x_m
    if abs(m.c10 - 1.0) > C10_TOLERANCE:
        mf = dimensional.free_particles_final
        if m.c10 < 1:
            what = (f"the mixing effectiveness S = C1_0 - C1 can never exceed {m.c10:.3g}, "
                    "so S is not a 0 -> 1 measure")
        else:
            what = ("the free particles saturate at kappa_d/kappa_g before the tracers are "
                    f"free, so about C1_0 - 1 = {m.c10 - 1:.3g} of the cluster mass stays "
                    "in clusters and the intensity of segregation C1 is not 1 - S")
        messages.append(
            f"C1_0 = {m.c10:.3g} (not 1): {what}. kappa_d/kappa_g = {mf:.4g} /m^3 (Eq. 21) "
            f"but the tracers are {tracers:.4g} /m^3; kappa_g = kappa_d x (bulk volume)/"
            f"(tracer particles) = {dimensional.kappa_d / tracers:.4g} gives C1_0 = 1")
    if m.cavg0 < 2:
        messages.append(
            f"the initial clusters hold {m.cavg0:.3g} particle(s) (C^avg_0 = C1_0/C0_0): a "
            "lump of fewer than two particles is already dispersed, and the moment model's "
            "mean cluster size starts below its validity horizon (two particles: one "
            "detachment leaves single particles)")
    for text in messages:
        warnings.warn(text, PhysicalUnitsWarning, stacklevel=4)
    return messages


def solve_dimensional(model, theta=None, method: str = "auto", *, t=None, **options):
    """Solve a :class:`DimensionalModel` on seconds ``t`` (or on θ); SI columns added.

    The result is the dimensionless :class:`~granmix.result.MixingResult` of
    ``model.to_dimensionless()``, with four more columns (in ``result.extra``, so they appear
    in :meth:`~granmix.result.MixingResult.to_dataframe` and the CLI's output): ``t`` [s]
    (Eq. 39), ``c0`` [1/m³] (Eq. 38, corrected), ``c1`` [kg/m³] (Eq. 22) and the free
    tracer particles ``m0`` [1/m³] (Eq. 15, m^(0) = S m^(0)_f); their units and long names
    are in :data:`PHYSICAL_COLUMNS`.
    ``result.settings['seconds_per_theta']`` is 1/(κ_d x_m^λ). Warns through
    :func:`check_measures`.
    """
    from .solvers import solve

    if not isinstance(model, DimensionalModel):
        raise ParameterError("times in seconds (t=) need a DimensionalModel; a MixingModel "
                             "is dimensionless: pass theta")
    if (theta is None) == (t is None):
        raise ParameterError("give either theta (dimensionless) or t (seconds), not both")
    dimless = model.to_dimensionless()
    check_measures(model, dimless)
    if t is not None:
        seconds = np.asarray(t, dtype=float)
        if seconds.ndim != 1 or not np.all(np.isfinite(seconds)):
            raise ParameterError("t must be a one-dimensional array of finite seconds")
        theta = model.theta(seconds)
    result = solve(dimless, theta, method=method, **options)
    extra = {"t": model.time(result.theta),
             "c0": model.cluster_number_concentration(result.C0),
             "c1": model.cluster_mass_concentration(result.C1),
             "m0": result.S * model.free_particles_final}  # Eq. 15: S = m0/m_f
    for name, (units, long_name) in PHYSICAL_COLUMNS.items():
        declare_column(name, long_name, units)
    # the result is frozen: a copy with the SI columns
    return result.replace(extra={**result.extra, **extra},
                          settings={**result.settings,
                                    "seconds_per_theta": 1.0 / model.rate_scale})


def time_grid(t_max: float, points: int = 101, *, log: bool = False,
              t_min: float | None = None, model: DimensionalModel | None = None) -> np.ndarray:
    """A grid of seconds: like :func:`~granmix.solvers.theta_grid`, in seconds.

    A ``log`` grid without ``t_min`` starts, as the θ grid does, early enough to show the
    first dynamics: with a ``model``, at :func:`~granmix.solvers.base.default_theta_min` of
    its dimensionless form, converted to seconds by Eq. 22 (θ = t κ_d x_m^λ).
    """
    from .solvers import theta_grid

    if log and t_min is None and model is not None:
        from .solvers.base import default_theta_min

        t_max = check_real("t-max", t_max, minimum=0.0, strict=True)
        theta_min = default_theta_min(float(model.theta(t_max)), model.to_dimensionless())
        t_min = float(model.time(theta_min))
    return theta_grid(t_max, points, log=log, theta_min=t_min)


# --- the CLI's --physical path (wired into ``granmix solve``) ------------------------------

#: (flag, dest, help) of the SI options of ``granmix solve --physical``.
CLI_OPTIONS = [
    ("--particle-diameter", "particle_diameter", "particle diameter d [m] (spheres; with "
                                                 "--particle-density)"),
    ("--particle-density", "particle_density", "particle density [kg/m^3]"),
    ("--particle-mass", "particle_mass", "particle mass x_m [kg] (instead of diameter and "
                                         "density)"),
    ("--lump-size", "lump_size", "tracer particles in each initial lump"),
    ("--lumps", "lumps", "number of initial lumps (default 1)"),
    ("--bulk-volume", "bulk_volume", "volume of the bed the tracers mix into [m^3]"),
    ("--kappa-d", "kappa_d", "detachment coefficient kappa_d [1/(s kg^lam)]: a cluster of "
                             "mass x loses particles at the rate kappa_d x^lam"),
    ("--kappa-g", "kappa_g", "attachment coefficient kappa_g [m^3/(s kg^lam)] (default: "
                             "kappa_d x bulk volume / tracer particles, so that C1_0 = 1)"),
    ("--kappa-b", "kappa_b", "breakage coefficient kappa_b [1/(s kg^nu)]"),
    ("--k-a", "k_a", "aggregation coefficient k_a [m^3/s]"),
    ("--t", "t", "explicit comma-separated, increasing list of times [s]"),
    ("--t-max", "t_max", "last time [s] of a generated grid (--points, --log as for theta)"),
    ("--t-min", "t_min", "first positive time [s] of a --log grid"),
]

#: Metavariables of :data:`CLI_OPTIONS` in --help: the unit, where there is one.
CLI_METAVARS = {"particle_diameter": "M", "particle_density": "KG/M3", "particle_mass": "KG",
                "lump_size": "N", "lumps": "N", "bulk_volume": "M3", "kappa_d": "KAPPA_D",
                "kappa_g": "KAPPA_G", "kappa_b": "KAPPA_B", "k_a": "K_A", "t": "T1,T2,...",
                "t_max": "SECONDS", "t_min": "SECONDS"}

#: Dimensionless options that --physical computes and therefore refuses.
_DIMENSIONLESS = ("alpha", "beta", "c00", "c10", "theta", "theta_max", "theta_min")


def add_cli_arguments(parser) -> None:
    """The ``--physical`` option group of ``granmix solve``."""
    g = parser.add_argument_group(
        "physical units (--physical: SI inputs, Eq. 22; replaces --alpha, --beta, --c00, "
        "--c10 and the theta grid)")
    g.add_argument("--physical", action="store_true",
                   help="take the model and the times in SI units; the output gains the "
                        "columns t [s], c0 [1/m^3], c1 [kg/m^3] and m0 [1/m^3]")
    for flag, dest, text in CLI_OPTIONS:
        g.add_argument(flag, dest=f"si_{dest}", metavar=CLI_METAVARS[dest],
                       type=str if dest == "t" else float, default=None, help=text)


def refuse_si_without_physical(args) -> None:
    """An SI option without ``--physical`` would be ignored: refuse it, naming it."""
    for flag, dest, _ in CLI_OPTIONS:
        if getattr(args, f"si_{dest}", None) is not None:
            raise ParameterError(f"{flag} is an SI input: add --physical (or give the "
                                 "dimensionless --alpha, --beta, --c00 and a theta grid)")


def from_cli_args(args, parser_defaults: dict) -> tuple[DimensionalModel, np.ndarray]:
    """The DimensionalModel and the grid of seconds of ``granmix solve --physical``."""
    for name in _DIMENSIONLESS:
        if name in parser_defaults and getattr(args, name, None) != parser_defaults[name]:
            raise ParameterError(f"--{name.replace('_', '-')} is dimensionless: with --physical "
                                 "give the SI options (see granmix solve --help)")
    si = {dest: getattr(args, f"si_{dest}") for _, dest, _ in CLI_OPTIONS}
    for need in ("lump_size", "bulk_volume", "kappa_d", "kappa_b", "k_a"):
        if si[need] is None:
            raise ParameterError(f"--physical needs --{need.replace('_', '-')}")
    kw = {k: si[k] for k in ("lump_size", "bulk_volume", "kappa_d", "kappa_b", "k_a",
                             "kappa_g", "particle_mass", "particle_diameter",
                             "particle_density") if si[k] is not None}
    if si["lumps"] is not None:
        kw["lumps"] = si["lumps"]
    kernel_kw = {"q": args.q} if not (args.kernel in ("random-binary", "equal")
                                      and args.q == 1.0) else {}
    model = mixer(nu=args.nu, lam=args.lam, daughters=args.daughters, kernel=args.kernel,
                  **kernel_kw, **kw)
    if si["t"] is not None:
        if si["t_max"] is not None:
            raise ParameterError("give either --t or --t-max, not both")
        try:
            seconds = np.array([float(v) for v in si["t"].split(",") if v.strip()])
        except ValueError:
            raise ParameterError(f"--t must be comma-separated numbers, got {si['t']!r}") \
                from None
    elif si["t_max"] is not None:
        seconds = time_grid(si["t_max"], args.points, log=args.log, t_min=si["t_min"],
                            model=model)
    else:
        raise ParameterError("--physical needs --t T1,T2,... or --t-max SECONDS")
    return model, seconds


def solve_from_cli_args(args, options: dict, warn) -> tuple:
    """Solve ``granmix solve --physical``: the result and its columns, ``t`` [s] first.

    :class:`PhysicalUnitsWarning` messages go to ``warn`` (one line each on stderr).
    """
    model, seconds = from_cli_args(args, args._defaults)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PhysicalUnitsWarning)
        result = solve_dimensional(model, method=args.method, t=seconds, **options)
    for w in caught:
        if issubclass(w.category, PhysicalUnitsWarning):
            warn(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    cols = result.columns()
    return result, {"t": cols.pop("t"), **cols}


__all__ = ["PhysicalUnitsWarning", "mixer", "sphere_mass", "dimensional_from",
           "check_measures", "solve_dimensional", "time_grid", "PHYSICAL_COLUMNS"]
