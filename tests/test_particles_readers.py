"""Readers of LAMMPS/LIGGGHTS dumps and CSV tables: format variants and malformed input."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from granmix.errors import InputFileError
from granmix.particles import expand_paths, parse_dump, parse_table, read_snapshots

DATA = Path(__file__).parent / "data" / "particles"


def dump_text(step, positions, types, radius, *, columns=("id", "type", "x", "y", "z", "radius"),
              box=((0, 10), (0, 10), (0, 10)), flags="ff ff ff", extra_items="",
              trailing=" ", fmt="%.10g") -> str:
    """Text of one dump snapshot with the given ATOMS columns (others filled with zeros)."""
    positions = np.asarray(positions, dtype=float)
    n = len(positions)
    lo = np.array([b[0] for b in box], dtype=float)
    hi = np.array([b[1] for b in box], dtype=float)
    values = {"id": np.arange(1, n + 1), "type": np.asarray(types),
              "x": positions[:, 0], "y": positions[:, 1], "z": positions[:, 2],
              "radius": np.broadcast_to(radius, (n,)),
              "diameter": 2 * np.broadcast_to(radius, (n,))}
    for k, c in enumerate("xyz"):
        values[c + "u"] = positions[:, k]
        values[c + "s"] = (positions[:, k] - lo[k]) / (hi[k] - lo[k])
    lines = [extra_items + "ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(n),
             f"ITEM: BOX BOUNDS {flags}".rstrip()]
    lines += [" ".join(str(v) for v in b) for b in box]
    lines.append("ITEM: ATOMS " + " ".join(columns) + trailing)
    cols = [values.get(c, np.zeros(n)) for c in columns]
    for i in range(n):
        lines.append(" ".join(fmt % float(col[i]) if c not in ("id", "type") else
                              str(int(col[i])) for c, col in zip(columns, cols, strict=True))
                     + trailing)
    return "\n".join(lines) + "\n"


def random_config(n=50, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * 10
    types = rng.integers(1, 3, n)
    return pos, types


# --- variants -------------------------------------------------------------------------------
def test_dump_columns_any_order_extra_columns_and_values():
    pos, types = random_config()
    text = dump_text(100, pos, types, 0.25,
                     columns=("vx", "radius", "z", "type", "fx", "x", "id", "y", "omegaz"))
    (s,) = parse_dump(text.encode(), "a.dump")
    assert s.step == 100 and s.n == 50
    np.testing.assert_allclose(s.positions, pos, rtol=1e-9)
    np.testing.assert_array_equal(s.types, types)
    np.testing.assert_allclose(s.radius, 0.25)
    np.testing.assert_array_equal(s.ids, np.arange(1, 51))
    assert not s.periodic.any()


@pytest.mark.parametrize("columns", [("id", "type", "xu", "yu", "zu", "diameter"),
                                     ("id", "type", "xs", "ys", "zs", "radius"),
                                     ("type", "x", "y", "z", "radius")])
def test_dump_unwrapped_scaled_diameter_and_no_id(columns):
    pos, types = random_config(seed=1)
    box = ((-2, 12), (0, 10), (1, 11))
    pos[:, 2] = np.clip(pos[:, 2], 1, 10)
    (s,) = parse_dump(dump_text(5, pos, types, 0.3, columns=columns, box=box).encode(), "b")
    np.testing.assert_allclose(s.positions, pos, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(s.radius, 0.3)
    np.testing.assert_allclose(s.box_lo, [-2, 0, 1])
    np.testing.assert_allclose(s.box_hi, [12, 10, 11])


def test_dump_periodic_flags_time_units_and_triclinic_without_tilt():
    pos, types = random_config(seed=2)
    text = dump_text(7, pos, types, 0.2, flags="pp ff pp",
                     extra_items="ITEM: UNITS\nsi\nITEM: TIME\n0.125\n")
    (s,) = parse_dump(text.encode(), "c")
    np.testing.assert_array_equal(s.periodic, [True, False, True])
    assert s.time == 0.125
    tri = dump_text(7, pos, types, 0.2, flags="xy xz yz pp pp ff",
                    box=((0, 10, 0), (0, 10, 0), (0, 10, 0)))
    (t,) = parse_dump(tri.encode(), "d")
    np.testing.assert_array_equal(t.periodic, [True, True, False])
    np.testing.assert_allclose(t.box_hi, [10, 10, 10])
    tilted = tri.replace("0 10 0\n", "0 10 0.5\n", 1)
    with pytest.raises(InputFileError, match="triclinic"):
        parse_dump(tilted.encode(), "e")


def test_dump_irregular_whitespace_and_no_trailing_space():
    pos, types = random_config(seed=3)
    ref = parse_dump(dump_text(1, pos, types, 0.2).encode(), "f")[0]
    text = dump_text(1, pos, types, 0.2, trailing="")
    lines = text.split("\n")
    lines[9] = "  " + lines[9].replace(" ", " \t ")   # leading and mixed whitespace on a row
    lines[12] = lines[12] + "   "
    (s,) = parse_dump("\n".join(lines).encode(), "g")
    np.testing.assert_allclose(s.positions, ref.positions)
    np.testing.assert_array_equal(s.types, ref.types)


def test_multi_snapshot_gz_and_globs(tmp_path):
    pos, types = random_config(seed=4)
    text = "".join(dump_text(st, pos + st / 1000, types, 0.2) for st in (300, 100, 200))
    (tmp_path / "run.dump.gz").write_bytes(gzip.compress(text.encode()))
    (tmp_path / "nogzsuffix").write_bytes(gzip.compress(dump_text(400, pos, types, 0.2).encode()))
    snaps = read_snapshots(tmp_path / "run.dump.gz")
    assert [s.step for s in snaps] == [300, 100, 200]        # file order; the driver sorts
    np.testing.assert_allclose(snaps[1].positions, pos + 0.1)
    assert read_snapshots(tmp_path / "nogzsuffix")[0].step == 400
    for i in (3, 1, 2):
        (tmp_path / f"dump{i}.liggghts").write_text(dump_text(i, pos, types, 0.2))
    files = expand_paths([str(tmp_path / "dump*.liggghts")])
    assert [f.name for f in files] == ["dump1.liggghts", "dump2.liggghts", "dump3.liggghts"]
    assert len(expand_paths([tmp_path])) == 5                # a folder: all its files
    assert len(expand_paths([tmp_path / "dump1.liggghts", str(tmp_path / "dump1*")])) == 1
    with pytest.raises(InputFileError, match="matches no file"):
        expand_paths([str(tmp_path / "*.nothing")])
    with pytest.raises(InputFileError, match="no such file"):
        expand_paths([tmp_path / "missing.dump"])


def test_empty_snapshot_parses():
    text = dump_text(3, np.zeros((0, 3)), np.zeros(0, int), 0.2)
    pos, types = random_config(seed=5)
    text += dump_text(4, pos, types, 0.2)
    a, b = parse_dump(text.encode(), "h")
    assert a.n == 0 and b.n == 50


def test_real_liggghts_dump():
    """Snapshots written by LIGGGHTS 3.8 (examples/drum): trailing spaces, 'ff' flags."""
    snaps = read_snapshots(DATA / "drum.dump.gz")
    assert len(snaps) >= 5
    steps = [s.step for s in snaps]
    assert steps == sorted(steps)
    for s in snaps:
        assert s.n == snaps[0].n
        np.testing.assert_allclose(s.radius, 0.002)
        assert set(np.unique(s.types)) == {1, 2}
        assert not s.periodic.any()
        # every particle inside the drum of radius 30 mm, length 16 mm (axis y)
        assert np.all(np.hypot(s.positions[:, 0], s.positions[:, 2]) < 0.030)
        assert np.all((s.positions[:, 1] > 0) & (s.positions[:, 1] < 0.016))


# --- tables ---------------------------------------------------------------------------------
def table_text(rows, header="step,id,type,x,y,z,radius"):
    return header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n"


def test_table_by_step_and_by_t(tmp_path):
    rows = [(20, 1, 1, 0, 0, 0, 0.5), (10, 1, 2, 1, 1, 1, 0.5), (20, 2, 2, 1, 0, 0, 0.5),
            (10, 2, 1, 2, 2, 2, 0.5)]
    snaps = parse_table(table_text(rows).encode(), "t.csv")
    assert [s.step for s in snaps] == [10, 20]
    np.testing.assert_allclose(snaps[0].positions, [[1, 1, 1], [2, 2, 2]])
    np.testing.assert_array_equal(snaps[1].types, [1, 2])
    rows_t = [(r[0] / 100, *r[2:-1], 0.25) for r in rows]
    snaps_t = parse_table(table_text(rows_t, "t,type,x,y,z,diameter").encode(), "u.csv")
    assert [s.time for s in snaps_t] == [0.1, 0.2]
    assert all(s.step_is_rank for s in snaps_t)
    np.testing.assert_allclose(snaps_t[0].radius, 0.125)
    p = tmp_path / "table.csv.gz"
    p.write_bytes(gzip.compress(table_text(rows).encode()))
    assert len(read_snapshots(p)) == 2


# --- malformed input ------------------------------------------------------------------------
@pytest.fixture
def good_dump():
    pos, types = random_config(n=20, seed=6)
    return dump_text(10, pos, types, 0.2)


def _err(text, match, **kw):
    with pytest.raises(InputFileError, match=match) as info:
        parse_dump(text.encode(), "bad.dump", **kw)
    msg = str(info.value)
    assert msg.startswith("bad.dump") and "\n" not in msg
    return msg


def test_missing_column(good_dump):
    _err(good_dump.replace(" radius ", " "), r"bad.dump:9: missing column 'radius'")
    _err(good_dump.replace("type x", "kind x"), r"bad.dump:9: missing column 'type'")
    _err(good_dump.replace(" z ", " q "), r"bad.dump:9: missing position columns")
    # with --radius, a dump without radius column is fine
    text = good_dump.replace(" radius ", " ")
    (s,) = parse_dump(text.encode(), "ok", radius=0.7)
    np.testing.assert_allclose(s.radius, 0.7)


def test_truncated_snapshot(good_dump):
    lines = good_dump.split("\n")
    text = "\n".join(lines[:9 + 12]) + "\n"
    _err(text, r"bad.dump:22: truncated snapshot at step 10: NUMBER OF ATOMS is 20 but the "
               r"ATOMS block has 12 rows")
    # the second snapshot truncated, followed by a third
    two = good_dump + text + good_dump.replace("\n10\n", "\n30\n", 1)
    _err(two, r"bad.dump:51: truncated snapshot at step 10")
    _err(good_dump + "ITEM: TIMESTEP\n20\nITEM: NUMBER OF ATOMS\n", r"file ends inside the header")
    _err(good_dump + "ITEM: TIMESTEP\n20\n", r"file ends before the ITEM: ATOMS block of step 20")
    _err(lines[0] + "\n" + lines[1] + "\n" + "\n".join(lines[4:]), r"without ITEM: NUMBER OF ATOMS")


def test_nan_and_non_numeric_values(good_dump):
    lines = good_dump.split("\n")
    row = lines[14].split(" ")
    row[3] = "nan"
    bad = lines[:14] + [" ".join(row)] + lines[15:]
    _err("\n".join(bad), r"bad.dump:15: column 'y' is NaN")
    row[3] = "0.3x"
    bad = lines[:14] + [" ".join(row)] + lines[15:]
    _err("\n".join(bad), r"bad.dump:15: column 'y' holds '0.3x', not a number")
    row = lines[16].split(" ")
    bad = lines[:16] + [" ".join(row[:3])] + lines[17:]
    _err("\n".join(bad), r"bad.dump:17: 3 values, but the header names 6 columns")
    row = lines[11].split(" ")
    row[5] = "-0.1"
    bad = lines[:11] + [" ".join(row)] + lines[12:]
    _err("\n".join(bad), r"bad.dump:12: particle radius -0.1 is not > 0")
    row[5], row[1] = "0.1", "1.5"
    bad = lines[:11] + [" ".join(row)] + lines[12:]
    _err("\n".join(bad), r"bad.dump:12: particle type 1.5 is not an integer")


def test_malformed_headers(good_dump):
    _err("hello\n" + good_dump, r"bad.dump:1: expected an 'ITEM:' line")
    _err(good_dump.replace("ITEM: TIMESTEP\n10", "ITEM: TIMESTEP\nten"),
         r"bad.dump:2: timestep 'ten' is not an integer")
    _err(good_dump.replace("NUMBER OF ATOMS\n20", "NUMBER OF ATOMS\n25"),
         r"bad.dump:30: truncated snapshot at step 10: NUMBER OF ATOMS is 25 but the ATOMS "
         r"block has 20 rows")
    _err(good_dump.replace("NUMBER OF ATOMS\n20", "NUMBER OF ATOMS\n15"),
         r"bad.dump:25: snapshot at step 10 has 20 rows, more than NUMBER OF ATOMS = 15")
    _err(good_dump.replace("0 10\n", "0 ten\n", 1), r"bad.dump:6: malformed box bounds")
    _err(good_dump.replace("ITEM: BOX BOUNDS ff ff ff", "ITEM: BOX BOUNDS ff ff"),
         r"bad.dump:5: expected three boundary flags")
    _err(good_dump.replace("ITEM: NUMBER OF ATOMS", "ITEM: NUMBER OF BEANS"),
         r"bad.dump:3: unknown item")
    _err(good_dump + "stray text\n", r"bad.dump:30: snapshot at step 10 has 21 rows")
    _err(good_dump + "\n\nstray\n", r"bad.dump:30: snapshot at step 10 has 23 rows")


def test_bad_files(tmp_path):
    p = tmp_path / "x.dump.gz"
    p.write_bytes(gzip.compress(b"ITEM: TIMESTEP\n1\n" * 100)[:30])
    with pytest.raises(InputFileError, match="corrupt or truncated gzip"):
        read_snapshots(p)
    q = tmp_path / "t.csv"
    q.write_text(table_text([(1, 1, 1, 0, 0, 0, 0.5)], "step,id,type,x,y,radius"))
    with pytest.raises(InputFileError, match=r"t.csv:1: missing position columns"):
        read_snapshots(q)
    q.write_text(table_text([(1, 1, 0, 0, 0, 0.5)], "id,type,x,y,z,radius"))
    with pytest.raises(InputFileError, match=r"t.csv:1: missing column 'step' \(or 't'\)"):
        read_snapshots(q)
    q.write_text(table_text([(1, 1, 1, 0, 0, 0, 0.5), (1, 2, 1, 0, "nan", 0, 0.5)]))
    with pytest.raises(InputFileError, match=r"t.csv:3: column 'y' is NaN"):
        read_snapshots(q)
    q.write_text(table_text([(1, 1, 1, 0, 0, 0, 0.5), (1, 2, 1, 0, 0, 0, 0.5, 7)]))
    with pytest.raises(InputFileError, match=r"t.csv:3: 8 values, but the header names 7"):
        read_snapshots(q)
    q.write_text("just some words\n")
    with pytest.raises(InputFileError, match=r"t.csv:1: not a LAMMPS/LIGGGHTS dump"):
        read_snapshots(q)
