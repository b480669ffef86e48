"""rmw_zenoh's liveliness tokens against the examples of its design document, and the GetPlan service
as CDR (its type hash and both halves checked against the ROS 2 wheels when the ros extra is there)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from bridge.errors import CodecError
from bridge.tools.ros_rmw_zenoh import RmwZenohFace
from bridge.wire.keys import Keys
from bridge.wire.ros_keys import RosConfig
from bridge.wire.ros_plan import (
    GET_PLAN_HASH,
    decode_get_plan_request,
    decode_get_plan_response,
    encode_get_plan_request,
    encode_get_plan_response,
)
from bridge.wire.ros_tokens import entity_token, mangle, node_token, qos_chunk, service_dds_type
from mapping.geometry import planar_T

pytestmark = pytest.mark.bridge
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
STRING_DDS = "std_msgs::msg::dds_::String_"


def test_the_design_documents_examples() -> None:
    z_listener, z_talker = "aac3178e146ba6f1fc6e6a4085e77f21", "8b20917502ee955ac4476e0266340d5c"
    z_server, z_client = "f9980ee0495eaafb3e38f0d19e2eae12", "e1dc8d1b45ae8717fce78689cc655685"
    assert node_token(2, z_listener, 0, "listener") == f"@ros2_lv/2/{z_listener}/0/0/NN/%/%/listener"
    assert entity_token(
        2, z_listener, 0, 10, "MS", "listener", "/chatter", STRING_DDS, STRING_HASH, qos_chunk()
    ) == (f"@ros2_lv/2/{z_listener}/0/10/MS/%/%/listener/%chatter/{STRING_DDS}/{STRING_HASH}/::,10:,:,:,,")
    assert entity_token(
        2, z_talker, 0, 10, "MP", "talker", "/chatter", STRING_DDS, STRING_HASH, qos_chunk(depth=7)
    ).endswith("/MP/%/%/talker/%chatter/" + f"{STRING_DDS}/{STRING_HASH}/::,7:,:,:,,")
    add = service_dds_type("example_interfaces/srv/AddTwoInts")
    assert add == "example_interfaces::srv::dds_::AddTwoInts_"
    for kind, node, zid in (("SS", "add_two_ints_server", z_server), ("SC", "add_two_ints_client", z_client)):
        assert entity_token(2, zid, 0, 10, kind, node, "/add_two_ints", add, ADD_HASH, qos_chunk()) == (
            f"@ros2_lv/2/{zid}/0/10/{kind}/%/%/{node}/%add_two_ints/{add}/{ADD_HASH}/::,10:,:,:,,"
        )
    # other documented forms: a namespace, best effort with depth 5, transient local
    assert mangle("/robot1") == "%robot1" and mangle("") == mangle("/") == "%"
    assert qos_chunk(reliable=False, depth=5) == "2::,5:,:,:,,"
    assert qos_chunk(transient_local=True, depth=1) == ":1:,1:,:,:,,"
    with pytest.raises(CodecError):
        entity_token(0, "z", 0, 1, "XX", "n", "/t", STRING_DDS, STRING_HASH, qos_chunk())


def test_the_gateway_declares_every_entity_and_the_service() -> None:
    face = RmwZenohFace(None, Keys("mua"), RosConfig(mode="rmw_zenoh", domain_id=3, robots=("r1",)), "ros0")
    keys = face.token_keys("abcd")
    assert keys[0] == "@ros2_lv/3/abcd/0/0/NN/%/%/mua_nbv_ros0"
    assert all(k.startswith("@ros2_lv/3/abcd/0/") and "//" not in k for k in keys)
    ss = [k for k in keys if "/SS/" in k]
    assert ss == [
        f"@ros2_lv/3/abcd/0/{len(keys) - 1}/SS/%/%/mua_nbv_ros0/%mua%v1%robot%r1%plan/"
        f"nav_msgs::srv::dds_::GetPlan_/{GET_PLAN_HASH}/::,10:,:,:,,"
    ]
    assert any(
        "/MS/%/%/mua_nbv_ros0/%mua%v1%target%target0%position/geometry_msgs::msg::dds_::PointStamped_/RIHS01_"
        in k
        and k.endswith("/2::,5:,:,:,,")
        for k in keys
    )
    assert face.service_key("r1") == f"3/mua/v1/robot/r1/plan/nav_msgs::srv::dds_::GetPlan_/{GET_PLAN_HASH}"
    humble = RmwZenohFace(None, Keys("mua"), RosConfig(mode="rmw_zenoh", distro="humble"), "ros0")
    assert humble.service_key("robot0").endswith("::GetPlan_/TypeHashNotSupported")


def test_get_plan_cdr_round_trip_and_garbage() -> None:
    T = planar_T(1.0, -2.0, 0.5)
    req = decode_get_plan_request(encode_get_plan_request(T, 3.0, 4.0))
    assert (req.start.header.stamp.sec, req.goal.header.stamp.sec) == (3, 4)
    assert req.start.pose.position.x == 1.0
    empty = decode_get_plan_response(encode_get_plan_response(None, 4.0))
    assert list(empty.plan.poses) == []
    with pytest.raises(CodecError):
        decode_get_plan_request(b"\x00\x01\x00\x00\x01")


def test_get_plan_against_the_wheels() -> None:
    pytest.importorskip("rclpy", reason="the ros extra: pip install 'mua-nbv[ros]'")
    from nav_msgs.srv import GetPlan
    from rclpy.serialization import deserialize_message, serialize_message

    shipped = json.loads((Path(sys.prefix) / "share/nav_msgs/srv/GetPlan.json").read_text())
    assert shipped["type_hashes"][0] == {"type_name": "nav_msgs/srv/GetPlan", "hash_string": GET_PLAN_HASH}
    ours = deserialize_message(encode_get_plan_request(planar_T(1.0, -2.0, 0.5), 3.0, 4.0), GetPlan.Request)
    assert ours.start.pose.position.x == 1.0 and ours.goal.header.stamp.sec == 4
    theirs = GetPlan.Request()
    theirs.start.header.stamp.sec, theirs.start.pose.position.y = 7, 2.5
    decoded = decode_get_plan_request(serialize_message(theirs))
    assert (decoded.start.header.stamp.sec, decoded.start.pose.position.y) == (7, 2.5)

    class Best:
        base_pose = (1.0, 2.0, 0.3)
        T_world_cam = planar_T(1.0, 2.0, 0.3, 0.4)

    class Result:
        best = Best()

    resp = deserialize_message(encode_get_plan_response(Result(), 5.0), GetPlan.Response)
    assert len(resp.plan.poses) == 2 and resp.plan.poses[1].pose.position.z == 0.4
    assert np.isclose(resp.plan.poses[0].pose.orientation.z, np.sin(0.15))
