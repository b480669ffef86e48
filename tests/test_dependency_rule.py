"""design.md §2: the cores never import zenoh, pybullet, bridge or sim; only bridge imports zenoh,
only sim imports pybullet. Each package is imported with all its modules in a fresh interpreter."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "estimator": {"zenoh", "pybullet", "bridge", "sim", "mapping", "planner"},
    "mapping": {"zenoh", "pybullet", "bridge", "sim", "estimator", "planner"},
    "planner": {"zenoh", "pybullet", "bridge", "sim"},
    "sim": {"zenoh", "bridge"},
}


def _modules_loaded_by(package: str) -> set[str]:
    names = [package] + [
        f"{package}.{m.name}"
        for m in pkgutil.walk_packages([str(ROOT / package)])
        if not m.name.startswith("_")
    ]
    code = (
        "import importlib, json, sys\n"
        f"for n in {names!r}:\n"
        "    importlib.import_module(n)\n"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_respect_the_dependency_rule(package: str) -> None:
    loaded = _modules_loaded_by(package)
    assert not loaded & FORBIDDEN[package], f"{package} pulls in {sorted(loaded & FORBIDDEN[package])}"


def test_planner_does_not_pull_in_gtsam() -> None:
    """planner may import estimator.belief; the GTSAM smoothers must stay out of a planner process."""
    code = (
        "import importlib, pkgutil, sys\n"
        "import planner\n"
        "for m in pkgutil.walk_packages(planner.__path__, 'planner.'):\n"
        "    importlib.import_module(m.name)\n"
        "print('gtsam' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
