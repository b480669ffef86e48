"""ROS parameters of the native node: the ``[ros]`` table's fields, one source of truth (``RosConfig``).

Every field of ``RosConfig`` is declared as a ROS parameter of the same name whose default is the value
from ``--config`` (or the built-in default); ``--ros-args -p name:=value`` overrides it. What the node
uses is then read back and checked by the same ``from_mapping`` as the table, so a bad value is the
same one-line error whichever way it came. ``ros2 param get /mua_nbv_ros0 plan_timeout_s`` shows it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from bridge.wire.ros_keys import RosConfig


def _ros_value(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def declare_config(node: Any, table: RosConfig) -> RosConfig:
    """Declare every ``RosConfig`` field on ``node`` (defaults from ``table``); the config in force."""
    from rcl_interfaces.msg import ParameterDescriptor

    from mua_config import from_mapping

    # dynamic typing: `-p plan_timeout_s:=5` (an integer) must not be a type error for a float field
    loose = ParameterDescriptor(dynamic_typing=True)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(RosConfig):
        param = node.declare_parameter(f.name, _ros_value(getattr(table, f.name)), loose)
        values[f.name] = _plain(param.value)
    return from_mapping(RosConfig, values, "ros parameters")


def _plain(value: Any) -> Any:
    """A parameter value as TOML would give it (rclpy hands arrays back as array.array or lists)."""
    if isinstance(value, str | bool | int | float) or value is None:
        return value
    return list(value)
