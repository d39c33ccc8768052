"""Test isolation for the plugin registries, and the suite's Hypothesis profiles.

A test that registers a plugin in-process (``METRICS.register("scaled_hamming", ...)``)
used to leave it behind for every later test in the same worker, so a test's
outcome depended on the order pytest-xdist handed tests out (twice: the ``--help``
text and a state-file allow-list).  Each test now sees the registries as they are
after ibrl's own registrations, and whatever it registers is dropped afterwards.
"""

from __future__ import annotations

import copy
import os

import pytest
from hypothesis import settings

import ibrl.agents  # noqa: F401  (the built-ins register on import: they belong to the snapshot)
import ibrl.envs  # noqa: F401
import ibrl.metrics  # noqa: F401
from ibrl.core.registry import REGISTRIES

# ``repeatable`` (the default, what CI runs): every property test draws the same examples on every run, so a suite
# that passed once passes again on a clean machine; a draw found failing once (2026-12-21: a shortcut test whose last
# assertion depended on the draw) failed CI on code that was not wrong.  ``explore`` (``HYPOTHESIS_PROFILE=explore``)
# draws fresh examples on each run: run it a few times to hunt for counterexamples before a change lands.
settings.register_profile("repeatable", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


def _snapshot(registry) -> dict:
    return {name: copy.copy(value) for name, value in vars(registry).items() if name.startswith("_")}


@pytest.fixture(autouse=True)
def _restore_registries():
    before = {group: _snapshot(registry) for group, registry in REGISTRIES.items()}
    yield
    for group, registry in REGISTRIES.items():
        for name, value in before[group].items():
            setattr(registry, name, value)
