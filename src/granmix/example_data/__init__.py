"""Example data shipped with granmix: DEM dumps of a drum, their particles series, a curve.

Each data set is described in ``manifest.json`` beside this file (what it is, how it was
made, and a command to try on it); ``examples/make_example_data.py`` in the repository
rebuilds them. ``granmix example list`` and ``granmix example copy NAME DIR`` are the
command-line side of :func:`names` and :func:`copy`.
"""

from __future__ import annotations

import json
import shutil
from functools import cache
from importlib import resources
from pathlib import Path

from ..errors import ParameterError


@cache
def manifest() -> dict:
    """The manifest: ``{name: {kind, files, description, made_by, try, ...}}``."""
    return json.loads(resources.files(__name__).joinpath("manifest.json").read_text())


def names() -> list[str]:
    """The names of the shipped data sets."""
    return list(manifest())


def _entry(name: str) -> dict:
    data = manifest()
    if name not in data:
        raise ParameterError(f"no example named {name!r}: choose one of {', '.join(data)} "
                             "(or all)")
    return data[name]


def path(name: str) -> Path:
    """Where data set ``name`` lives inside the installed package (read it, don't edit it).

    A directory for the drum dumps, else the file.
    """
    files = _entry(name)["files"]
    first = Path(str(resources.files(__name__).joinpath(files[0])))
    return first.parent if len(files) > 1 else first


def size(name: str) -> int:
    """Bytes of data set ``name``."""
    root = resources.files(__name__)
    total = 0
    for f in _entry(name)["files"]:
        with resources.as_file(root.joinpath(f)) as p:
            total += p.stat().st_size
    return total


def copy(name: str, dest, *, overwrite: bool = False) -> list[Path]:
    """Copy data set ``name`` (or ``"all"``) into the folder ``dest``; returns the new paths.

    The layout is kept (the drum dumps go to ``dest/drum/``). Existing files are refused
    unless ``overwrite``, before anything is copied.
    """
    chosen = names() if name == "all" else [name]
    files = [f for n in chosen for f in _entry(n)["files"]]
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise ParameterError(f"{dest} exists and is not a folder")
    targets = [dest / f for f in files]
    clash = [t for t in targets if t.exists()]
    if clash and not overwrite:
        raise ParameterError(f"{clash[0]} exists ({len(clash)} file(s) would be overwritten; "
                             "use --force)")
    root = resources.files(__name__)
    for f, target in zip(files, targets, strict=True):
        target.parent.mkdir(parents=True, exist_ok=True)
        with resources.as_file(root.joinpath(f)) as src:
            tmp = target.with_name(target.name + ".part")
            shutil.copyfile(src, tmp)
            tmp.replace(target)
    return targets


__all__ = ["manifest", "names", "path", "size", "copy"]
