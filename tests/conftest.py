"""Test tiers as markers, applied by directory so ``-m`` selects a tier without editing every test.

- ``system``: real service processes (everything under ``tests/system``, plus any test elsewhere that
  runs the ``mua-nbv`` command in a child process: those carry ``@pytest.mark.system`` themselves, or
  are listed in ``SUBPROCESS_MODULES`` below);
- ``bridge``: real Zenoh sessions on loopback inside this process (``tests/bridge``);
- ``math``: everything else (closed-form answers, random properties, in-process episodes).

A test has exactly one tier: an explicit ``system`` mark wins over the directory's tier. ``make test``
runs every tier; ``make test PYTEST_ARGS="-m 'not system'"`` is the fast loop.
"""

from __future__ import annotations

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
TIERS = ("math", "bridge", "system")

#: Modules outside tests/system whose every test runs the command line in a child process.
SUBPROCESS_MODULES = frozenset({"sim/test_experiment_cli.py", "sim/test_experiment_cli_errors.py"})


def tier_of(item: pytest.Item) -> str:
    """The tier of one collected test (see the module docstring)."""
    rel = Path(str(item.fspath)).resolve().relative_to(TESTS)
    if rel.parts[0] == "system" or rel.as_posix() in SUBPROCESS_MODULES:
        return "system"
    if item.get_closest_marker("system") is not None:
        return "system"
    if rel.parts[0] == "bridge":
        return "bridge"
    return "math"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        tier = tier_of(item)
        if item.get_closest_marker(tier) is None:
            item.add_marker(getattr(pytest.mark, tier))
