"""The documentation stays true: configs/defaults.toml holds every key at its default and loads through
every command's loader; the README's Python API example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from bridge.net.session import ZenohSettings, settings_from_mapping
from bridge.nodes.estimator_settings import EstimatorNodeConfig
from bridge.nodes.planner_state import PlannerNodeConfig
from bridge.wire.ros_keys import RosConfig
from mapping import Camera
from mapping.geometry import invert_T, planar_T
from mua_config import from_mapping, load_toml, to_dict
from sim.settings import SystemConfig, system_config_from_mapping, system_config_to_dict

ROOT = Path(__file__).resolve().parents[1]


def _keys(data: dict, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for k, v in data.items():
        out |= _keys(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}"}
    return out


def test_defaults_file_is_complete_and_equals_the_code_defaults() -> None:
    data = load_toml(ROOT / "configs" / "defaults.toml")
    node, zenoh, ros = data.pop("planner_node"), data.pop("zenoh"), data.pop("ros")
    est_node = data.pop("estimator_node")
    assert from_mapping(EstimatorNodeConfig, est_node, "estimator_node") == EstimatorNodeConfig()
    assert {k for k, v in to_dict(EstimatorNodeConfig()).items() if v is not None} == set(est_node)
    assert from_mapping(RosConfig, ros, "ros") == RosConfig()
    assert system_config_from_mapping(data) == SystemConfig()
    assert from_mapping(PlannerNodeConfig, node, "planner_node") == PlannerNodeConfig()
    assert settings_from_mapping(zenoh) == ZenohSettings()
    # every key of the code is in the file (None-valued options are unset by default and left out)
    code = _keys(system_config_to_dict(SystemConfig()))
    nones = {k for k, v in _flat(system_config_to_dict(SystemConfig())).items() if v is None}
    assert code - nones == _keys(data)
    assert {k for k, v in to_dict(PlannerNodeConfig()).items() if v is not None} == set(node)
    assert set(to_dict(ZenohSettings())) == set(zenoh)


def _flat(data: dict, prefix: str = "") -> dict:
    out: dict = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_readme_python_api_example_runs() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S)
    assert code is not None, "README has no Python API example"
    cam = Camera()
    # A wall 1.2 m in front of a camera standing 1.7 m from the object origin, looking at it.
    T_world_base = planar_T(-1.7, 0.0, 0.0)
    T_obj_cam = invert_T(planar_T(0.0, 0.0, 0.0)) @ T_world_base @ cam.T_base_cam
    namespace = {"depth_m": np.full((cam.height, cam.width), 1.2), "K": cam.K, "T_obj_cam": T_obj_cam}
    exec(compile(code.group(1), "README.md", "exec"), namespace)  # the documented example, verbatim
    plan = namespace["plan"]
    assert len(plan.candidates) == 72
    assert plan.best.feasible and plan.best.T_world_cam.shape == (4, 4)
    assert np.isfinite(plan.expected_score)
    assert len(namespace["frontier"]) > 0


def test_the_wire_docs_hold_the_current_message_table() -> None:
    """docs/wire.md's message table is ``bridge.wire.messages.markdown_table()``, and every message's
    key has its row in the payload table below it."""
    from bridge.wire.messages import MESSAGES, markdown_table

    text = (ROOT / "docs" / "wire.md").read_text()
    block = text.split("<!-- messages:begin -->\n", 1)[1].split("<!-- messages:end -->", 1)[0]
    assert block == markdown_table(), "stale: paste bridge.wire.messages.markdown_table() into docs/wire.md"
    payloads = text.split("## Payloads", 1)[1].split("\n## ", 1)[0]
    for m in MESSAGES:
        leaf = m.key.replace("{id}", "").replace("{node}", "").rstrip("/").rsplit("/", 1)[-1]
        assert leaf in payloads, f"{m.name}: no payload row mentions {leaf!r}"
