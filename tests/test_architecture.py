"""The import rules of ARCHITECTURE.md hold (import-linter, contracts in .importlinter), and
its table of the paper's equations names functions that exist."""

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_import_rules():
    pytest.importorskip("importlinter")
    from importlinter.cli import lint_imports

    assert lint_imports(config_filename=str(ROOT / ".importlinter"), no_cache=True) == 0


def test_equation_table_points_at_real_functions():
    text = (ROOT / "ARCHITECTURE.md").read_text()
    table = text[text.index("## Where each equation lives"):]
    refs = re.findall(r"`(granmix(?:\.\w+)+)`", table)
    assert len(refs) > 25
    for ref in refs:
        parts = ref.split(".")
        for cut in range(len(parts), 0, -1):  # the longest importable module prefix
            try:
                obj = importlib.import_module(".".join(parts[:cut]))
            except ImportError:
                continue
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
            break
        else:  # pragma: no cover
            pytest.fail(f"{ref} not importable")


#: Modules that only the work itself may load, not the start of the command (issue 14, 18).
HEAVY = ("numba", "scipy", "xarray", "matplotlib", "dask", "pandas", "bokeh", "zarr")

_START = """
import contextlib, io, sys
from granmix.cli import main
for argv in ({argvs}):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        main(list(argv))
print(" ".join(sorted({{m for m in sys.modules if m.split(".")[0] in {heavy}}})))
"""


def test_the_command_starts_without_heavy_modules():
    """``granmix --help``, every sub-command's parser and a closed-form solve, without C2
    and with it (the default), import none of the heavy libraries: each is imported where
    it is used (C2 by pieces with numpy, LSODA only for a stiff case)."""
    import os
    import subprocess
    import sys

    argvs = (("--help",), ("solve", "--help"),
             ("solve", "--theta", "0,1,10", "--no-second-moment"), ("solve", "--theta", "0,1,10"))
    code = _START.format(argvs=", ".join(map(repr, argvs)), heavy=repr(set(HEAVY)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), *sys.path]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True, timeout=120)
    assert out.stdout.split() == [], f"imported at start: {out.stdout.strip()}"


#: Functions allowed above 15 while being split on a branch (none now): any other is a
#: failure, and a listed one makes the test an expected failure until it is split.
BEING_SPLIT: set[str] = set()


def test_no_function_is_too_complex():
    """ruff's C901 at max-complexity 15 (pyproject.toml) over src/: a longer function is
    split, and a hot numba kernel that must stay one function says why with a noqa."""
    import shutil
    import subprocess
    import sys

    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(ruff).exists():
        pytest.skip("ruff is not installed")
    out = subprocess.run([ruff, "check", "--select", "C901", "--output-format", "concise",
                          "src"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    found = {f"{m.group(1)}:{m.group(2)}" for m in re.finditer(
        r"src/granmix/(\S+?):\d+:\d+: C901 `(\w+)`", out.stdout)}
    assert out.returncode == 0 or found, out.stdout + out.stderr
    assert found <= BEING_SPLIT, f"too complex (> 15): {sorted(found - BEING_SPLIT)}"
    if found:
        pytest.xfail(f"still being split: {', '.join(sorted(found))}")
