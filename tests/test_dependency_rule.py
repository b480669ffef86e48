"""The dependency rule: the cores never import zenoh, pybullet, bridge or sim; only bridge imports
zenoh, only sim imports pybullet; the wire, the services and the port clients carry no simulator (a
service deployed on a robot needs only the cores). Each import runs in a fresh interpreter."""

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
    "mua_config": {"zenoh", "pybullet", "bridge", "sim", "estimator", "mapping", "planner", "numpy"},
}

#: Modules of bridge that must run without the simulator, and what else each must not load.
NO_SIMULATOR = {"sim", "pybullet"}
SERVICE_FORBIDDEN = {
    "bridge.wire": NO_SIMULATOR,
    "bridge.nodes.estimator": NO_SIMULATOR | {"planner", "gtsam"},  # the smoother backend loads lazily
    "bridge.nodes.planner": NO_SIMULATOR,
    "bridge.clients": NO_SIMULATOR,
}


def _package_modules(package: str) -> list[str]:
    path = ROOT.joinpath(*package.split("."))
    if not path.is_dir():
        return [package]
    return [package] + [
        f"{package}.{m.name}" for m in pkgutil.walk_packages([str(path)]) if not m.name.startswith("_")
    ]


def _modules_loaded_by(package: str) -> set[str]:
    return _loaded_after(_package_modules(package))


def _loaded_after(names: list[str], then: str = "") -> set[str]:
    """Top-level names in ``sys.modules`` after importing ``names`` (and running ``then``)."""
    code = (
        "import importlib, json, sys\n"
        f"for n in {names!r}:\n"
        "    importlib.import_module(n)\n"
        f"{then}\n"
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


@pytest.mark.parametrize("module", sorted(SERVICE_FORBIDDEN))
def test_wire_services_and_clients_carry_no_simulator(module: str) -> None:
    loaded = _loaded_after(_package_modules(module))
    assert not loaded & SERVICE_FORBIDDEN[module], (
        f"{module} pulls in {sorted(loaded & SERVICE_FORBIDDEN[module])}"
    )


@pytest.mark.parametrize(
    ("command", "forbidden"), [("estimator", NO_SIMULATOR | {"planner"}), ("planner", NO_SIMULATOR)]
)
def test_service_commands_load_no_simulator(command: str, forbidden: set[str]) -> None:
    """What ``mua-nbv <service>`` imports before its node runs: the parser, the command, its config."""
    then = (
        "from bridge.cli import parse_args\n"
        f"_, args = parse_args([{command!r}])\n"
        f"import bridge.cli.{command} as c, bridge.cli.launcher, bridge.nodes.{command}, bridge.net.session"
    )
    loaded = _loaded_after(["bridge.cli"], then)
    assert not loaded & forbidden, f"mua-nbv {command} pulls in {sorted(loaded & forbidden)}"
