"""Output helpers: atomic file writes and the CSV/JSON table format of the CLI.

Files are written to a temporary sibling and renamed into place, so a failure never leaves a
half-written output file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .errors import GranmixError


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds."""
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise GranmixError(f"cannot write {target}: directory {parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix or ".tmp",
                               dir=parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "%.17g" % float(v)
    return str(v)


def table_to_csv(columns: dict[str, np.ndarray]) -> str:
    """CSV text of equal-length columns, floats at full precision (``%.17g``)."""
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    lines = [",".join(names)]
    for row in zip(*arrays, strict=True):
        lines.append(",".join(_fmt(v) for v in row))
    return "\n".join(lines) + "\n"


def _json_value(v):
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.ndarray):
        return [_json_value(x) for x in v.tolist()]
    if isinstance(v, dict):
        return {str(k): _json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    return v


def to_json(obj, indent: int | None = 2) -> str:
    """JSON text of ``obj`` with numpy values converted; non-finite floats become null."""
    return json.dumps(_json_value(obj), indent=indent, allow_nan=False) + "\n"


def emit(text: str, output: str | os.PathLike | None) -> None:
    """Write ``text`` to ``output`` atomically, or to stdout when ``output`` is None or '-'."""
    if output is None or str(output) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        atomic_write_text(output, text)


def write_trajectories(ds, path) -> None:
    """Write per-run trajectories atomically: ``.nc`` as NetCDF, anything else as CSV.

    The CSV is in long format, one row per (run, theta).
    """
    path = os.fspath(path)
    with atomic_path(path) as tmp:
        if path.endswith(".nc"):
            out = ds.copy()
            for name in out.data_vars:
                if out[name].dtype.kind in "iu":
                    out[name] = out[name].astype(np.float64)
            out["run"] = out["run"].astype(np.int32)
            out.to_netcdf(tmp, engine="scipy")
        else:
            df = ds[["C0", "C1", "S", "Cavg", "Cavg_norm"]].to_dataframe().reset_index()
            df.to_csv(tmp, index=False, float_format="%.17g")
