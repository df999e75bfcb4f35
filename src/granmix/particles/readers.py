"""Readers of particle snapshots: LAMMPS/LIGGGHTS text dumps and plain CSV tables.

A *dump* is the text written by ``dump ... custom`` (or ``atom``) in LAMMPS and LIGGGHTS::

    ITEM: TIMESTEP
    25000
    ITEM: NUMBER OF ATOMS
    420
    ITEM: BOX BOUNDS ff ff pp
    -0.032 0.032
    ...
    ITEM: ATOMS id type x y z radius
    82 1 -0.0018662 0.00283127 -0.0278918 0.002
    ...

repeated once per snapshot. The ``ATOMS`` columns may come in any order and there may be
others (velocities, forces, ...); granmix uses ``type``, the position (``x y z``, or the
unwrapped ``xu yu zu``, or the scaled ``xs ys zs`` / ``xsu ysu zsu``), ``radius`` (or
``diameter``) and ``id`` when present. ``ITEM: TIME`` and ``ITEM: UNITS`` are accepted.
A boundary flag ``pp`` on ``BOX BOUNDS`` marks a periodic direction; a dump without flags
is read as non-periodic. Files may be gzip-compressed (``.gz`` or just gzip content).

A *table* is a CSV file with a header line naming at least ``type,x,y,z,radius`` (or
``diameter``) and a ``step`` or ``t`` column; ``id`` is optional. Rows with the same
``step`` (or ``t``) form one snapshot. A table carries no box, so it is non-periodic.

The ATOMS block and tables are parsed by pandas' C reader (about 10^6 rows per second or
more); a Python loop over lines runs only to locate an error. Any problem raises
:class:`~granmix.errors.InputFileError` with the file and line.
"""

from __future__ import annotations

import glob
import gzip
import io
import os
import re
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputFileError

#: Position columns accepted, in order of preference; the scaled ones are multiplied out.
POSITION_COLUMNS = (("x", "y", "z", False), ("xu", "yu", "zu", False),
                    ("xs", "ys", "zs", True), ("xsu", "ysu", "zsu", True))


@dataclass
class Snapshot:
    """One configuration of particles.

    Attributes
    ----------
    step : int
        Timestep of the snapshot (``ITEM: TIMESTEP``, or the table's ``step`` column; for a
        table with only ``t``, the rank of the snapshot in time within its file).
    ids : ndarray of int64, shape (n,)
        Particle ids (0..n-1 when the file has none).
    types : ndarray of int64, shape (n,)
        Particle types.
    positions : ndarray of float64, shape (n, 3)
        Particle centres [length unit of the file].
    radius : ndarray of float64, shape (n,)
        Particle radii [length unit of the file].
    box_lo, box_hi : ndarray, shape (3,)
        Box bounds (the particles' bounding box for tables).
    periodic : ndarray of bool, shape (3,)
        Periodic directions.
    time : float or None
        Physical time when the file gives one (``ITEM: TIME`` or the table's ``t``).
    step_is_rank : bool
        True when ``step`` is only the rank in time (a table with ``t`` but no ``step``).
    source : str
        File the snapshot came from.
    line : int
        Line of the snapshot's first line in ``source`` (1-based).
    """

    step: int
    ids: np.ndarray
    types: np.ndarray
    positions: np.ndarray
    radius: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    periodic: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    time: float | None = None
    step_is_rank: bool = False
    source: str = ""
    line: int = 1

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self.types.shape[0])

    @property
    def box_length(self) -> np.ndarray:
        """Box edge lengths ``box_hi - box_lo``."""
        return self.box_hi - self.box_lo


# --- file access ----------------------------------------------------------------------------
def read_bytes(path: str | os.PathLike) -> bytes:
    """The content of ``path``, decompressed when it is gzip (by content, not by name)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputFileError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            return gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as exc:
            raise InputFileError(f"{p}: corrupt or truncated gzip data ({exc})") from None
    return raw


def expand_paths(patterns: Iterable[str | os.PathLike]) -> list[Path]:
    """Files named by ``patterns``: plain paths, glob patterns, or folders (all their files).

    Each pattern's matches are sorted by name; a pattern that matches nothing is an error.
    """
    out: list[Path] = []
    for pat in patterns:
        s = str(pat)
        p = Path(s)
        if p.is_dir():
            files = sorted(q for q in p.iterdir() if q.is_file() and not q.name.startswith("."))
            if not files:
                raise InputFileError(f"{p}: folder holds no files")
            out.extend(files)
        elif glob.has_magic(s):
            files = sorted(Path(q) for q in glob.glob(s) if Path(q).is_file())
            if not files:
                raise InputFileError(f"{s}: pattern matches no file")
            out.extend(files)
        elif p.is_file():
            out.append(p)
        else:
            raise InputFileError(f"{p}: no such file")
    if not out:
        raise InputFileError("no input files given")
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


def is_dump(data: bytes) -> bool:
    """True if the first non-blank line starts with ``ITEM:`` (a LAMMPS/LIGGGHTS dump)."""
    return data[:4096].lstrip()[:5] == b"ITEM:"


def read_snapshots(path: str | os.PathLike, *, radius: float | None = None) -> list[Snapshot]:
    """All snapshots in one file, dump or CSV table (recognised by content).

    Parameters
    ----------
    path : path-like
        A LAMMPS/LIGGGHTS text dump or a CSV table, plain or gzip-compressed.
    radius : float, optional
        Radius of every particle [length unit of the file], for files without a
        ``radius``/``diameter`` column. A column in the file takes precedence.
    """
    data = read_bytes(path)
    if is_dump(data):
        return parse_dump(data, str(path), radius=radius)
    return parse_table(data, str(path), radius=radius)


def iter_snapshots(patterns: Iterable[str | os.PathLike], *, radius: float | None = None
                   ) -> Iterator[Snapshot]:
    """Snapshots of every file named by ``patterns`` (see :func:`expand_paths`), file by file.

    Only one file's snapshots are held at a time; order them by ``step`` afterwards.
    """
    for p in expand_paths(patterns):
        yield from read_snapshots(p, radius=radius)


# --- numeric block parsing ------------------------------------------------------------------
def _parse_block(block: bytes, names: list[str], wanted: list[str], source: str,
                 first_line: int, n_expected: int, sep: str) -> np.ndarray:
    """Parse whitespace- or comma-separated numbers; return the ``wanted`` columns as float.

    ``first_line`` is the file line of the block's first row. Raises InputFileError naming the
    line of the first bad row.
    """
    idx = [names.index(w) for w in wanted]
    vals = None
    if not block.strip():
        vals = np.empty((0, len(idx)))
    else:
        if sep == " " and (block[:1] in (b" ", b"\t") or b"\t" in block or b"  " in block
                           or b"\n " in block):
            sep = r"\s+"   # irregular whitespace: the (slower) regex-free whitespace mode
        for s in ((sep, r"\s+") if sep == " " else (sep,)):
            try:
                df = pd.read_csv(io.BytesIO(block), sep=s, header=None, usecols=idx,
                                 dtype=np.float64, engine="c", skip_blank_lines=False)
                vals = df[idx].to_numpy(dtype=np.float64)
                break
            except (ValueError, pd.errors.ParserError):
                vals = None
    if sep == "," and vals is not None and block.count(b",") != n_expected * (len(names) - 1):
        vals = None   # some row has more (or fewer) fields than the header
    if vals is None or vals.shape[0] != n_expected or not np.isfinite(vals).all():
        _diagnose(block, names, wanted, source, first_line, n_expected, sep)
        raise InputFileError(f"{source}:{first_line}: could not parse the particle rows")
    return vals


def _diagnose(block: bytes, names, wanted, source, first_line, n_expected, sep) -> None:
    """Locate the first bad row of a block (slow path, run only on error) and raise."""
    lines = block.decode("utf-8", errors="replace").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    for k, text in enumerate(lines):
        lineno = first_line + k
        toks = text.split(",") if sep == "," else text.split()
        if not text.strip():
            raise InputFileError(f"{source}:{lineno}: blank line inside the particle rows")
        if len(toks) < len(names) or (sep == "," and len(toks) > len(names)):
            raise InputFileError(f"{source}:{lineno}: {len(toks)} values, but the header "
                                 f"names {len(names)} columns")
        for w in wanted:
            tok = toks[names.index(w)].strip()
            try:
                v = float(tok)
            except ValueError:
                raise InputFileError(f"{source}:{lineno}: column {w!r} holds {tok!r}, "
                                     "not a number") from None
            if not np.isfinite(v):
                what = "NaN" if np.isnan(v) else "an infinite value"
                raise InputFileError(f"{source}:{lineno}: column {w!r} is {what}")
    if len(lines) != n_expected:
        raise InputFileError(f"{source}:{first_line}: expected {n_expected} particle rows, "
                             f"found {len(lines)}")


def _choose_columns(names: list[str], source: str, lineno: int, radius: float | None,
                    time_columns: tuple[str, ...] = ()) -> dict:
    """Which columns hold type, position, radius and id; errors name the header line."""
    if "type" not in names:
        raise InputFileError(f"{source}:{lineno}: missing column 'type' "
                             f"(columns: {' '.join(names)})")
    pos = None
    for cx, cy, cz, scaled in POSITION_COLUMNS:
        if cx in names and cy in names and cz in names:
            pos = ([cx, cy, cz], scaled)
            break
    if pos is None:
        raise InputFileError(f"{source}:{lineno}: missing position columns x y z (or xu yu zu, "
                             f"xs ys zs) (columns: {' '.join(names)})")
    if "radius" in names:
        rad = ("radius", 1.0)
    elif "diameter" in names:
        rad = ("diameter", 0.5)
    elif radius is not None:
        rad = None
    else:
        raise InputFileError(f"{source}:{lineno}: missing column 'radius' (or 'diameter'); "
                             "give the particle radius with --radius if all are equal")
    wanted = ["type", *pos[0]] + ([rad[0]] if rad else []) + (["id"] if "id" in names else [])
    wanted += [c for c in time_columns if c in names]
    return {"wanted": wanted, "pos": pos, "rad": rad}


def _columns_to_arrays(vals: np.ndarray, spec: dict, source: str, first_line: int,
                       radius: float | None, box_lo=None, box_hi=None):
    wanted = spec["wanted"]
    col = {w: vals[:, i] for i, w in enumerate(wanted)}
    types_f = col["type"]
    types = types_f.astype(np.int64)
    bad = np.nonzero(types != types_f)[0]
    if bad.size:
        raise InputFileError(f"{source}:{first_line + int(bad[0])}: particle type "
                             f"{float(types_f[bad[0]])!r} is not an integer")
    positions = np.column_stack([col[c] for c in spec["pos"][0]])
    if spec["pos"][1]:
        positions = box_lo + positions * (box_hi - box_lo)
    if spec["rad"] is None:
        if not (radius is not None and radius > 0 and np.isfinite(radius)):
            raise InputFileError(f"--radius must be a positive number, got {radius!r}")
        r = np.full(types.shape[0], float(radius))
    else:
        r = col[spec["rad"][0]] * spec["rad"][1]
        bad = np.nonzero(~(r > 0))[0]
        if bad.size:
            name = spec["rad"][0]
            raise InputFileError(f"{source}:{first_line + int(bad[0])}: particle {name} "
                                 f"{float(col[name][bad[0]])!r} is not > 0")
    ids = col["id"].astype(np.int64) if "id" in col else np.arange(types.shape[0])
    return ids, types, np.ascontiguousarray(positions), r


# --- LAMMPS / LIGGGHTS dumps ----------------------------------------------------------------
def _integer(tok: str, what: str) -> int:
    try:
        return int(tok)
    except ValueError:
        pass
    try:
        v = float(tok)
    except ValueError:
        v = float("nan")
    if not (np.isfinite(v) and v == round(v)):
        raise InputFileError(f"{what} {tok!r} is not an integer")
    return int(v)


class _Lines:
    """Line cursor over bytes that tracks the 1-based line number."""

    def __init__(self, data: bytes):
        self.data = data
        self.pos = 0
        self.lineno = 0

    def next(self) -> bytes | None:
        if self.pos >= len(self.data):
            return None
        end = self.data.find(b"\n", self.pos)
        if end < 0:
            end = len(self.data)
        line = self.data[self.pos:end]
        self.pos = end + 1
        self.lineno += 1
        return line.rstrip(b"\r")


#: The start of the next ``ITEM:`` line (LAMMPS allows blanks and tabs before it).
_NEXT_ITEM = re.compile(rb"\n[ \t]*ITEM:")


class _DumpHeader:
    """The items of one snapshot read so far (``TIMESTEP``, ``TIME``, atoms, box)."""

    def __init__(self):
        self.step = self.n_atoms = self.time = self.box = None
        self.start_line = 1


def _need(cur: _Lines, source: str, what: str) -> str:
    line = cur.next()
    if line is None:
        raise InputFileError(f"{source}:{cur.lineno + 1}: file ends inside the header "
                             f"(expected {what})")
    return line.decode("utf-8", errors="replace").strip()


def _read_time(cur: _Lines, source: str) -> float:
    tok = _need(cur, source, "time")
    try:
        value = float(tok)
    except ValueError:
        raise InputFileError(f"{source}:{cur.lineno}: time {tok!r} is not a number") from None
    if not np.isfinite(value):
        raise InputFileError(f"{source}:{cur.lineno}: time {tok!r} is not finite")
    return value


def _read_box(cur: _Lines, source: str, item: str, lineno: int):
    """The three lines of ``ITEM: BOX BOUNDS [xy xz yz] [flags]``: (lo, hi, periodic)."""
    flags = item[len("BOX BOUNDS"):].split()
    triclinic = flags[:3] == ["xy", "xz", "yz"]
    bflags = flags[3:] if triclinic else flags
    if bflags and len(bflags) != 3:
        raise InputFileError(f"{source}:{lineno}: expected three boundary flags "
                             f"(e.g. 'pp pp ff'), found {' '.join(bflags)!r}")
    periodic = np.array([f == "pp" for f in bflags] if bflags else [False] * 3)
    lo, hi, tilt = np.zeros(3), np.zeros(3), np.zeros(3)
    for d in range(3):
        tok = _need(cur, source, "box bounds").split()
        try:
            v = [float(t) for t in tok]
        except ValueError:
            v = []
        if len(v) != (3 if triclinic else 2) or not np.isfinite(v).all():
            raise InputFileError(f"{source}:{cur.lineno}: malformed box bounds "
                                 f"{' '.join(tok)!r}")
        lo[d], hi[d] = v[0], v[1]
        if triclinic:
            tilt[d] = v[2]
    if triclinic and np.any(tilt != 0) and periodic.any():
        raise InputFileError(f"{source}:{lineno}: periodic triclinic boxes with "
                             "non-zero tilt are not supported")
    bad = np.nonzero(~(hi >= lo))[0]
    if bad.size:
        raise InputFileError(f"{source}:{lineno}: box bound lo > hi along {'xyz'[bad[0]]}")
    bad = np.nonzero(periodic & ~(hi > lo))[0]
    if bad.size:
        raise InputFileError(f"{source}:{lineno}: periodic box has zero length along "
                             f"{'xyz'[bad[0]]}")
    return lo, hi, periodic


def _read_atoms(data: bytes, cur: _Lines, head: _DumpHeader, item: str, lineno: int,
                source: str, radius: float | None) -> Snapshot:
    """The ``ITEM: ATOMS`` block of the current snapshot; moves ``cur`` past it."""
    names = item[len("ATOMS"):].split()
    missing = [w for w, v in (("TIMESTEP", head.step), ("NUMBER OF ATOMS", head.n_atoms),
                              ("BOX BOUNDS", head.box)) if v is None]
    if missing:
        raise InputFileError(f"{source}:{lineno}: ITEM: ATOMS without ITEM: "
                             f"{missing[0]} before it")
    if len(set(names)) != len(names):
        raise InputFileError(f"{source}:{lineno}: repeated column names in ITEM: ATOMS")
    spec = _choose_columns(names, source, lineno, radius)
    start = cur.pos
    nxt = _NEXT_ITEM.search(data, max(start - 1, 0)) if start > 0 else None
    end = len(data) if nxt is None else nxt.start() + 1
    stop = end
    while stop > start and data[stop - 1] in b" \t\r\n":
        stop -= 1
    n_lines = data.count(b"\n", start, stop) + 1 if stop > start else 0
    step, n_atoms = head.step, head.n_atoms
    if n_lines < n_atoms:
        raise InputFileError(
            f"{source}:{lineno + n_lines + 1}: truncated snapshot at step {step}: "
            f"NUMBER OF ATOMS is {n_atoms} but the ATOMS block has {n_lines} rows")
    if n_lines > n_atoms:
        raise InputFileError(
            f"{source}:{lineno + n_atoms + 1}: snapshot at step {step} has "
            f"{n_lines} rows, more than NUMBER OF ATOMS = {n_atoms}")
    vals = _parse_block(data[start:stop], names, spec["wanted"], source, lineno + 1,
                        n_atoms, " ")
    lo, hi, periodic = head.box
    ids, types, positions, r = _columns_to_arrays(vals, spec, source, lineno + 1, radius,
                                                  lo, hi)
    cur.pos = end
    cur.lineno = lineno + data.count(b"\n", start, end)   # rows and blank lines
    return Snapshot(step=step, ids=ids, types=types, positions=positions, radius=r,
                    box_lo=lo.copy(), box_hi=hi.copy(), periodic=periodic.copy(),
                    time=head.time, source=source, line=head.start_line)


def _read_item(cur: _Lines, head: _DumpHeader, item: str, lineno: int, source: str) -> None:
    """One header item of a snapshot (everything but ``ATOMS``) into ``head``."""
    if item == "TIMESTEP":
        if head.step is not None:
            raise InputFileError(f"{source}:{lineno}: snapshot at step {head.step} has no "
                                 "ITEM: ATOMS block")
        head.start_line = lineno
        tok = _need(cur, source, "the timestep")
        head.step = _integer(tok, f"{source}:{cur.lineno}: timestep")
    elif item == "TIME":
        head.time = _read_time(cur, source)
    elif item == "UNITS":
        _need(cur, source, "units")
    elif item == "NUMBER OF ATOMS":
        tok = _need(cur, source, "the number of atoms")
        head.n_atoms = _integer(tok, f"{source}:{cur.lineno}: number of atoms")
        if head.n_atoms < 0:
            raise InputFileError(f"{source}:{cur.lineno}: negative number of atoms")
    elif item.startswith("BOX BOUNDS"):
        head.box = _read_box(cur, source, item, lineno)
    else:
        raise InputFileError(f"{source}:{lineno}: unknown item {'ITEM: ' + item!r}")


def parse_dump(data: bytes, source: str = "<dump>", *, radius: float | None = None
               ) -> list[Snapshot]:
    """Parse the text of a LAMMPS/LIGGGHTS dump into its snapshots (see module docstring).

    Any run of blanks and tabs separates words, on ``ITEM:`` lines as in the rows, as LAMMPS
    itself reads them. Every loop advances through ``data``, so parsing ends for any input.
    """
    cur = _Lines(data)
    snaps: list[Snapshot] = []
    head = _DumpHeader()
    while (line := cur.next()) is not None:
        text = line.decode("utf-8", errors="replace").strip()
        if not text:
            continue
        if not text.startswith("ITEM:"):
            raise InputFileError(f"{source}:{cur.lineno}: expected an 'ITEM:' line, "
                                 f"found {text[:40]!r}")
        item = " ".join(text[5:].split())
        if item.startswith("ATOMS"):
            snaps.append(_read_atoms(data, cur, head, item, cur.lineno, source, radius))
            head = _DumpHeader()
        else:
            _read_item(cur, head, item, cur.lineno, source)
    if head.step is not None:
        raise InputFileError(f"{source}:{cur.lineno}: file ends before the ITEM: ATOMS block "
                             f"of step {head.step}")
    if not snaps:
        raise InputFileError(f"{source}: no snapshot (no ITEM: ATOMS block)")
    return snaps


# --- CSV tables -----------------------------------------------------------------------------
def parse_table(data: bytes, source: str = "<table>", *, radius: float | None = None
                ) -> list[Snapshot]:
    """Parse a CSV table of particles (see module docstring) into snapshots by step (or t)."""
    head, _, body = data.partition(b"\n")
    names = [c.strip() for c in head.decode("utf-8", errors="replace").strip().split(",")]
    if len(names) < 2:
        raise InputFileError(f"{source}:1: not a LAMMPS/LIGGGHTS dump (no 'ITEM:' line) nor a "
                             "CSV table (no comma-separated header)")
    if len(set(names)) != len(names):
        raise InputFileError(f"{source}:1: repeated column names in the header")
    if "step" not in names and "t" not in names:
        raise InputFileError(f"{source}:1: missing column 'step' (or 't') "
                             f"(columns: {','.join(names)})")
    spec = _choose_columns(names, source, 1, radius, time_columns=("step", "t"))
    stripped = body.rstrip()
    n_rows = stripped.count(b"\n") + 1 if stripped else 0
    if n_rows == 0:
        raise InputFileError(f"{source}: table has a header but no rows")
    vals = _parse_block(stripped + b"\n", names, spec["wanted"], source, 2, n_rows, ",")
    wanted = spec["wanted"]
    key_name = "step" if "step" in names else "t"
    key = vals[:, wanted.index(key_name)]
    if key_name == "step":
        bad = np.nonzero(key != np.round(key))[0]
        if bad.size:
            raise InputFileError(f"{source}:{2 + int(bad[0])}: step {key[bad[0]]!r} is not an "
                                 "integer")
    t_col = vals[:, wanted.index("t")] if "t" in names else None
    order = np.argsort(key, kind="stable")
    uniq, first = np.unique(key[order], return_index=True)
    bounds = list(first) + [len(order)]
    snaps = []
    for k in range(len(uniq)):
        rows = order[bounds[k]:bounds[k + 1]]
        sub = vals[rows]
        first_line = 2 + int(rows.min())
        ids, types, positions, r = _columns_to_arrays(sub, spec, source, first_line, radius)
        lo = (positions - r[:, None]).min(axis=0)
        hi = (positions + r[:, None]).max(axis=0)
        step = int(uniq[k]) if key_name == "step" else k
        time = None
        if t_col is not None:
            tv = np.unique(t_col[rows])
            if tv.size != 1:
                raise InputFileError(f"{source}:{first_line}: rows of step {step} have "
                                     "different t values")
            time = float(tv[0])
        snaps.append(Snapshot(step=step, ids=ids, types=types, positions=positions, radius=r,
                              box_lo=lo, box_hi=hi, periodic=np.zeros(3, dtype=bool),
                              time=time, step_is_rank=key_name == "t", source=source,
                              line=first_line))
    return snaps
