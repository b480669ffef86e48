"""configs/defaults.toml lists every key of every config dataclass, at its default.

Every table a command reads (the simulator's ``SystemConfig`` tables, ``[estimator_node]``,
``[planner_node]``, ``[zenoh]``, ``[ros]``) is walked field by field, nested dataclasses included: a
key with a value is in the file with exactly that value; a key whose default is "unset" (None, which
TOML cannot write) or that follows another table (``planner.camera`` follows ``[camera]``) is in the
file as a commented ``# key = ...`` line of its table, so a reader still finds it. The file has no key
the code does not know.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

from bridge.cli.launcher import KNOWN_TABLES
from bridge.net.session import ZenohSettings
from bridge.nodes.estimator_settings import EstimatorNodeConfig
from bridge.nodes.planner_state import PlannerNodeConfig
from bridge.wire.ros_keys import RosConfig
from mua_config import load_toml, to_dict
from sim.settings import SystemConfig

PATH = Path(__file__).resolve().parents[1] / "configs" / "defaults.toml"
#: nested dataclasses that follow another table instead of being written twice
FOLLOWS = {("planner", "camera"): "camera"}


def code_tables() -> dict[str, Any]:
    system = SystemConfig()
    tables: dict[str, Any] = {f.name: getattr(system, f.name) for f in dataclasses.fields(system)}
    tables.update(
        estimator_node=EstimatorNodeConfig(),
        planner_node=PlannerNodeConfig(),
        zenoh=ZenohSettings(),
        ros=RosConfig(),
    )
    return tables


def commented_keys(text: str) -> dict[str, set[str]]:
    """``{table: {key}}`` of the ``# key = ...`` lines of each table."""
    out: dict[str, set[str]] = {}
    table = ""
    for line in text.splitlines():
        header = re.match(r"^\[([A-Za-z_.]+)\]", line)
        if header:
            table = header.group(1)
            continue
        m = re.match(r"^#\s*([A-Za-z_][A-Za-z0-9_]*)\s*=", line)
        if m and table:
            out.setdefault(table, set()).add(m.group(1))
    return out


def walk(obj: Any, path: tuple[str, ...]) -> list[tuple[tuple[str, ...], Any]]:
    """Every leaf ``(path, default)`` of a config dataclass; a nested one that follows a table is a leaf."""
    out: list[tuple[tuple[str, ...], Any]] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        here = (*path, f.name)
        if dataclasses.is_dataclass(value) and here not in FOLLOWS:
            out.extend(walk(value, here))
        else:
            out.append((here, value))
    return out


def test_every_key_of_every_config_dataclass_is_in_the_file_at_its_default() -> None:
    data = load_toml(PATH)
    comments = commented_keys(PATH.read_text(encoding="utf-8"))
    tables = code_tables()
    missing, wrong = [], []
    for name, obj in tables.items():
        for path, default in walk(obj, (name,)):
            node: Any = data
            for chunk in path[:-1]:
                node = node.get(chunk, {}) if isinstance(node, dict) else {}
            dotted = ".".join(path)
            if default is None or path in FOLLOWS:
                if path[-1] not in comments.get(".".join(path[:-1]), set()):
                    missing.append(f"{dotted} (as a commented line)")
                if path[-1] in node:
                    wrong.append(f"{dotted}: unset by default, but the file sets it")
            elif path[-1] not in node:
                missing.append(dotted)
            elif node[path[-1]] != to_dict(default):
                wrong.append(f"{dotted}: file {node[path[-1]]!r} != code {to_dict(default)!r}")
    assert not missing, f"configs/defaults.toml lacks {missing}"
    assert not wrong, wrong
    known = {".".join(p) for name, obj in tables.items() for p, _ in walk(obj, (name,))}

    def leaves(d: dict[str, Any], prefix: str = "") -> set[str]:
        out: set[str] = set()
        for k, v in d.items():
            out |= leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}"}
        return out

    assert leaves(data) <= known, f"keys the code does not know: {sorted(leaves(data) - known)}"


def test_the_file_has_every_table_a_command_reads() -> None:
    data = load_toml(PATH)
    assert set(data) <= set(KNOWN_TABLES)
    assert set(code_tables()) == set(KNOWN_TABLES) - {
        "experiment"
    }  # experiment's table is a grid, no defaults
    assert set(data) == set(code_tables())
