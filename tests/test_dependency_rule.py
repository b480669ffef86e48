"""The dependency rule, on full module names: each layer of the README's package table imports only
what its row allows (every import statement of every module, read with ``ast``: top level, inside
functions, under ``TYPE_CHECKING``); no import circle anywhere in the source tree; and, in a fresh
interpreter, what importing each layer actually loads (the cores never load zenoh, pybullet, bridge or
sim; the wire, the network layer, the services and the port clients carry no simulator)."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest
from import_rules import Import, cycles, import_graph, layer_of, layer_violations

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ("mua_config", "estimator", "mapping", "planner", "bridge", "sim", "mua_bench")
CORES = ("estimator", "mapping", "planner")
_BRIDGE_BASE = ("bridge.errors", "mua_config", *CORES)

#: What each layer may import besides itself (the README's package table). ``bridge`` alone is the
#: package's own ``__init__``/``__main__``, which only start the CLI.
LAYERS: dict[str, tuple[str, ...]] = {
    "mua_config": (),
    "estimator": (),
    "mapping": (),
    "planner": ("mapping", "estimator.belief"),
    "sim": ("mua_config", *CORES),
    "bridge": ("bridge.cli",),
    "bridge.errors": (),
    "bridge.wire": _BRIDGE_BASE,
    "bridge.net": ("bridge.errors", "bridge.wire", "mua_config"),
    "bridge.nodes": (*_BRIDGE_BASE, "bridge.wire", "bridge.net"),
    "bridge.clients": (*_BRIDGE_BASE, "bridge.wire", "bridge.net"),
    "bridge.viewer": (*_BRIDGE_BASE, "bridge.wire"),
    "bridge.tools": (*_BRIDGE_BASE, "bridge.wire", "bridge.net", "bridge.nodes", "bridge.clients",
                     "bridge.viewer", "bridge.ros", "sim"),
    "bridge.ros": (*_BRIDGE_BASE, "bridge.wire", "bridge.net", "bridge.clients"),
    "bridge.cli": (*_BRIDGE_BASE, "bridge.wire", "bridge.net", "bridge.nodes", "bridge.clients",
                   "bridge.viewer", "bridge.tools", "bridge.ros", "sim"),
    # the benchmarks time every layer; no layer imports them (the CLI loads a target by name)
    "mua_bench": ("mua_config", *CORES, "bridge", "sim"),
}  # fmt: skip
#: Third-party packages only some layers may import.
THIRD_PARTY = {
    "zenoh": ("bridge.net", "bridge.nodes", "bridge.clients", "bridge.tools", "bridge.ros", "bridge.cli",
              "mua_bench"),
    "pybullet": ("sim",),
    "rerun": ("bridge.viewer",),
    "rclpy": ("bridge.ros", "mua_bench"),
}
#: Import circles known and tolerated (none: the test fails on any circle).
KNOWN_CYCLES: set[frozenset[str]] = set()

FORBIDDEN = {
    "estimator": {"zenoh", "pybullet", "bridge", "sim", "mapping", "planner", "mua_bench"},
    "mapping": {"zenoh", "pybullet", "bridge", "sim", "estimator", "planner", "mua_bench"},
    "planner": {"zenoh", "pybullet", "bridge", "sim", "mua_bench"},
    "sim": {"zenoh", "bridge", "mua_bench"},
    "mua_config": {
        "zenoh", "pybullet", "bridge", "sim", "estimator", "mapping", "planner", "numpy", "mua_bench"
    },
}

#: Modules of bridge that must run without the simulator, and what else each must not load.
NO_SIMULATOR = {"sim", "pybullet"}
SERVICE_FORBIDDEN = {
    "bridge.wire": NO_SIMULATOR | {"zenoh"},
    "bridge.net": NO_SIMULATOR,
    "bridge.nodes.estimator": NO_SIMULATOR | {"planner", "gtsam"},  # the smoother backend loads lazily
    "bridge.nodes.planner": NO_SIMULATOR,
    "bridge.clients": NO_SIMULATOR,
}


@pytest.fixture(scope="module")
def graph() -> list[Import]:
    return import_graph(ROOT, SOURCE)


def test_every_layer_imports_only_what_its_row_allows(graph: list[Import]) -> None:
    bad = layer_violations(graph, LAYERS, SOURCE, THIRD_PARTY)
    assert bad == [], "\n".join(bad)


def test_no_import_circles(graph: list[Import]) -> None:
    found = cycles(graph)
    unknown = [" -> ".join(c) for c in found if frozenset(c) not in KNOWN_CYCLES]
    assert unknown == [], "import circles:\n" + "\n".join(unknown)
    gone = KNOWN_CYCLES - {frozenset(c) for c in found}
    assert not gone, f"no longer a circle, remove from KNOWN_CYCLES: {sorted(sorted(c) for c in gone)}"


def test_the_checker_reports_a_bad_import_and_a_circle(tmp_path: Path) -> None:
    """A constructed package with one import against the rule (inside a function) and one circle
    (closed under ``TYPE_CHECKING``): both are reported, with where they are."""
    low, high = tmp_path / "low", tmp_path / "high"
    for d in (low, high):
        d.mkdir()
        (d / "__init__.py").write_text("")
    (low / "core.py").write_text("import json\n\n\ndef f():\n    from high import shell\n    return shell\n")
    (high / "shell.py").write_text("from low import core\nfrom . import view\nimport zenoh\n")
    (high / "view.py").write_text(
        "from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    from high.shell import x\n"
    )
    imports = import_graph(tmp_path, ["low", "high"])
    bad = layer_violations(imports, {"low": (), "high": ("low",)}, ["low", "high"], {"zenoh": ("low",)})
    assert bad == [
        "high.shell imports zenoh (line 3): only low may import zenoh",
        "low.core imports high.shell (line 5) breaks the layer rule of low",
    ]
    assert cycles(imports) == [["high.shell", "high.view", "high.shell"]]
    assert layer_violations(imports, {"low": ("high",), "high": ("low",)}, ["low", "high"]) == []


def _package_modules(package: str) -> list[str]:
    path = ROOT.joinpath(*package.split("."))
    if not path.is_dir():
        return [package]
    return [package] + [
        f"{package}.{m.name}" for m in pkgutil.walk_packages([str(path)]) if not m.name.startswith("_")
    ]


def _modules_loaded_by(package: str) -> set[str]:
    return _loaded_after(_package_modules(package))


def _loaded_after(names: list[str], then: str = "", full: bool = False) -> set[str]:
    """Top-level names (``full``: module names) in ``sys.modules`` after importing ``names`` (and
    running ``then``)."""
    code = (
        "import importlib, json, sys\n"
        f"for n in {names!r}:\n"
        "    importlib.import_module(n)\n"
        f"{then}\n"
        f"print(json.dumps(sorted({{m if {full!r} else m.split('.')[0] for m in sys.modules}})))\n"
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


def _below(layer: str) -> set[str]:
    """``layer`` and every layer its rule reaches, transitively (what importing it may load)."""
    seen, todo = set(), [layer]
    while todo:
        here = todo.pop()
        if here not in seen:
            seen.add(here)
            todo += [layer_of(entry, LAYERS) or entry for entry in LAYERS[here]]
    return seen


@pytest.mark.parametrize(
    "layer", ["bridge.wire", "bridge.net", "bridge.nodes", "bridge.clients", "bridge.viewer"]
)
def test_importing_a_bridge_layer_loads_only_what_it_may_import(layer: str) -> None:
    """At run time too: e.g. no service module loads a port client or the viewer."""
    allowed = _below(layer) | {"bridge"}  # the package's own (empty) __init__ runs first
    loaded = _loaded_after(_package_modules(layer), full=True)
    first_party = {m for m in loaded if m.split(".")[0] in SOURCE}
    outside = sorted(m for m in first_party if layer_of(m, LAYERS) not in allowed)
    assert outside == [], f"importing {layer} loads {outside}"
