r"""The cluster size distribution of the particle-resolved model, as a file and a figure.

:func:`write_distribution` solves the integer-size population balance
(:mod:`granmix.solvers.discrete`) and writes

* a NetCDF file (NetCDF-3 through scipy, no extra dependency) holding the moments and mixing
  measures over θ and the distribution ``distribution(theta, size)``, the scaled number
  concentration :math:`C_i` of clusters at each pivot size (with its ``width``, the number of
  integer sizes a section pivot stands for), plus the model, method and settings as
  attributes;
* optionally a figure of how the distribution evolves
  (:func:`granmix.plotting.distribution.plot_distribution`).

Both files are written atomically: a failure leaves no half-written file.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import ParameterError
from .io import atomic_path
from .model import MixingModel
from .result import MixingResult
from .solvers import solve


def read_distribution(path: str | os.PathLike):
    """Open a file written by :func:`write_distribution` as an :class:`xarray.Dataset`."""
    import xarray as xr

    from .errors import InputFileError

    try:
        with xr.open_dataset(path, engine="scipy") as ds:
            return ds.load()
    except (OSError, ValueError, TypeError) as exc:
        raise InputFileError(f"{path}: not a granmix distribution file ({exc})") from None


def write_netcdf(result: MixingResult, path: str | os.PathLike) -> None:
    """Write ``result.to_xarray()`` (with its distribution) to NetCDF atomically."""
    if result.distribution is None:
        raise ParameterError(f"method {result.method!r} gives no size distribution to write")
    ds = result.to_xarray()
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="scipy", format="NETCDF3_64BIT")


def write_distribution(model: MixingModel, theta, output: str | os.PathLike | None = None,
                       figure: str | os.PathLike | None = None, **options) -> MixingResult:
    """Solve the discrete model on ``theta`` and write the distribution file and figure.

    Parameters
    ----------
    model : MixingModel
        The parameters; :math:`C^{(1)}_0/C^{(0)}_0` must be a whole number of particles.
    theta : array_like
        Dimensionless times θ (Eq. 22).
    output : path, optional
        NetCDF file to write (``.nc``).
    figure : path, optional
        Figure file (format from its suffix, e.g. ``.png``, ``.pdf``).
    **options
        Options of the discrete solver (``mode``, ``exact_max``, ``sections_per_doubling``,
        ``max_size``, ``rtol``, ``atol``).

    Returns
    -------
    MixingResult
        With ``distribution`` set.
    """
    if figure is not None and not Path(figure).suffix:
        raise ParameterError(f"figure file {figure} needs a suffix such as .png or .pdf")
    result = solve(model, theta, method="discrete", **options)
    if output is not None:
        write_netcdf(result, output)
    if figure is not None:
        from .plotting.distribution import save_distribution_figure

        save_distribution_figure(result, figure)
    return result
