"""Stored outputs of granmix's commands, and their comparison: "nothing changes that a user sees".

``CASES`` lists commands whose output files are stored under ``tests/golden/data/``. Running

    python tests/golden/make_golden.py            # compare the current outputs with the stored
    python tests/golden/make_golden.py --update   # store the current outputs (say why in the commit)
    python tests/golden/make_golden.py solve_qmom # only some cases

runs every case in a temporary directory and compares only what is stored: the stored CSV
columns and JSON keys (new columns and keys added later are ignored), numbers to a relative
tolerance per case (1e-9; 1e-6 for qmom; kmc identical for a fixed seed), strings exactly.
Keys that vary between runs (timings, versions, paths) are left out. The one intended change
of typed metadata (``null`` and booleans where "None", "True" and "False" strings were
stored) compares as equal.

A change that alters numbers on purpose updates the stored outputs in the same commit and
says why in its message.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE / "data"
ROOT = HERE.parent.parent
DRUM = ROOT / "tests" / "data" / "particles" / "drum.dump.gz"

#: JSON keys never compared: they differ between runs or machines.
VOLATILE = ("timing", "timings", "seconds", "elapsed", "version", "versions", "python",
            "platform", "path", "out", "created", "date", "wall", "cpu", "nfev", "njev",
            "steps", "source")


@dataclass(frozen=True)
class Case:
    """One command: its arguments ({out} is the run directory) and the files it writes."""

    name: str
    argv: tuple[str, ...]
    files: tuple[str, ...]
    rtol: float = 1e-9
    slow: bool = False


_MODEL = ("--alpha", "10", "--beta", "0.05", "-N", "2")
CASES = (
    Case("solve_analytic", ("solve", "--nu", "0", "--lam", "0", *_MODEL, "--theta-max", "1e4",
                            "--points", "40", "--log", "--method", "analytic", "--format",
                            "json", "-o", "{out}/solve.json"), ("solve.json",)),
    Case("solve_moments", ("solve", "--nu", "1", "--lam", "0", *_MODEL, "--theta-max", "1e4",
                           "--points", "40", "--log", "--method", "moments", "--format", "json",
                           "-o", "{out}/solve.json"), ("solve.json",)),
    Case("solve_qmom", ("solve", "--nu", "0.5", "--lam", "0.6667", *_MODEL, "--theta-max",
                        "1e4", "--points", "40", "--log", "--method", "qmom", "--format",
                        "json", "-o", "{out}/solve.json"), ("solve.json",), rtol=1e-6),
    Case("solve_discrete", ("solve", "--nu", "1", "--lam", "0", *_MODEL, "--c00", "0.01",
                            "--theta", "0,0.1,1,10,100", "--method", "discrete", "--format",
                            "json", "-o", "{out}/solve.json"), ("solve.json",), rtol=1e-6),
    Case("solve_kmc", ("solve", "--nu", "0", "--lam", "0", *_MODEL, "--c00", "0.01",
                       "--theta", "0,1,10,100", "--method", "kmc", "--particles", "1e4",
                       "--runs", "4", "--seed", "1", "--workers", "1", "--format", "json",
                       "-o", "{out}/solve.json"), ("solve.json",), rtol=0.0),
    Case("particles", ("particles", str(DRUM), "--tracer-type", "2", "--dt", "2e-5",
                       "--relabels", "4", "--seed", "1", "--no-progress",
                       "-o", "{out}/series.csv"), ("series.csv",), slow=True),
    Case("fit", ("fit", str(HERE / "data" / "fit_input.csv"), "--quantity", "S,scale",
                 "--lump-size", "82", "--quiet", "--json", "{out}/fit.json"), ("fit.json",),
         rtol=1e-6, slow=True),
    Case("paper", ("paper", "--out", "{out}", "--figures", "fig2", "--no-svg", "--quiet"),
         ("summary.json", "table1.csv"), slow=True),
)


def run_case(case: Case, out: Path) -> dict[str, Path]:
    """Run one case's command in-process; returns its output files."""
    from granmix.cli import main

    argv = [a.replace("{out}", str(out)) for a in case.argv]
    with contextlib.redirect_stderr(io.StringIO()) as err:
        status = main(argv)
    if status != 0:
        raise RuntimeError(f"{case.name}: granmix {' '.join(argv)} exited {status}: "
                           f"{err.getvalue().strip()}")
    return {f: out / f for f in case.files}


# --- comparison --------------------------------------------------------------------------
_TYPED = {"None": None, "True": True, "False": False}


def _number(x) -> float | None:
    if isinstance(x, bool):
        return None
    if isinstance(x, (int, float)):
        return float(x)
    if isinstance(x, str):
        try:
            return float(x)
        except ValueError:
            return None
    return None


def _close(a: float, b: float, rtol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if a == b:
        return True
    return abs(a - b) <= rtol * max(abs(a), abs(b))


def _volatile(key: str) -> bool:
    k = key.lower()
    return any(v == k or k.endswith("_" + v) or k.startswith(v + "_") for v in VOLATILE)


def compare_values(stored, new, rtol: float, where: str, out: list[str]) -> None:
    """Append to ``out`` a line for every stored value that ``new`` does not reproduce."""
    if isinstance(stored, dict):
        if not isinstance(new, dict):
            out.append(f"{where}: was a mapping, now {type(new).__name__}")
            return
        for k, v in stored.items():
            if _volatile(str(k)):
                continue
            if k not in new:
                out.append(f"{where}.{k}: missing")
                continue
            compare_values(v, new[k], rtol, f"{where}.{k}", out)
        return
    if isinstance(stored, list):
        if not isinstance(new, list) or len(new) != len(stored):
            out.append(f"{where}: length {len(stored)} stored, "
                       f"{len(new) if isinstance(new, list) else type(new).__name__} now")
            return
        for i, (a, b) in enumerate(zip(stored, new, strict=True)):
            compare_values(a, b, rtol, f"{where}[{i}]", out)
        return
    if isinstance(stored, str) and stored in _TYPED and new == _TYPED[stored]:
        return  # the intended change: typed metadata
    a, b = _number(stored), _number(new)
    if a is not None and b is not None:
        if not _close(a, b, rtol):
            out.append(f"{where}: {stored!r} stored, {new!r} now "
                       f"(relative difference {abs(a - b) / max(abs(a), abs(b)):.3g})")
        return
    if stored != new:
        out.append(f"{where}: {stored!r} stored, {new!r} now")


def _read_csv(path: Path) -> dict[str, list[str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = rows[0].keys() if rows else []
    return {c: [r[c] for r in rows] for c in cols}


def compare_file(stored: Path, new: Path, rtol: float) -> list[str]:
    """Differences of one output file from its stored version (stored columns/keys only)."""
    if stored.suffix == ".json":
        a, b = json.loads(stored.read_text()), json.loads(new.read_text())
    else:
        a, b = _read_csv(stored), _read_csv(new)
    out: list[str] = []
    compare_values(a, b, rtol, stored.name, out)
    return out


def check(case: Case) -> list[str]:
    """Run ``case`` and compare it with its stored outputs; the list of differences."""
    with tempfile.TemporaryDirectory() as tmp:
        files = run_case(case, Path(tmp))
        diffs = []
        for name, path in files.items():
            stored = DATA / case.name / name
            if not stored.exists():
                diffs.append(f"{case.name}/{name}: nothing stored (run with --update)")
                continue
            diffs += [f"{case.name}/{d}" for d in compare_file(stored, path, case.rtol)]
        return diffs


def update(case: Case) -> None:
    """Store the current outputs of ``case``."""
    with tempfile.TemporaryDirectory() as tmp:
        files = run_case(case, Path(tmp))
        dest = DATA / case.name
        dest.mkdir(parents=True, exist_ok=True)
        for name, path in files.items():
            shutil.copyfile(path, dest / name)
            if name.endswith(".json"):  # an input's path relative to the repository
                text = (dest / name).read_text()
                (dest / name).write_text(text.replace(f"{ROOT}/", ""))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cases", nargs="*", help="case names (default: all)")
    p.add_argument("--update", action="store_true", help="store the current outputs")
    args = p.parse_args(argv)
    chosen = [c for c in CASES if not args.cases or c.name in args.cases]
    bad = 0
    for case in chosen:
        if args.update:
            update(case)
            print(f"stored {case.name}")
            continue
        diffs = check(case)
        print(f"{case.name}: {'ok' if not diffs else f'{len(diffs)} difference(s)'}")
        for d in diffs[:20]:
            print("   ", d)
        bad += bool(diffs)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    sys.exit(main())
