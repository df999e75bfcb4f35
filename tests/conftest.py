"""Shared test configuration.

Tests marked ``slow`` run only with --runslow or GRANMIX_SLOW=1. Tests marked ``system`` (the
explorer in a real browser) run only with GRANMIX_SYSTEM=1 or --runslow: ``make test-system``
runs them, and CI's ``.ci/run`` runs that after ``make test``.
"""

import os

import pytest


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False,
                     help="also run tests marked slow")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    gates = {"slow": ("GRANMIX_SLOW", "slow: run with --runslow or GRANMIX_SLOW=1"),
             "system": ("GRANMIX_SYSTEM", "system: run with make test-system or GRANMIX_SYSTEM=1")}
    for marker, (variable, reason) in gates.items():
        if os.environ.get(variable) == "1" or (marker == "system"
                                                and os.environ.get("GRANMIX_SLOW") == "1"):
            continue
        skip = pytest.mark.skip(reason=reason)
        for item in items:
            if marker in item.keywords:
                item.add_marker(skip)
