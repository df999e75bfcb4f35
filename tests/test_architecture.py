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
