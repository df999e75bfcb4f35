r"""The one result type that every granmix solver returns.

:class:`MixingResult` holds the dimensionless time grid θ, the moments :math:`C^{(0)}` and
:math:`C^{(1)}` (and :math:`C^{(2)}` where the method provides it), and derives the paper's
mixing measures from them (Eqs. 7, 15, 16):

* mixing effectiveness :math:`S = C^{(1)}_0 - C^{(1)}` (mass balance, Eq. 26),
* intensity of segregation :math:`C^{(1)}` (equal to :math:`1 - S` when :math:`C^{(1)}_0 = 1`),
* scale of segregation :math:`C^{avg} = C^{(1)}/C^{(0)}` and its normalised form
  :math:`C^{avg}/C^{avg}_0`,
* polydispersity :math:`C^{(2)}C^{(0)}/(C^{(1)})^2` where :math:`C^{(2)}` exists.

It also carries the method, its settings and counters, a :class:`Status`, the validity
horizon (the θ where :math:`C^{avg}` falls below one particle), where and why a solver stopped
before the end of the grid (``stopped_at``, ``stop_reason``), the dispersal time where the
continuous model loses all its cluster mass at finite θ, the size distribution where the
method has one, and extra columns (ensemble bands of the stochastic method, error estimates).

A result is frozen once built: its fields cannot be reassigned, its arrays are read-only and
its dicts refuse changes; :meth:`MixingResult.replace` makes a changed copy.

Every solver returns this type, and the paper, fit, map and the studies read it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from . import metrics
from .model import MixingModel


class Status(enum.StrEnum):
    """How a solve ended. A ``str``: ``result.status == "success"`` holds as before."""

    #: The whole requested grid was covered.
    SUCCESS = "success"
    #: The continuous model's cluster mass reached zero at a finite θ (λ = 0, C1_0 < 1).
    DISPERSED = "dispersed"
    #: The solver stopped early where the mean cluster size fell below one particle.
    STOPPED_CAVG = "stopped: mean cluster size below one particle"
    #: The solver stopped early where its moments stopped being realizable (or its work
    #: limit was reached close to that edge).
    STOPPED_UNREALIZABLE = "stopped: moments no longer realizable"
    #: The solver stopped where a moment left the floating-point range (C0 grows without
    #: bound when clusters break and never aggregate, alpha = 0).
    STOPPED_OVERFLOW = "stopped: a moment exceeds the floating-point range"
    #: The discrete size grid was too short: mass reached its fixed top (rows kept, warned).
    TRUNCATED = "truncated: mass reached the top of the grid"
    #: The solver stopped at its step or time limit.
    STOPPED_LIMIT = "stopped: step or time limit reached"
    #: The discrete model's decay was not followed below 1e-30 C0_0.
    STOPPED_UNDERFLOW = "stopped: cluster number below 1e-30 C0_0, not followed further"
    #: The numerical method failed; no rows are kept.
    FAILED = "failed"

    @property
    def covered(self) -> bool:
        """True when the requested grid was covered (a dispersal counts as covered)."""
        return self in (Status.SUCCESS, Status.DISPERSED)


# the names of the first round, kept for the code that imports them
SUCCESS = Status.SUCCESS
DISPERSED = Status.DISPERSED
STOPPED_CAVG = Status.STOPPED_CAVG
STOPPED_UNREALIZABLE = Status.STOPPED_UNREALIZABLE
STOPPED_OVERFLOW = Status.STOPPED_OVERFLOW
FAILED = Status.FAILED

#: CF attributes of each column: (long_name, units). The model is dimensionless (Eq. 22),
#: so every quantity has units "1"; Cavg counts particles per cluster.
COLUMN_ATTRS = {
    "theta": ("dimensionless time theta = t kappa_d x_m^lambda (Eq. 22)", "1"),
    "C0": ("scaled cluster number C^(0) (Eq. 22)", "1"),
    "C1": ("scaled cluster mass C^(1), the intensity of segregation (Eq. 15)", "1"),
    "S": ("mixing effectiveness S = C^(1)_0 - C^(1) (Eq. 26)", "1"),
    "Cavg": ("scale of segregation C^avg = C^(1)/C^(0), particles per cluster (Eq. 7)", "1"),
    "Cavg_norm": ("normalised scale of segregation C^avg/C^avg_0", "1"),
    "C2": ("scaled second moment C^(2)", "1"),
    "polydispersity": ("polydispersity C^(2) C^(0)/(C^(1))^2", "1"),
}
#: CF ``long_name`` and ``units`` of the other variables and coordinates of granmix's netCDF
#: files (the distribution, the map's measures and axes, the particles' cluster counts); flag
#: variables (``flag_values``) carry a long name only, as CF has it. See :func:`cf_attributes`.
VARIABLE_ATTRS = {
    "S_free": ("free tracer particles m^(0)/m^(0)_f, integrated beside the distribution "
               "(Eq. 15; equals S)", "1"),
    "size": ("cluster size i: particles per cluster (a section's pivot)", "1"),
    "width": ("integer cluster sizes a class stands for (1 on exact classes)", "1"),
    "distribution": ("scaled number concentration C_i of clusters of each size", "1"),
    "nodes_used": ("quadrature nodes in use", "1"),
    # the map's measures (granmix.solvers.batch.MEASURES); theta is dimensionless (Eq. 22)
    "mixing_time": ("dimensionless time theta at which S first reaches target_S", "1"),
    "horizon": ("validity horizon: theta where C^avg falls below one particle", "1"),
    "clusters_max": ("largest scaled cluster number C^(0) over the grid", "1"),
    "theta_clusters_max": ("theta of the largest C^(0)", "1"),
    "intensity_end": ("intensity of segregation C^(1) at theta_end", "1"),
    "scale_end": ("normalised scale of segregation C^avg/C^avg_0 at theta_end", "1"),
    "tail_exponent": ("exponent of the power-law tail of C^(1) in theta", "1"),
    "tail_rate": ("rate of the exponential tail of C^(1) in theta", "1"),
    "theta_end": ("last theta solved", "1"),
    "dispersal_time": ("theta at which the continuous model loses its cluster mass", "1"),
    "mixing_status": ("whether and how the mixing time was reached", None),
    "status": ("how the solve of each point ended", None),
    "method": ("solver of each point", None),
    # the model's parameters, as map axes (Eq. 22: all dimensionless)
    "alpha": ("aggregation parameter alpha = k_a/(kappa_g x_m^lambda) (Eq. 22)", "1"),
    "beta": ("breakage parameter beta = kappa_b x_m^(nu-lambda)/kappa_d (Eq. 22)", "1"),
    "daughters": ("fragments per breakage N", "1"),
    "nu": ("mass exponent nu of the breakage rate", "1"),
    "lam": ("mass exponent lambda of detachment and attachment", "1"),
    "q": ("shape q of the fragmentation kernel", "1"),
    "c00": ("initial scaled cluster number C^(0)_0", "1"),
    "c10": ("initial scaled cluster mass C^(1)_0", "1"),
    # granmix particles: cluster counts of the DEM snapshots
    "cluster_count": ("number of tracer clusters of each size (size 1: single tracers)", "1"),
    "cluster_count_random": ("mean number of clusters of each size over the random "
                             "relabellings", "1"),
    "step": ("timestep of the snapshot", "1"),
    "run": ("index of the stochastic run", "1"),
    "extinction_time": ("theta at which the run's last cluster vanished", "1"),
    **{f"events_{e}": (f"{e.replace('_', ' ')} events of the run", "1")
       for e in ("detachment", "attachment", "aggregation", "breakage", "breakage_unchanged",
                 "rejected")},
}
#: The CF version whose attributes granmix writes (the ``Conventions`` global attribute).
CF_CONVENTIONS = "CF-1.8"

_SUFFIX_NAMES = {"_lo": "2.5 % quantile across runs of ", "_hi": "97.5 % quantile across runs of ",
                 "_sem": "standard error of the mean of ", "_err": "error estimate of "}

_COMPUTE = object()  # validity_horizon not given: computed from the rows


class FrozenDict(dict):
    """A dict that refuses changes (a result's settings, counters and extra columns)."""

    def _refuse(self, *args, **kwargs):
        raise TypeError("a MixingResult is frozen; use result.replace(...) for a changed copy")

    __setitem__ = __delitem__ = update = pop = popitem = clear = setdefault = _refuse

    def __reduce__(self):
        return (FrozenDict, (dict(self),))


def _frozen_array(values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, init=False, repr=False, eq=False)
class MixingResult:
    """Solution of the mixing model on a θ grid, from any method (frozen once built).

    Attributes
    ----------
    theta : ndarray
        Dimensionless time θ = t κ_d x_m^λ (Eq. 22). Rows past an early stop are omitted.
    C0, C1 : ndarray
        Scaled cluster number :math:`C^{(0)}` and mass :math:`C^{(1)}` (Eq. 22).
    model : MixingModel
        The parameters solved.
    method : str
        Registry name of the solver.
    C2 : ndarray or None
        Second moment :math:`C^{(2)}`, where the method provides it.
    status : Status
        How the solve ended (a ``str``, so ``status == "success"`` works).
    message : str
        Human-readable detail of the status.
    validity_horizon : float or None
        First θ where :math:`C^{avg} < 1` (the continuous model then describes clusters
        lighter than a particle), if reached on the grid's span; None where it is not
        reached, or does not apply (whole particles: discrete, kmc). ``horizon`` is the
        same value under its first name (and the CSV/JSON key).
    stopped_at : float or None
        θ where the solver stopped before the end of the requested grid.
    stop_reason : str or None
        Why it stopped there (one line), None when it covered the grid.
    dispersal_time : float or None
        θ where :math:`C^{(1)}` reached 0 (continuous model, λ = 0, :math:`C^{(1)}_0 < 1`).
    theta_requested : ndarray or None
        The grid asked for, when rows were omitted.
    settings, counters : dict
        The solver's options as used, and its work counters.
    distribution : xarray.DataArray or None
        Cluster size distribution ``C_i(θ)`` (dims ``theta``, ``size``) where there is one.
        A solver may pass a builder (a callable without arguments) instead: the array is
        then built on first access, so that a caller who never reads it never imports
        xarray.
    extra : dict
        Further columns of the same length as ``theta`` (ensemble bands, error estimates).
    trajectories : xarray.Dataset or None
        Per-run trajectories of a stochastic method (dims ``run``, ``theta``), on request.
    """

    theta: np.ndarray
    C0: np.ndarray
    C1: np.ndarray
    model: MixingModel
    method: str
    C2: np.ndarray | None = None
    status: Status = Status.SUCCESS
    message: str = ""
    validity_horizon: float | None = None
    stopped_at: float | None = None
    stop_reason: str | None = None
    dispersal_time: float | None = None
    theta_requested: np.ndarray | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    counters: dict[str, Any] = field(default_factory=dict)
    distribution: Any = field(default_factory=lambda: None)  # no class default: see __getattr__
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    trajectories: Any = None

    def __init__(self, theta, C0, C1, model, method, C2=None, status=Status.SUCCESS,  # noqa: N803
                 message="", validity_horizon=_COMPUTE, stopped_at=None, stop_reason=None,
                 dispersal_time=None, theta_requested=None, settings=None, counters=None,
                 distribution=None, extra=None, trajectories=None, horizon=_COMPUTE):
        if horizon is not _COMPUTE:  # the first round's name of validity_horizon
            if validity_horizon is not _COMPUTE:
                raise TypeError("give validity_horizon or horizon, not both")
            validity_horizon = horizon
        setf = object.__setattr__
        theta = _frozen_array(theta)
        setf(self, "theta", theta)
        for name, values in (("C0", C0), ("C1", C1), ("C2", C2)):
            if values is None:
                setf(self, name, None)
                continue
            arr = _frozen_array(values)
            if arr.shape != theta.shape:
                raise ValueError(f"{name} has shape {arr.shape}, theta has {theta.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{method}: {name} is not finite: refusing a NaN result")
            if np.any(arr < 0):
                raise ValueError(f"{method}: {name} went negative")
            setf(self, name, arr)
        setf(self, "model", model)
        setf(self, "method", str(method))
        setf(self, "status", Status(status))
        setf(self, "message", str(message))
        if validity_horizon is _COMPUTE:
            validity_horizon = metrics.validity_horizon(theta, self.C0, self.C1)
        setf(self, "validity_horizon", _optional_float(validity_horizon))
        setf(self, "stopped_at", _optional_float(stopped_at))
        if stop_reason is None and self.stopped_at is not None:
            stop_reason = self.message or str(self.status)
        setf(self, "stop_reason", stop_reason)
        setf(self, "dispersal_time", _optional_float(dispersal_time))
        setf(self, "theta_requested",
             None if theta_requested is None else _frozen_array(theta_requested))
        setf(self, "settings", FrozenDict(settings or {}))
        setf(self, "counters", FrozenDict(counters or {}))
        cols = {}
        for k, v in (extra or {}).items():
            arr = np.array(v)
            arr.setflags(write=False)
            cols[k] = arr
        setf(self, "extra", FrozenDict(cols))
        if callable(distribution):  # a builder: the distribution is made on first use
            setf(self, "_distribution_builder", distribution)
        else:
            setf(self, "distribution", distribution)
        setf(self, "trajectories", trajectories)

    def __getattr__(self, name):
        # only reached while a lazily built distribution (a builder given to __init__) has
        # not been asked for: build it once, so that a caller who never reads it never
        # imports xarray
        builder = self.__dict__.get("_distribution_builder")
        if name != "distribution" or builder is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = builder()
        object.__setattr__(self, "distribution", value)
        return value

    def replace(self, **changes) -> MixingResult:
        """A copy with some fields changed (``horizon`` is accepted for validity_horizon)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        if "horizon" in changes:
            changes["validity_horizon"] = changes.pop("horizon")
        kw.update(changes)
        return MixingResult(**kw)

    __replace__ = replace  # copy.replace (Python 3.13)

    # --- the paper's measures -----------------------------------------------------------
    @property
    def horizon(self) -> float | None:
        """The validity horizon (:attr:`validity_horizon`), under its first name."""
        return self.validity_horizon

    @property
    def S(self) -> np.ndarray:  # noqa: N802 - the paper's symbol
        """Mixing effectiveness :math:`S = C^{(1)}_0 - C^{(1)}` (Eqs. 15, 16, 26)."""
        return metrics.mixing_effectiveness(self.C1, self.model.c10)

    mixing_effectiveness = S

    @property
    def intensity_of_segregation(self) -> np.ndarray:
        """Intensity of segregation :math:`C^{(1)}` (= 1 − S when :math:`C^{(1)}_0 = 1`)."""
        return metrics.intensity_of_segregation(self.C1)

    @property
    def Cavg(self) -> np.ndarray:  # noqa: N802
        """Scale of segregation :math:`C^{avg} = C^{(1)}/C^{(0)}` (Eq. 7); 0 where no clusters."""
        return metrics.scale_of_segregation(self.C0, self.C1)

    scale_of_segregation = Cavg

    @property
    def Cavg_norm(self) -> np.ndarray:  # noqa: N802
        """Normalised scale of segregation :math:`C^{avg}/C^{avg}_0`."""
        return metrics.normalized_scale_of_segregation(self.C0, self.C1, self.model.cavg0)

    @property
    def polydispersity(self) -> np.ndarray | None:
        """:math:`C^{(2)}C^{(0)}/(C^{(1)})^2`, where :math:`C^{(2)}` is known."""
        if self.C2 is None:
            return None
        return metrics.polydispersity(self.C0, self.C1, self.C2)

    @property
    def success(self) -> bool:
        """True when the requested grid was covered (a dispersal counts as covered)."""
        return self.status.covered

    # --- export ---------------------------------------------------------------------------
    def columns(self) -> dict[str, np.ndarray]:
        """All columns, in output order: theta, C0, C1, S, Cavg, Cavg_norm, [C2], extras."""
        cols = {"theta": self.theta, "C0": self.C0, "C1": self.C1, "S": self.S,
                "Cavg": self.Cavg, "Cavg_norm": self.Cavg_norm}
        if self.C2 is not None:
            cols["C2"] = self.C2
            cols["polydispersity"] = self.polydispersity
        cols.update(self.extra)
        return cols

    def to_dataframe(self):
        """A :class:`pandas.DataFrame` with one row per θ and the columns of :meth:`columns`.

        ``df.attrs["units"]`` and ``df.attrs["long_names"]`` give each column's units and
        meaning; ``df.attrs["metadata"]`` the typed metadata of :meth:`metadata`.
        """
        import pandas as pd

        df = pd.DataFrame(self.columns())
        attrs = {c: column_attrs(c) for c in df.columns}
        df.attrs["units"] = {c: a["units"] for c, a in attrs.items()}
        df.attrs["long_names"] = {c: a["long_name"] for c, a in attrs.items()}
        df.attrs["metadata"] = self.metadata(json_safe=True)
        return df

    def to_xarray(self):
        """An :class:`xarray.Dataset` over θ, with the distribution where there is one.

        Every variable carries CF ``long_name`` and ``units`` ("1": the model is
        dimensionless); the metadata are attributes that netCDF can store (absent where
        null, booleans as 0/1).
        """
        import xarray as xr

        cols = self.columns()
        theta = cols.pop("theta")
        ds = xr.Dataset({k: ("theta", v) for k, v in cols.items()}, coords={"theta": theta})
        if self.distribution is not None:
            ds["distribution"] = self.distribution
        for name in ds.variables:
            if name in cols or name == "theta":
                ds[name].attrs.update(column_attrs(str(name)))
        ds.attrs.update(self.metadata(netcdf=True))
        return cf_attributes(ds)

    def to_netcdf(self, path) -> None:
        """Write :meth:`to_xarray` to a netCDF file, atomically (netCDF3 via scipy).

        Every variable carries its CF ``long_name`` and ``units``; ``ds.attrs`` the typed
        metadata.
        """
        from .io import write_netcdf3  # integers beyond 32 bits in variables too

        write_netcdf3(self.to_xarray(), path, format="NETCDF3_64BIT")

    def metadata(self, json_safe: bool = False, netcdf: bool = False) -> dict[str, Any]:
        """Model, method, status and horizons as a flat dict.

        ``json_safe`` keeps only numbers, strings, booleans and None (JSON's null) — typed,
        not as strings; ``netcdf`` also drops the None values, stores booleans as 0/1 and
        integers beyond 32 bits (a kmc seed) as text.
        """
        meta = {"method": self.method, "status": str(self.status), "message": self.message,
                "horizon": self.validity_horizon, "validity_horizon": self.validity_horizon,
                "dispersal_time": self.dispersal_time, "stopped_at": self.stopped_at,
                "stop_reason": self.stop_reason}
        meta.update({f"model_{k}": v for k, v in self.model.to_dict().items()})
        meta.update({f"setting_{k}": v for k, v in self.settings.items()})
        meta.update({f"counter_{k}": v for k, v in self.counters.items()})
        if json_safe or netcdf:
            meta = {k: _scalar(v) for k, v in meta.items()
                    if v is None or isinstance(v, (str, int, float, bool, np.generic))}
        if netcdf:  # netCDF3 attributes: booleans as 0/1, integers beyond int32 as text
            meta = {k: (int(v) if isinstance(v, bool) else
                        str(v) if isinstance(v, int) and not -2**31 <= v < 2**31 else v)
                    for k, v in meta.items() if v is not None}
        return meta

    def plot(self, axes=None, label: str | None = None):
        """Plot C0, Cavg/Cavg_0 and C1 against θ (log axes); returns the matplotlib Figure."""
        from .plotting import plot_result

        return plot_result(self, axes=axes, label=label)

    # --- display --------------------------------------------------------------------------
    def _summary(self) -> list[tuple[str, str]]:
        th = self.theta
        span = f"{th[0]:.4g} .. {th[-1]:.4g} ({th.size} rows)" if th.size else "no rows"
        items = [("method", self.method), ("status", str(self.status)), ("theta", span),
                 ("model", self.model.describe())]
        if self.validity_horizon is not None:
            items.append(("validity horizon", f"theta = {self.validity_horizon:.6g}"))
        if self.stopped_at is not None:
            items.append(("stopped at", f"theta = {self.stopped_at:.6g}: {self.stop_reason}"))
        if self.dispersal_time is not None:
            items.append(("dispersal", f"theta = {self.dispersal_time:.6g}"))
        return items

    def __repr__(self) -> str:
        parts = ", ".join(f"{k}={v}" for k, v in self._summary())
        return f"MixingResult({parts})"

    def _repr_html_(self) -> str:
        from html import escape

        rows = "".join(f"<tr><th style='text-align:left'>{escape(k)}</th>"
                       f"<td style='text-align:left'>{escape(v)}</td></tr>"
                       for k, v in self._summary())
        cols = self.columns()
        names = [n for n in ("theta", "C0", "C1", "S", "Cavg", "Cavg_norm") if n in cols]
        n = self.theta.size
        pick = list(range(n)) if n <= 6 else [0, 1, 2, n - 3, n - 2, n - 1]
        head = "".join(f"<th>{escape(c)}</th>" for c in names)
        body = ""
        for j, i in enumerate(pick):
            if n > 6 and j == 3:
                body += "<tr>" + "<td>…</td>" * len(names) + "</tr>"
            body += "<tr>" + "".join(f"<td>{cols[c][i]:.6g}</td>" for c in names) + "</tr>"
        return (f"<div><b>MixingResult</b><table>{rows}</table>"
                f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>")


def column_attrs(name: str) -> dict[str, str]:
    """CF ``long_name`` and ``units`` of a result column (bands and errors included)."""
    if name in COLUMN_ATTRS:
        long_name, units = COLUMN_ATTRS[name]
        return {"long_name": long_name, "units": units}
    for suffix, text in _SUFFIX_NAMES.items():
        base = name[: -len(suffix)]
        if name.endswith(suffix) and base in COLUMN_ATTRS:
            return {"long_name": text + COLUMN_ATTRS[base][0], "units": COLUMN_ATTRS[base][1]}
    if name in VARIABLE_ATTRS:
        long_name, units = VARIABLE_ATTRS[name]
        return {"long_name": long_name} | ({} if units is None else {"units": units})
    return {"long_name": name}  # units unknown: none claimed


def cf_attributes(ds):
    """Give every variable and coordinate of ``ds`` its CF ``long_name`` and ``units``.

    From :data:`COLUMN_ATTRS` (result columns, with their ``_lo``/``_hi``/``_sem``/``_err``
    bands) and :data:`VARIABLE_ATTRS`; attributes already set are kept (a file's own long
    name, a time in seconds). Sets the global ``Conventions``. Returns ``ds`` (changed in
    place), so that xarray, ncview and ``ncdump -h`` show what each number is.
    """
    for name in ds.variables:
        attrs = ds[name].attrs
        known = column_attrs(str(name))
        if "flag_values" in attrs:
            known.pop("units", None)
        for key, value in known.items():
            attrs.setdefault(key, value)
    ds.attrs.setdefault("Conventions", CF_CONVENTIONS)
    return ds


def declare_column(name: str, long_name: str, units: str) -> None:
    """Declare the CF ``long_name`` and ``units`` of an extra column (e.g. physical units)."""
    COLUMN_ATTRS[name] = (long_name, units)


def _optional_float(v) -> float | None:
    return None if v is None else float(v)


def _scalar(v):
    if isinstance(v, np.generic):
        return v.item()
    return v
