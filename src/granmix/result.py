r"""The one result type that every granmix solver returns.

:class:`MixingResult` holds the dimensionless time grid θ, the moments :math:`C^{(0)}` and
:math:`C^{(1)}` (and :math:`C^{(2)}` where the method provides it), and derives the paper's
mixing measures from them (Eqs. 7, 15, 16):

* mixing effectiveness :math:`S = C^{(1)}_0 - C^{(1)}` (mass balance, Eq. 26),
* intensity of segregation :math:`C^{(1)}` (equal to :math:`1 - S` when :math:`C^{(1)}_0 = 1`),
* scale of segregation :math:`C^{avg} = C^{(1)}/C^{(0)}` and its normalised form
  :math:`C^{avg}/C^{avg}_0`,
* polydispersity :math:`C^{(2)}C^{(0)}/(C^{(1)})^2` where :math:`C^{(2)}` exists.

It also carries the method, its settings and counters, a status, the validity horizon (the θ
where :math:`C^{avg}` falls below one particle), the dispersal time where the continuous
model loses all its cluster mass at finite θ, the size distribution where the method has one,
and extra columns (ensemble bands of the stochastic method, error estimates).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import metrics
from .model import MixingModel

#: Status of a run that covered the whole requested grid.
SUCCESS = "success"
#: The continuous model's cluster mass reached zero at a finite θ (λ = 0, C1_0 < 1).
DISPERSED = "dispersed"
#: The solver stopped early where the mean cluster size fell below one particle.
STOPPED_CAVG = "stopped: mean cluster size below one particle"
#: The solver stopped early where its moments stopped being realizable.
STOPPED_UNREALIZABLE = "stopped: moments no longer realizable"
#: The solver stopped where a moment left the floating-point range (C0 grows without bound
#: when clusters break and never aggregate, alpha = 0).
STOPPED_OVERFLOW = "stopped: a moment exceeds the floating-point range"


@dataclass
class MixingResult:
    """Solution of the mixing model on a θ grid, from any method.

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
    status : str
        :data:`SUCCESS`, :data:`DISPERSED`, :data:`STOPPED_CAVG` or :data:`STOPPED_UNREALIZABLE`.
    message : str
        Human-readable detail of the status.
    horizon : float or None
        Validity horizon: first θ where :math:`C^{avg} < 1`, if reached on the grid.
    dispersal_time : float or None
        θ where :math:`C^{(1)}` reached 0 (continuous model, λ = 0, :math:`C^{(1)}_0 < 1`).
    stopped_at : float or None
        θ where the solver stopped before the end of the requested grid.
    theta_requested : ndarray or None
        The grid asked for, when rows were omitted.
    settings, counters : dict
        The solver's options as used, and its work counters.
    distribution : xarray.DataArray or None
        Cluster size distribution ``C_i(θ)`` (dims ``theta``, ``size``) where there is one.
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
    status: str = SUCCESS
    message: str = ""
    horizon: float | None = None
    dispersal_time: float | None = None
    stopped_at: float | None = None
    theta_requested: np.ndarray | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    counters: dict[str, Any] = field(default_factory=dict)
    distribution: Any = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    trajectories: Any = None

    def __post_init__(self):
        self.theta = np.asarray(self.theta, dtype=float)
        self.C0 = np.asarray(self.C0, dtype=float)
        self.C1 = np.asarray(self.C1, dtype=float)
        if self.C2 is not None:
            self.C2 = np.asarray(self.C2, dtype=float)
        n = self.theta.shape
        for name in ("C0", "C1", "C2"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != n:
                raise ValueError(f"{name} has shape {arr.shape}, theta has {n}")
            if arr is not None and not np.all(np.isfinite(arr)):
                raise ValueError(f"{self.method}: {name} is not finite: refusing a NaN result")
            if arr is not None and np.any(arr < 0):
                raise ValueError(f"{self.method}: {name} went negative")
        if self.horizon is None:
            self.horizon = metrics.validity_horizon(self.theta, self.C0, self.C1)

    # --- the paper's measures -----------------------------------------------------------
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
        return self.status in (SUCCESS, DISPERSED)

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
        """A :class:`pandas.DataFrame` with one row per θ and the columns of :meth:`columns`."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def to_xarray(self):
        """An :class:`xarray.Dataset` over θ, with the distribution where there is one."""
        import xarray as xr

        cols = self.columns()
        theta = cols.pop("theta")
        ds = xr.Dataset({k: ("theta", v) for k, v in cols.items()}, coords={"theta": theta})
        if self.distribution is not None:
            ds["distribution"] = self.distribution
        ds.attrs.update(self.metadata(json_safe=True))
        return ds

    def metadata(self, json_safe: bool = False) -> dict[str, Any]:
        """Model, method, status and horizons as a flat dict."""
        meta = {"method": self.method, "status": self.status, "message": self.message,
                "horizon": self.horizon, "dispersal_time": self.dispersal_time,
                "stopped_at": self.stopped_at}
        meta.update({f"model_{k}": v for k, v in self.model.to_dict().items()})
        meta.update({f"setting_{k}": v for k, v in self.settings.items()})
        meta.update({f"counter_{k}": v for k, v in self.counters.items()})
        if json_safe:
            meta = {k: (str(v) if isinstance(v, bool) or v is None else v)
                    for k, v in meta.items()
                    if v is None or isinstance(v, (str, int, float, bool))}
        return meta

    def plot(self, axes=None, label: str | None = None):
        """Plot C0, Cavg/Cavg_0 and C1 against θ (log axes); returns the matplotlib Figure."""
        from .plotting import plot_result

        return plot_result(self, axes=axes, label=label)
