"""``ROS_DOMAIN_ID`` is read as every ROS 2 tool reads it, below an explicit ``[ros] domain_id`` and the
gateway's ``--domain-id``; a value that is no integer is one line naming the variable."""

from __future__ import annotations

import pytest

from bridge.cli import parse_args
from bridge.wire.ros_keys import ros_config
from mua_config import ConfigFileError

pytestmark = pytest.mark.math


def test_ros_domain_id_from_the_environment_unless_the_table_sets_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert ros_config({"ros": {"mode": "rmw_zenoh"}}).domain_id == 0
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert ros_config({"ros": {"mode": "rmw_zenoh"}}).domain_id == 42
    assert ros_config({}).domain_id == 42
    assert ros_config({"ros": {"mode": "rmw_zenoh", "domain_id": 7}}).domain_id == 7
    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    with pytest.raises(ConfigFileError, match="ROS_DOMAIN_ID must be an integer, got 'seven'"):
        ros_config({})


def test_the_gateway_flag_comes_first() -> None:
    _, args = parse_args(["ros", "--domain-id", "5"])
    assert args.domain_id == 5
    assert parse_args(["ros"])[1].domain_id is None  # then [ros] domain_id, then ROS_DOMAIN_ID
