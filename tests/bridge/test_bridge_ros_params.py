"""The native node's ROS parameters: every ``[ros]`` field is a parameter of the same name whose default is
the table's value, ``--ros-args -p name:=value`` wins, the value in force is checked by the same code as
the table (a bad one is the same one-line error), and ROS tools read it (``ros2 param get`` is a
``GetParameters`` call, made here by a second rclpy node)."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Iterator
from typing import Any

import pytest

pytest.importorskip("rclpy", reason="the ros extra: pip install 'mua-nbv[ros]'")

import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor

from bridge.ros.params import declare_config
from bridge.wire.ros_keys import RosConfig
from mua_config import ConfigFileError

pytestmark = pytest.mark.bridge


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    domain = 1 + uuid.uuid4().int % 200
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    return domain


@pytest.fixture
def make_node(ros_domain: int) -> Iterator[Any]:
    contexts: list[Any] = []

    def make(name: str, *ros_args: str) -> Any:
        ctx = rclpy.Context()
        rclpy.init(args=["test", *(["--ros-args", *ros_args] if ros_args else [])], context=ctx)
        contexts.append(ctx)
        return rclpy.create_node(name, context=ctx)

    yield make
    for ctx in contexts:
        ctx.shutdown()


def test_the_table_is_the_default_and_ros_args_win(make_node: Any) -> None:
    table = RosConfig(plan_timeout_s=7.0, robots=("r0",), sensor_depth=3)
    assert declare_config(make_node("plain"), table) == table
    node = make_node(
        "overridden", "-p", "plan_timeout_s:=5", "-p", "robots:=[r1, r2]", "-p", "depth_reliable:=true"
    )
    cfg = declare_config(node, table)
    # an integer for a float field is fine (dynamic typing), a list becomes the table's tuple
    assert (cfg.plan_timeout_s, cfg.robots, cfg.depth_reliable, cfg.sensor_depth) == (
        5.0,
        ("r1", "r2"),
        True,
        3,
    )


@pytest.mark.parametrize(
    ("arg", "words"),
    [
        ("sensor_depth:=0", "sensor_depth"),
        ("robots:=[not-a-token]", "not-a-token"),
        ("plan_seed:=hello", "plan_seed"),
    ],
)
def test_a_bad_parameter_is_the_tables_one_line_error(make_node: Any, arg: str, words: str) -> None:
    with pytest.raises((ConfigFileError, ValueError)) as info:
        declare_config(make_node(f"bad_{uuid.uuid4().hex[:6]}", "-p", arg), RosConfig())
    text = str(info.value)
    assert words in text and "\n" not in text, text


def test_ros_tools_read_the_value_in_force(make_node: Any) -> None:
    node = make_node("mua_nbv_params", "-p", "plan_timeout_s:=12.5")
    declare_config(node, RosConfig())
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        tool = make_node("param_tool")
        client = tool.create_client(GetParameters, "/mua_nbv_params/get_parameters")
        assert client.wait_for_service(timeout_sec=20.0), "the node's parameter service never appeared"
        future = client.call_async(GetParameters.Request(names=["plan_timeout_s", "targets"]))
        tool_executor = SingleThreadedExecutor(context=tool.context)
        rclpy.spin_until_future_complete(tool, future, executor=tool_executor, timeout_sec=20.0)
        values = future.result().values
        assert values[0].double_value == 12.5 and list(values[1].string_array_value) == ["target0"]
    finally:
        executor.shutdown(timeout_sec=2.0)
