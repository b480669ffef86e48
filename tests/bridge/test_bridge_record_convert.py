"""What ``mua-nbv record`` makes of each key (ROS 2 channels with schemas), read back by the mcap reader,
and the order in which ``replay FILE.mcap`` puts a recording back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bridge.errors import CodecError
from bridge.tools.record import STRING, convert, decode_string, encode_string
from bridge.tools.record_bag import McapRecorder
from bridge.tools.replay_mcap import read_messages, rebase, replay_order
from bridge.wire import codecs, ros
from bridge.wire import ros_sensors as rs
from bridge.wire.keys import Keys
from estimator.belief import Belief
from mapping.frame import DepthFrame

KEYS = Keys()
K = np.array([[277.19, 0.0, 160.0], [0.0, 277.19, 119.0], [0.0, 0.0, 1.0]])


def _belief(t: float) -> Belief:
    return Belief(t=t, mean=np.array([1.0, 2.0, 0.3, 0.1]), cov=np.eye(4) * 0.01, q_c=0.01)


def test_every_key_kind_becomes_its_ros2_type() -> None:
    pos = convert(
        KEYS,
        KEYS.position("a"),
        codecs.encode_position(codecs.PositionMsg(1.5, 2.0, 3.0)),
        "application/json",
    )
    assert [(t, m) for t, m, _ in pos] == [("/mua/v1/target/a/position", ros.POINT_STAMPED)]
    assert ros.decode_point_stamped(pos[0][2])[:3] == (1.5, 2.0, 3.0)
    b = _belief(1.0)
    payload = codecs.encode_belief(codecs.BeliefMsg(b, b.predict(2.0), 1, "isam2", "a"))
    ((topic, msgtype, cdr),) = convert(KEYS, KEYS.belief("a"), payload, "application/json")
    assert topic == "/mua/v1/target/a/belief" and msgtype == STRING and decode_string(cdr) == payload.decode()
    odom = codecs.encode_odometry_cdr(b)
    assert convert(KEYS, KEYS.odom("a"), odom, codecs.ODOM_ENCODING) == [
        ("/mua/v1/target/a/odom", ros.ODOMETRY, odom)
    ]
    frame = DepthFrame(
        t_s=2.0, depth_m=np.full((240, 320), 1.5, dtype=np.float32), K=K, T_world_cam=np.eye(4), seq=0
    )
    parts = convert(KEYS, KEYS.depth("r"), codecs.encode_depth(frame), codecs.DEPTH_ENCODING)
    assert [m for _, m, _ in parts] == [rs.IMAGE, rs.CAMERA_INFO, rs.POSE_STAMPED]
    assert rs.depth_frame_from_ros(*(c for _, _, c in parts)).t_s == 2.0
    view = rs.encode_pose_stamped(1.0, np.eye(4))
    assert convert(KEYS, "mua/v1/robot/r/view", view, "") == [("/mua/v1/robot/r/view", rs.POSE_STAMPED, view)]
    pose_json = b'{"t": 1, "x": 0, "y": 0, "yaw": 0}'
    assert convert(KEYS, "mua/v1/target/a/pose", pose_json, "application/json")[0][1] == STRING
    assert convert(KEYS, "mua/v1/target/a/pose", b"\x00\x01\x00\x00", "application/cdr;x")[0][1].endswith(
        "PoseWithCovarianceStamped"
    )
    assert convert(KEYS, KEYS.status("planner", "p0"), b"{}", "application/json") == []
    assert convert(KEYS, "other/v1/target/a/position", b"", "") == []
    with pytest.raises(CodecError):
        convert(KEYS, KEYS.position("a"), b"{not json", "application/json")


def test_recorder_writes_channels_with_schemas_and_replay_orders_plans(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "s.mcap"
    rec = McapRecorder(path)
    log = {"request": {"t_s": 0.0}, "best_index": 3, "base_pose": [0, 0, 0]}
    # as recorded live: the plan log (t_s = 0) arrives after the position of t = 1 it must precede
    rec.write("/mua/v1/target/a/position", ros.POINT_STAMPED, ros.encode_point_stamped(0.0, 0, 0), 10, 0)
    rec.write("/mua/v1/target/a/position", ros.POINT_STAMPED, ros.encode_point_stamped(1.0, 0, 0), 20, 1)
    rec.write("/mua/v1/robot/a/plan/log", STRING, encode_string(json.dumps(log)), 21, 21)
    rec.close()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    schemas = {
        summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id] for c in summary.channels
    }
    assert schemas["/mua/v1/target/a/position"].name == ros.POINT_STAMPED
    assert schemas["/mua/v1/target/a/position"].encoding == "ros2msg"
    assert b"float64 x" in schemas["/mua/v1/target/a/position"].data  # the full definition, Point included
    ordered = [topic for topic, *_ in replay_order(read_messages(path))]
    assert ordered == ["/mua/v1/target/a/position", "/mua/v1/robot/a/plan/log", "/mua/v1/target/a/position"]
    assert rebase("/other/v1/target/a/position", Keys("x/y")) == "x/y/v1/target/a/position"
    with pytest.raises(CodecError):
        rebase("/no/version/here", KEYS)
