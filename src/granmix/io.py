"""Output helpers: atomic file writes and the CSV/JSON table format of the CLI.

Files are written to a temporary sibling and renamed into place, so a failure never leaves a
half-written output file. Inside a :func:`transaction` (every CLI command runs in one) a
failure also removes the outputs already finished and restores the files they replaced.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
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


class _Transaction:
    """Outputs written by one command: kept together on success, all undone on failure.

    Each write renames its finished temporary file into place at once (so later steps can
    read it back, as the paper report does), keeping a hard link to the file it replaced.
    :meth:`rollback` puts every replaced file back and removes every new one.
    """

    def __init__(self):
        self.written: list[tuple[Path, Path | None]] = []  # (target, backup of old file)
        self.folders: list[Path] = []  # created by the command, parents first

    def replace(self, tmp: Path, target: Path) -> None:
        backup = None
        if target.is_file():
            backup = target.with_name(f".{target.name}.{os.getpid()}.{len(self.written)}.bak")
            try:
                os.link(target, backup)
            except OSError:  # file systems without hard links
                shutil.copy2(target, backup)
        self.written.append((target, backup))
        os.replace(tmp, target)

    def commit(self) -> None:
        for _, backup in self.written:
            if backup is not None:
                with contextlib.suppress(OSError):
                    os.unlink(backup)
        self.written.clear()
        self.folders.clear()

    def rollback(self) -> None:
        for target, backup in reversed(self.written):
            with contextlib.suppress(OSError):
                if backup is not None:
                    os.replace(backup, target)
                else:
                    os.unlink(target)
        self.written.clear()
        for folder in reversed(self.folders):  # only if empty: never a file we did not write
            with contextlib.suppress(OSError):
                folder.rmdir()
        self.folders.clear()


#: The running command's outputs (see :func:`transaction`), and temporary files being written.
_transaction: _Transaction | None = None
_temporaries: set[str] = set()


@contextlib.contextmanager
def transaction() -> Iterator[None]:
    """All files written through :func:`atomic_path` inside the block, or none of them.

    If the block raises (or the process is interrupted, see :func:`discard_partial_outputs`),
    every output it wrote is removed and every file it replaced is restored.
    """
    global _transaction
    outer, _transaction = _transaction, _Transaction()
    try:
        yield
        _transaction.commit()
    except BaseException:
        _transaction.rollback()
        raise
    finally:
        _transaction = outer


def make_directory(path: str | os.PathLike) -> Path:
    """Create the output folder ``path`` and its missing parents.

    Inside a :func:`transaction` the folders it created are outputs too: a failed or
    interrupted command removes them again (once empty), as ``granmix paper --out`` needs.
    """
    path = Path(path)
    missing = []
    probe = path
    while not probe.exists() and probe != probe.parent:
        missing.append(probe)
        probe = probe.parent
    path.mkdir(parents=True, exist_ok=True)
    if _transaction is not None:
        _transaction.folders.extend(reversed(missing))
    return path


def discard_partial_outputs() -> None:
    """Remove temporary files being written and undo the running transaction (on a signal)."""
    for tmp in list(_temporaries):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    _temporaries.clear()
    if _transaction is not None:
        _transaction.rollback()


def check_output_path(path: str | os.PathLike, extensions=None) -> Path:
    """Refuse an output path that cannot be written, before any work is done.

    The directory must exist and be writable, the target must not be a directory, and with
    ``extensions`` (lower-case, with the dot) its suffix must be one of them. Raises
    :class:`GranmixError` naming the path.
    """
    target = Path(path)
    if not str(path).strip():
        raise GranmixError("empty output path")
    parent = target.parent if str(target.parent) else Path(".")
    if target.is_dir() or str(path).endswith(os.sep):
        raise GranmixError(f"cannot write {str(path)!r}: it is a directory, not a file")
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise GranmixError(f"cannot write {str(path)!r}: directory {str(parent)!r} {what}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise GranmixError(f"cannot write {str(path)!r}: directory {str(parent)!r} is not "
                           "writable")
    if extensions is not None and target.suffix.lower() not in extensions:
        raise GranmixError(f"cannot write {str(path)!r}: unknown extension "
                           f"{target.suffix or '(none)'!r}; give an extension among "
                           f"{', '.join(extensions)}")
    return target


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds."""
    target = check_output_path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix or ".tmp",
                               dir=target.parent if str(target.parent) else ".")
    os.close(fd)
    _temporaries.add(tmp)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
    try:
        yield Path(tmp)
        if _transaction is not None:
            _transaction.replace(Path(tmp), target)
        else:
            os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        _temporaries.discard(tmp)


#: The real standard error while :func:`stderr_to_null` has file descriptor 2 on the null
#: device (None outside it).
_saved_stderr: int | None = None


@contextlib.contextmanager
def stderr_to_null() -> Iterator[None]:
    """File descriptor 2 on the null device while the body runs (Python's ``sys.stderr``
    writes there too): processes started meanwhile keep it as their stderr. A signal handler
    that must still reach the user writes to :func:`real_stderr`."""
    global _saved_stderr
    null = os.open(os.devnull, os.O_WRONLY)
    saved, outer = os.dup(2), _saved_stderr
    try:
        os.dup2(null, 2)
        _saved_stderr = saved if outer is None else outer
        yield
    finally:
        _saved_stderr = outer
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def real_stderr() -> int:
    """The file descriptor of the user's standard error, even inside :func:`stderr_to_null`."""
    return 2 if _saved_stderr is None else _saved_stderr


#: The integers a NetCDF-3 file holds (its widest integer type is 32 bits).
_NC3_INT = np.iinfo(np.int32)


def _nc3_value(value):
    """``value`` as NetCDF-3 can hold it: an integer beyond 32 bits as a float (exact up to
    2^53, which covers every size and count granmix writes)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        if not _NC3_INT.min <= value <= _NC3_INT.max:
            return float(value)
    return value


def write_netcdf3(ds, path: str | os.PathLike, **kwargs) -> None:
    """Write an :class:`xarray.Dataset` to NetCDF-3 (scipy's writer) atomically.

    Integers that do not fit 32 bits, in attributes or variables (a ``max_size`` of 2^40, a
    size coordinate), are stored as floats instead of failing the write.
    """
    out = ds.copy()
    out.attrs = {k: _nc3_value(v) for k, v in ds.attrs.items()}
    for name, var in out.variables.items():
        var.attrs = {k: _nc3_value(v) for k, v in var.attrs.items()}
        if var.dtype.kind in "iu" and var.size and not (
                _NC3_INT.min <= var.values.min() and var.values.max() <= _NC3_INT.max):
            out[name] = var.astype(np.float64)
    with atomic_path(path) as tmp:
        out.to_netcdf(tmp, engine="scipy", **kwargs)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _fmt(v, missing: str | None = None) -> str:
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return "%.17g" % f if missing is None or math.isfinite(f) else missing
    return str(v)


def table_to_csv(columns: dict[str, np.ndarray], missing: str | None = None) -> str:
    """CSV text of equal-length columns, floats at full precision (``%.17g``).

    With ``missing`` (``""`` for ``granmix solve``), a non-finite value is written as it,
    an empty field that CSV readers take as missing, instead of ``nan`` or ``inf``.
    """
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    lines = [",".join(names)]
    for row in zip(*arrays, strict=True):
        lines.append(",".join(_fmt(v, missing) for v in row))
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
