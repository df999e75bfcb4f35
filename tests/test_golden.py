"""Nothing changes that a user sees: the commands' outputs agree with the stored ones.

The cases, tolerances and the comparison are in ``tests/golden/make_golden.py``; a change
that alters numbers on purpose runs it with ``--update`` in the same commit and says why.
"""

import importlib.util
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "make_golden", Path(__file__).parent / "golden" / "make_golden.py")
golden = importlib.util.module_from_spec(_spec)
sys.modules["make_golden"] = golden  # dataclasses look their module up
_spec.loader.exec_module(golden)


@pytest.mark.parametrize("case", [pytest.param(c, id=c.name,
                                               marks=[pytest.mark.slow] if c.slow else [])
                                  for c in golden.CASES])
def test_outputs_unchanged(case):
    diffs = golden.check(case)
    assert not diffs, "\n".join(diffs[:20])


def test_comparison_can_fail(tmp_path):
    """A changed number, a lost key and a changed string are all reported."""
    out = []
    golden.compare_values({"a": [1.0, 2.0], "b": "x", "c": 3}, {"a": [1.0, 2.0 + 1e-6], "b": "y"},
                          1e-9, "f", out)
    assert len(out) == 3
    out = []
    golden.compare_values({"h": "None", "t": "True", "new": 1}, {"h": None, "t": True, "new": 1,
                                                                  "extra": 2}, 1e-9, "f", out)
    assert out == []
