r"""Measured mixing curves: reading, validation and the space they are fitted in.

A measured series is a time column and one or more of the paper's mixing measures, measured
on the same run:

========== ======================================================= ====================
name       quantity                                                model (Eq.)
========== ======================================================= ====================
S          mixing effectiveness :math:`S = C^{(1)}_0 - C^{(1)}`      ``result.S`` (15, 26)
intensity  intensity of segregation :math:`C^{(1)} = 1 - S`          ``result.C1`` (16)
scale      normalized scale of segregation :math:`C^{avg}/C^{avg}_0` ``result.Cavg_norm`` (7)
clusters   scaled cluster number :math:`C^{(0)}` (tracer clusters    ``result.C0`` (22)
           per tracer particle)
========== ======================================================= ====================

Every quantity is fitted as a decaying variable :math:`z` (``1 - S`` for S, the value itself
otherwise). Two objectives (:data:`OBJECTIVES`):

* ``"linear"`` (the default): a Gaussian likelihood in each quantity's own space, the
  residual :math:`r = (z_\mathrm{model} - z)/\sigma` with the given absolute σ (a sigma
  column, e.g. ``sigma_S`` of ``granmix particles``), or with one noise level per quantity
  estimated from the residuals where no σ is given. Nothing is censored: an S above 1 near
  full mixing is an ordinary noisy observation, and the early points keep their weight.
* ``"log"``: the earlier log-space objective, :math:`\ln z`, where a decay over decades
  weighs each decade alike (curves that span many decades); censoring as below.

Notes
-----
Censored points (``"log"`` objective only). Near full mixing, noise makes a measured S
exceed 1 (an intensity at or below zero) or makes :math:`z` smaller than its noise. Such a
point is not an error; it says only that the true :math:`z` lies below some level
:math:`L`. It is kept as an upper limit (a censored point) whose residual is one-sided,
:math:`r = \max(0, \ln(z_\mathrm{model}/L))/s`: zero while the model stays below the limit.

* With a sigma column (absolute standard deviation of the measured quantity, the same for
  S and for 1 − S), a point with :math:`z < 2\sigma` is censored at
  :math:`L = \max(z, 0) + 2\sigma`, and a resolved point has the log-space standard
  deviation :math:`s = \sigma/z` (delta method).
* Without one, a point with :math:`z \le 0` is censored at the smallest positive :math:`z`
  of that quantity, and the points of each quantity share one unknown log-space standard
  deviation (a relative noise level), estimated from the residuals
  (:mod:`granmix.fit.core`).

A measured S below −0.2 or above 1.2 (an intensity outside [−0.2, 1.2]) by more than five of
its σ (when σ is given) is not noise around full mixing, and is refused; so are NaN,
negative times, scales below −0.2 (a scale in [−0.2, 0] is censored like an intensity in the
log objective) and negative cluster numbers.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputFileError, ParameterError

#: Quantity names accepted by ``--quantity``, with their descriptions.
QUANTITIES = {
    "S": "mixing effectiveness S",
    "intensity": "intensity of segregation C1 = 1 - S",
    "scale": "normalized scale of segregation Cavg/Cavg_0",
    "clusters": "scaled cluster number C0 (tracer clusters per tracer particle)",
}

#: Range of measured S (and of 1 − intensity) accepted as noise around [0, 1] (widened by
#: five σ where σ is given).
S_RANGE = (-0.2, 1.2)
#: Objectives of the fit (module docstring).
OBJECTIVES = ("linear", "log")
#: First-line prefix of the metadata that ``granmix particles`` writes.
METADATA_PREFIX = "# granmix particles metadata: "
#: Columns of ``granmix particles`` read beside the quantities when present: the random
#: baseline, which the discrete candidates add to the model (:mod:`granmix.fit.discrete_case`).
EXTRA_COLUMNS = ("frac_single_random", "mean_cluster_size_random", "mean_cluster_size")
#: Lowest measured scale of segregation accepted as noise around 0 (e.g. the random-baseline
#: corrected ``scale_excess`` of ``granmix particles``).
SCALE_FLOOR = -0.2


def model_value(quantity: str, result) -> np.ndarray:
    """The fitted variable z of ``quantity`` from a :class:`~granmix.result.MixingResult`.

    ``1 - S`` (the intensity :math:`C^{(1)}` for :math:`C^{(1)}_0 = 1`) for S and intensity,
    :math:`C^{avg}/C^{avg}_0` for scale, :math:`C^{(0)}` for clusters.
    """
    if quantity in ("S", "intensity"):
        return result.intensity_of_segregation
    if quantity == "scale":
        return result.Cavg_norm
    if quantity == "clusters":
        return result.C0
    raise ParameterError(f"invalid quantity {quantity!r}: choose from {', '.join(QUANTITIES)}")


@dataclass
class Channel:
    """One measured quantity of a series, in the fitted space.

    Attributes
    ----------
    quantity : str
        One of :data:`QUANTITIES`.
    column : str
        The CSV column it came from.
    measured : ndarray
        The values as measured (S for S).
    z : ndarray
        The positive decaying variable that is fitted (1 − S for S).
    sigma : ndarray or None
        Absolute standard deviation of each measured value, if given.
    censored : ndarray of bool
        Points kept only as upper limits (see the module Notes).
    limit : ndarray
        The upper limit L of each censored point (z elsewhere).
    log_sigma : ndarray
        Standard deviation in log space: σ/z (σ/L when censored), or 1 without sigma.
    """

    quantity: str
    column: str
    measured: np.ndarray
    z: np.ndarray
    sigma: np.ndarray | None
    censored: np.ndarray = field(init=False)
    limit: np.ndarray = field(init=False)
    log_sigma: np.ndarray = field(init=False)

    def __post_init__(self):
        z = self.z
        if self.sigma is not None:
            self.censored = z < 2.0 * self.sigma
            self.limit = np.where(self.censored, np.maximum(z, 0.0) + 2.0 * self.sigma, z)
            self.log_sigma = self.sigma / self.limit
        else:
            self.censored = ~(z > 0)
            positive = z[z > 0]
            floor = float(positive.min()) if positive.size else 1.0
            self.limit = np.where(self.censored, floor, z)
            self.log_sigma = np.ones_like(z)
        self.log_z = np.log(self.limit)

    @property
    def n_censored(self) -> int:
        return int(np.count_nonzero(self.censored))

    @property
    def lin_sigma(self) -> np.ndarray:
        """σ of the linear objective: the given σ, or 1 (a noise level estimated later)."""
        return self.sigma if self.sigma is not None else np.ones_like(self.z)

    def noise_floor(self, objective: str, estimated_sd: float | None = None) -> np.ndarray:
        """Level below which z is not resolved: 3σ (linear), the censoring limit (log)."""
        if objective == "log":
            return np.where(self.censored, np.inf, 0.0)
        sd = self.sigma if self.sigma is not None else np.full_like(self.z, estimated_sd or 0.0)
        return 3.0 * sd

    def residuals(self, z_model: np.ndarray, objective: str = "linear") -> np.ndarray:
        """Weighted residuals of model values ``z_model`` in the space of ``objective``.

        ``"linear"``: (z_model − z)/σ; ``"log"``: log-space, one-sided where censored.
        """
        if objective == "linear":
            return (z_model - self.z) / self.lin_sigma
        with np.errstate(divide="ignore"):
            log_m = np.log(np.maximum(z_model, 1e-300))
        r = log_m - self.log_z
        r = np.where(self.censored, np.maximum(r, 0.0), r)
        return r / self.log_sigma


@dataclass
class MeasuredSeries:
    """A measured mixing curve: times and one or more quantities on the same run.

    Build one with :func:`read_series` (from a CSV file) or :func:`series_from_arrays`.

    Attributes
    ----------
    t : ndarray
        Times >= 0, sorted increasing, in the user's unit (the fitted τ is in the same unit:
        :math:`t = \\tau\\theta`).
    channels : list of Channel
        The measured quantities, in the order given.
    source : str
        File name or description, for reports.
    time_column : str
        Name of the time column.
    """

    t: np.ndarray
    channels: list[Channel]
    source: str = "<arrays>"
    time_column: str = "t"
    #: ``"linear"`` or ``"log"`` (module docstring).
    objective: str = "linear"
    #: Metadata of ``granmix particles`` (n_tracer, lump_size, dt, relabels, ...), if any.
    metadata: dict = field(default_factory=dict)
    #: Where the sigma came from: "given", "columns sigma_..." (found beside the quantities)
    #: or None.
    sigma_source: str | None = None
    #: Other columns of the file that a candidate reads (:data:`EXTRA_COLUMNS`: the random
    #: baseline of ``granmix particles``), in time order.
    columns: dict = field(default_factory=dict)

    @property
    def quantities(self) -> list[str]:
        return [c.quantity for c in self.channels]

    @property
    def has_sigma(self) -> bool:
        return all(c.sigma is not None for c in self.channels)

    @property
    def n_points(self) -> int:
        """Number of fitted values (times × quantities), censored points included."""
        return len(self.t) * len(self.channels)

    @property
    def n_censored(self) -> int:
        """Censored points (only the log objective censors)."""
        if self.objective != "log":
            return 0
        return sum(c.n_censored for c in self.channels)

    def censored_mask(self, channel: Channel) -> np.ndarray:
        return channel.censored if self.objective == "log" else np.zeros(self.t.size, bool)

    def residuals(self, z_models: dict[str, np.ndarray]) -> np.ndarray:
        """All channels' weighted residuals, concatenated in channel order."""
        return np.concatenate([c.residuals(z_models[c.quantity], self.objective)
                               for c in self.channels])

    def with_objective(self, objective: str) -> MeasuredSeries:
        """The same data fitted with another objective."""
        if objective not in OBJECTIVES:
            raise ParameterError(f"invalid objective {objective!r}: choose from "
                                 f"{', '.join(OBJECTIVES)}")
        return replace(self, objective=objective)


def parse_quantities(text) -> list[tuple[str, str]]:
    """``"S,scale"`` or ``"S=M,scale"`` → [(quantity, column), ...], validated."""
    items = [s.strip() for s in (text.split(",") if isinstance(text, str) else text)]
    items = [s for s in items if s]
    if not items:
        raise ParameterError("--quantity needs at least one of " + ", ".join(QUANTITIES))
    out = []
    for item in items:
        name, _, column = item.partition("=")
        name, column = name.strip(), (column.strip() or name.strip())
        if name not in QUANTITIES:
            raise ParameterError(f"invalid quantity {name!r}: choose from {', '.join(QUANTITIES)}")
        if name in [q for q, _ in out]:
            raise ParameterError(f"quantity {name!r} given twice")
        out.append((name, column))
    if {"S", "intensity"} <= {q for q, _ in out}:
        raise ParameterError("S and intensity are the same measurement (intensity = 1 - S); "
                             "give one of them")
    return out


def _check_values(quantity: str, column: str, values: np.ndarray, where: str,
                  sigma: np.ndarray | None = None) -> np.ndarray:
    bad = np.nonzero(~np.isfinite(values))[0]
    if bad.size:
        raise InputFileError(f"{where}: column {column!r} has a non-finite value (NaN or inf) "
                             f"at data row {int(bad[0]) + 1}")
    if quantity in ("S", "intensity"):
        lo, hi = S_RANGE
        widen = 0.0 if sigma is None else 5.0 * sigma
        out = np.nonzero((values < lo - widen) | (values > hi + widen))[0]
        if out.size:
            k = int(out[0])
            extra = "" if sigma is None else f" widened by 5 sigma = {widen[k]:.3g}"
            raise InputFileError(
                f"{where}: column {column!r} ({quantity}) = {values[k]:g} at data row {k + 1} is "
                f"far outside [0, 1] (accepted as noise: [{lo:g}, {hi:g}]{extra})")
    else:
        floor = SCALE_FLOOR if quantity == "scale" else 0.0
        neg = np.nonzero(values < floor)[0]
        if neg.size:
            k = int(neg[0])
            what = (f"below {floor:g} (values in [{floor:g}, 0] are accepted as noise around 0)"
                    if floor else "negative")
            raise InputFileError(f"{where}: column {column!r} ({quantity}) = {values[k]:g} at "
                                 f"data row {k + 1} is {what}")
    return values


def series_from_arrays(t, values: dict, sigma: dict | None = None, *, source: str = "<arrays>",
                       time_column: str = "t", objective: str = "linear",
                       metadata: dict | None = None) -> MeasuredSeries:
    """A :class:`MeasuredSeries` from arrays: ``values`` maps quantity names to arrays.

    Parameters
    ----------
    t : array_like
        Times >= 0 (any order; sorted here).
    values : dict
        ``{"S": array, "scale": array, ...}``, in the order to report them.
    sigma : dict, optional
        Absolute standard deviations per quantity (all quantities or none).
    objective : {"linear", "log"}
        The space the series is fitted in (module docstring).
    metadata : dict, optional
        Metadata of ``granmix particles`` (lump_size, n_tracer, dt, relabels).
    """
    if objective not in OBJECTIVES:
        raise ParameterError(f"invalid objective {objective!r}: choose from "
                             f"{', '.join(OBJECTIVES)}")
    where = source
    t = np.asarray(t, dtype=float).ravel()
    if t.size == 0:
        raise InputFileError(f"{where}: no data rows")
    if not np.all(np.isfinite(t)):
        k = int(np.nonzero(~np.isfinite(t))[0][0])
        raise InputFileError(f"{where}: time column {time_column!r} has a non-finite value "
                             f"(NaN or inf) at data row {k + 1}")
    if np.any(t < 0):
        k = int(np.nonzero(t < 0)[0][0])
        raise InputFileError(f"{where}: time column {time_column!r} = {t[k]:g} at data row "
                             f"{k + 1} is negative; times must be >= 0")
    if not values:
        raise ParameterError("give at least one measured quantity")
    sigma = sigma or {}
    if sigma and set(sigma) != set(values):
        raise ParameterError("give a sigma column for every quantity or for none")
    order = np.argsort(t, kind="stable")
    channels = []
    for q, v in values.items():
        column = q
        if isinstance(v, tuple):  # (column, values) from read_series
            column, v = v
        arr = np.asarray(v, dtype=float).ravel()
        if arr.shape != t.shape:
            raise InputFileError(f"{where}: {q} has {arr.size} values but there are {t.size} "
                                 "times")
        sig = None
        if q in sigma:
            scol, s = sigma[q] if isinstance(sigma[q], tuple) else (f"sigma of {q}", sigma[q])
            sig = np.asarray(s, dtype=float).ravel()
            if sig.shape != t.shape:
                raise InputFileError(f"{where}: sigma of {q} has {sig.size} values but there "
                                     f"are {t.size} times")
            bad = np.nonzero(~np.isfinite(sig) | ~(sig > 0))[0]
            if bad.size:
                k = int(bad[0])
                raise InputFileError(f"{where}: sigma column {scol!r} = {sig[k]:g} at data row "
                                     f"{k + 1}; standard deviations must be finite and > 0")
        _check_values(q, column, arr, where, sig)
        if sig is not None:
            sig = sig[order]
        arr = arr[order]
        z = 1.0 - arr if q == "S" else arr
        channels.append(Channel(q, column, arr, z, sig))
    return MeasuredSeries(t=t[order], channels=channels, source=source, time_column=time_column,
                          objective=objective, metadata=dict(metadata or {}),
                          sigma_source="given" if sigma else None)


def read_series(path: str | os.PathLike, quantities="S", *, time_column: str = "t",
                sigma_columns=None, objective: str = "linear") -> MeasuredSeries:
    """Read a measured mixing curve from a CSV file.

    Parameters
    ----------
    path : path-like
        CSV with a header row; lines starting with ``#`` are comments. Extra columns are
        ignored (e.g. the output of ``granmix particles``).
    quantities : str or list of str
        ``"S"``, ``"S,scale"``, ... (names of :data:`QUANTITIES`); ``"S=M"`` reads quantity S
        from column M.
    time_column : str
        Name of the time column (default ``t``).
    sigma_columns : str or list of str, optional
        One column name per quantity, in the order of ``quantities``: the absolute standard
        deviation of each measured value. Default: the columns ``sigma_<column>`` when the
        file has one for every quantity (as ``granmix particles`` writes), else none.
    objective : {"linear", "log"}
        The space the series is fitted in (module docstring).

    Returns
    -------
    MeasuredSeries

    Raises
    ------
    InputFileError
        Unreadable file, missing column, non-numeric value, NaN, negative time, S outside
        [−0.2, 1.2], negative scale or cluster number, non-positive sigma.
    """
    pairs = parse_quantities(quantities)
    sig_names = _sigma_names(sigma_columns, pairs)
    where = str(path)
    all_lines, lines = _read_lines(path, where)
    rows = list(csv.reader([ln for _, ln in lines]))
    header = [h.strip() for h in rows[0]]
    index = {h: i for i, h in enumerate(header)}
    metadata = _read_metadata(all_lines, where)
    auto_sigma = False
    if sig_names is None and all(f"sigma_{c}" in index for _, c in pairs):
        sig_names, auto_sigma = [f"sigma_{c}" for _, c in pairs], True
    wanted = [time_column] + [c for _, c in pairs] + (sig_names or [])
    for col in wanted:
        if col not in index:
            raise InputFileError(f"{where}: no column {col!r} (columns: {', '.join(header)})")
    extra = [c for c in EXTRA_COLUMNS if c in index and c not in wanted]
    data = _numbers(lines, rows, header, index, wanted + extra, where)
    if not data[time_column]:
        raise InputFileError(f"{where}: no data rows after the header")
    values = {q: (c, data[c]) for q, c in pairs}
    sigma = None
    if sig_names:
        sigma = {q: (s, data[s]) for (q, _), s in zip(pairs, sig_names, strict=True)}
    series = series_from_arrays(data[time_column], values, sigma, source=where,
                                time_column=time_column, objective=objective,
                                metadata=metadata)
    if auto_sigma:
        series.sigma_source = "columns " + ", ".join(sig_names)
    order = np.argsort(np.asarray(data[time_column], dtype=float), kind="stable")
    series.columns = {c: np.asarray(data[c], dtype=float)[order] for c in extra}
    return series


def _sigma_names(sigma_columns, pairs) -> list[str] | None:
    if sigma_columns is None:
        return None
    sig_names = [s.strip() for s in (sigma_columns.split(",") if isinstance(sigma_columns, str)
                                     else sigma_columns)]
    if len(sig_names) != len(pairs) or not all(sig_names):
        raise ParameterError(f"--sigma-column needs one column name per quantity "
                             f"({len(pairs)}: {', '.join(q for q, _ in pairs)}), got "
                             f"{len(sig_names)}")
    return sig_names


def _read_lines(path, where: str):
    """(all lines, [(line number, line)] of the non-comment, non-blank ones)."""
    try:
        with open(path, newline="") as fh:
            all_lines = list(fh)
    except OSError as exc:
        raise InputFileError(f"cannot read {where}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputFileError(f"{where}: not a text (CSV) file") from None
    lines = [(i + 1, ln) for i, ln in enumerate(all_lines)
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputFileError(f"{where}: empty file (no header row)")
    return all_lines, lines


def _numbers(lines, rows, header, index, wanted, where) -> dict[str, list[float]]:
    data = {col: [] for col in wanted}
    for (lineno, _), row in zip(lines[1:], rows[1:], strict=True):
        if len(row) != len(header):
            raise InputFileError(f"{where}, line {lineno}: {len(row)} fields, the header has "
                                 f"{len(header)}")
        for col in wanted:
            text = row[index[col]].strip()
            try:
                x = float(text)
            except ValueError:
                raise InputFileError(f"{where}, line {lineno}: column {col!r} is not a number: "
                                     f"{text!r}") from None
            if math.isnan(x):
                raise InputFileError(f"{where}, line {lineno}: column {col!r} is NaN")
            data[col].append(x)
    return data


def _read_metadata(lines, where: str) -> dict:
    """The JSON object of a ``granmix particles`` metadata line, or {}."""
    import json

    for ln in lines[:5]:
        if ln.startswith(METADATA_PREFIX):
            try:
                meta = json.loads(ln[len(METADATA_PREFIX):])
            except json.JSONDecodeError as exc:
                raise InputFileError(f"{where}: unreadable metadata line ({exc.msg})") from None
            if not isinstance(meta, dict):
                raise InputFileError(f"{where}: the metadata line is not a JSON object")
            return meta
    return {}


def with_sigma(series, sigma: dict, source: str):
    """A copy of ``series`` whose channels carry ``sigma`` (``{quantity: σ}``; None keeps
    the channel's own)."""
    channels = [c if sigma.get(c.quantity) is None else
                Channel(c.quantity, c.column, c.measured, c.z, sigma[c.quantity])
                for c in series.channels]
    return replace(series, channels=channels, sigma_source=source)
