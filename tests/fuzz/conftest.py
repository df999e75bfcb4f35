"""Hypothesis profiles of the property and fuzz suite.

``ci`` (default) runs the whole suite in about a minute. ``fuzz`` (``make fuzz``) runs
``GRANMIX_FUZZ_EXAMPLES`` examples per test (default 1000) with no time limit per example,
and writes the counts of the CLI contract to ``results/fuzz/counts.json``.
"""

import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=12, deadline=None, derandomize=True, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.register_profile(
    "fuzz", max_examples=int(os.environ.get("GRANMIX_FUZZ_EXAMPLES", "1000")), deadline=None,
    print_blob=True, database=None,
    suppress_health_check=list(HealthCheck))
settings.load_profile(os.environ.get("GRANMIX_FUZZ_PROFILE", "ci"))

#: Counts of the CLI contract per sub-command, filled by the fuzz tests.
COUNTS: dict[str, dict[str, int]] = {}


@pytest.fixture(scope="session")
def counts():
    yield COUNTS
    if os.environ.get("GRANMIX_FUZZ_PROFILE") == "fuzz" and COUNTS:
        out = Path(os.environ.get("GRANMIX_FUZZ_OUT", "results/fuzz"))
        out.mkdir(parents=True, exist_ok=True)
        (out / "counts.json").write_text(json.dumps(COUNTS, indent=2, sort_keys=True) + "\n")
