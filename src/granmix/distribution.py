r"""The cluster size distribution of the particle-resolved model, as a file and a figure.

:func:`write_distribution` solves the integer-size population balance
(:mod:`granmix.solvers.discrete`) and writes

* a NetCDF file (NetCDF-3 through scipy, no extra dependency; or, for a ``.csv`` name, a
  CSV table in long form) holding the moments and mixing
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
    result.to_netcdf(path)


def distribution_columns(result: MixingResult) -> dict:
    """The distribution in long form: columns theta, size, width, C (one row per θ and size)."""
    import numpy as np

    if result.distribution is None:
        raise ParameterError(f"method {result.method!r} gives no size distribution to write")
    d = result.distribution
    n_theta, n_size = d.shape
    return {"theta": np.repeat(d["theta"].values, n_size),
            "size": np.tile(d["size"].values, n_theta),
            "width": np.tile(d["width"].values, n_theta),
            "C": d.values.ravel()}


def write_csv(result: MixingResult, path: str | os.PathLike) -> None:
    """Write :func:`distribution_columns` as CSV atomically."""
    from .io import atomic_write_text, table_to_csv

    atomic_write_text(path, table_to_csv(distribution_columns(result)))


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
        File to write: ``.nc`` (NetCDF) or ``.csv`` (long form, :func:`distribution_columns`);
        any other suffix is refused before solving.
    figure : path, optional
        Figure file (format from its suffix, e.g. ``.png``, ``.pdf``).
    **options
        Options of the discrete solver (``mode``, ``accuracy``, ``exact_max``,
        ``sections_per_doubling``, ``max_size``, ``rtol``, ``atol``, ...).

    Returns
    -------
    MixingResult
        With ``distribution`` set.
    """
    if figure is not None and not Path(figure).suffix:
        raise ParameterError(f"figure file {figure} needs a suffix such as .png or .pdf")
    suffix = None if output is None else Path(output).suffix.lower()
    if suffix not in (None, ".nc", ".csv"):
        raise ParameterError(f"output file {output}: choose a .nc (NetCDF) or .csv file")
    result = solve(model, theta, method="discrete", **options)
    if suffix == ".csv":
        write_csv(result, output)
    elif suffix == ".nc":
        write_netcdf(result, output)
    if figure is not None:
        from .plotting.distribution import save_distribution_figure

        save_distribution_figure(result, figure)
    return result
