"""ROS 2 robot I/O codecs: depth Image (32FC1 / 16UC1), CameraInfo, PoseStamped, PointCloud2, the depth
frame built from the three, and a position with no encoding (what zenoh-bridge-ros2dds puts).

Round trips are exact where the format allows it (float32 depth, float64 intrinsics, float32 points)
and within the format's resolution otherwise (1 mm for 16UC1, rounding for a quaternion); malformed and
fuzzed payloads raise only ``CodecError``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from bridge_nodes import RunningNode
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.errors import CodecError
from bridge.wire import codecs, ros
from bridge.wire import ros_sensors as rs
from mapping.frame import DepthFrame

K = np.array([[277.19, 0.0, 160.0], [0.0, 277.19, 119.0], [0.0, 0.0, 1.0]])


def rigid(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    T = np.eye(4)
    T[:3, :3] = rs.R_from_quaternion(*(q / np.linalg.norm(q)))
    T[:3, 3] = rng.uniform(-5, 5, 3)
    return T


@given(st.integers(1, 40), st.integers(1, 40), st.integers(0, 2**32 - 1), st.floats(-1e6, 1e6))
@settings(max_examples=40, deadline=None)
def test_depth_image_32fc1_round_trip_is_exact(h: int, w: int, seed: int, t_s: float) -> None:
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.0, 5.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.1] = np.nan  # REP-118: no return
    t, back, frame_id = rs.decode_depth_image(rs.encode_depth_image(t_s, depth, "32FC1", "cam"))
    assert np.array_equal(back, depth, equal_nan=True) and back.dtype == np.float32
    assert frame_id == "cam" and abs(t - t_s) <= 1e-9 * max(1.0, abs(t_s))


def test_depth_image_16uc1_is_millimetres() -> None:
    depth = np.array([[0.5004, 1.2346, 0.0], [np.nan, 70.0, 2.0]], dtype=np.float32)
    _, back, _ = rs.decode_depth_image(rs.encode_depth_image(1.0, depth, "16UC1"))
    # 0, NaN and > 65.535 m are no return (0); the rest rounds to the millimetre
    assert np.allclose(back, [[0.5, 1.235, 0.0], [0.0, 0.0, 2.0]], atol=1e-6)


def test_big_endian_and_padded_rows_decode() -> None:
    ts = ros.typestore()
    depth = (np.arange(6) + 0.5).astype(">f4").reshape(2, 3)
    rows = np.zeros((2, 16), dtype=np.uint8)  # 12 bytes of data + 4 of padding per row
    rows[:, :12] = np.frombuffer(depth.tobytes(), dtype=np.uint8).reshape(2, 12)
    msg = ts.types[rs.IMAGE](
        header=ros._header(2.0, "c"),
        height=2,
        width=3,
        encoding="32FC1",
        is_bigendian=1,
        step=16,
        data=rows.reshape(-1),
    )
    _, back, _ = rs.decode_depth_image(bytes(ts.serialize_cdr(msg, rs.IMAGE)))
    assert np.array_equal(back, depth.astype(np.float32))


def test_camera_info_and_pose_round_trip() -> None:
    t, K2, size, fid = rs.decode_camera_info(rs.encode_camera_info(3.5, K, 320, 240, "cam"))
    assert t == 3.5 and np.array_equal(K2, K) and size == (240, 320) and fid == "cam"
    for seed in range(50):
        T = rigid(seed)
        t, T2, fid = rs.decode_pose_stamped(rs.encode_pose_stamped(1.25, T, "world"))
        assert t == 1.25 and fid == "world" and np.max(np.abs(T2 - T)) < 1e-12


def test_quaternion_of_half_turns() -> None:
    for R in (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):
        q = rs.quaternion_from_R(R)
        assert np.allclose(rs.R_from_quaternion(*q), R, atol=1e-15) and math.isclose(np.linalg.norm(q), 1.0)


def test_point_cloud_round_trip() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (500, 3))
    labels = rng.integers(0, 4, 500)
    t, p2, l2, fid = rs.decode_point_cloud(rs.encode_point_cloud(7.0, pts, labels, "object"))
    assert t == 7.0 and fid == "object" and np.array_equal(p2, pts.astype(np.float32))
    assert np.array_equal(l2, labels.astype(np.uint8))
    _, empty, _, _ = rs.decode_point_cloud(rs.encode_point_cloud(0.0, np.zeros((0, 3)), np.zeros(0)))
    assert empty.shape == (0, 3)


def test_depth_frame_from_the_ros_triple() -> None:
    depth = np.random.default_rng(1).uniform(0.3, 2.0, (240, 320)).astype(np.float32)
    frame = DepthFrame(t_s=4.0, depth_m=depth, K=K, T_world_cam=rigid(9), seq=4)
    back = rs.depth_frame_from_ros(*rs.depth_frame_to_ros(frame), seq=4)
    assert back.t_s == 4.0 and np.array_equal(back.depth_m, depth) and np.array_equal(back.K, K)
    assert np.max(np.abs(back.T_world_cam - frame.T_world_cam)) < 1e-12
    image, info, pose = rs.depth_frame_to_ros(frame)
    late = rs.encode_pose_stamped(4.5, frame.T_world_cam)
    small = rs.encode_camera_info(4.0, K, 160, 120)
    for bad in ((image, info, late), (image, small, pose)):
        with pytest.raises(CodecError):
            rs.depth_frame_from_ros(*bad)


def test_malformed_messages_are_codec_errors() -> None:
    ts = ros.typestore()
    good = rs.encode_depth_image(0.0, np.ones((2, 2), dtype=np.float32))
    msg = ts.deserialize_cdr(good, rs.IMAGE)
    variants = {
        "encoding": dict(encoding="rgb8"),
        "size": dict(height=3),
        "step": dict(step=4),
        "zero": dict(height=0, width=0, step=0, data=np.zeros(0, dtype=np.uint8)),
    }
    for fields in variants.values():
        m = ts.types[rs.IMAGE](**{**{k: getattr(msg, k) for k in msg.__dataclass_fields__}, **fields})
        with pytest.raises(CodecError):
            rs.decode_depth_image(bytes(ts.serialize_cdr(m, rs.IMAGE)))
    neg = rs.encode_depth_image(0.0, -np.ones((2, 2), dtype=np.float32))
    with pytest.raises(CodecError):
        rs.decode_depth_image(neg)
    with pytest.raises(CodecError):
        rs.encode_camera_info(0.0, np.eye(3) * [1, 1, 2], 2, 2)
    bad_q = ts.deserialize_cdr(rs.encode_pose_stamped(0.0, np.eye(4)), rs.POSE_STAMPED)
    bad_q.pose.orientation.w = 2.0
    with pytest.raises(CodecError):
        rs.decode_pose_stamped(bytes(ts.serialize_cdr(bad_q, rs.POSE_STAMPED)))
    with pytest.raises(CodecError):
        rs.encode_point_cloud(0.0, np.zeros((2, 3)), np.zeros(3))


@given(st.binary(max_size=300), st.sampled_from(["image", "info", "pose", "cloud"]))
@settings(max_examples=300, deadline=None)
def test_fuzzed_payloads_raise_only_codec_errors(data: bytes, kind: str) -> None:
    decoder = {
        "image": rs.decode_depth_image,
        "info": rs.decode_camera_info,
        "pose": rs.decode_pose_stamped,
        "cloud": rs.decode_point_cloud,
    }[kind]
    try:
        decoder(data)
    except CodecError:
        pass


@given(st.integers(0, 2**32 - 1), st.integers(0, 200))
@settings(max_examples=100, deadline=None)
def test_flipped_bytes_of_valid_messages_raise_only_codec_errors(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    payload = bytearray(rs.encode_point_cloud(1.0, rng.uniform(-1, 1, (4, 3)), np.arange(4)))
    for i in rng.integers(0, len(payload), 1 + n % 8):
        payload[i] ^= int(rng.integers(1, 256))
    try:
        rs.decode_point_cloud(bytes(payload))
    except CodecError:
        pass


def test_a_position_without_encoding_is_cdr_by_its_header() -> None:
    cdr = ros.encode_point_stamped(2.5, 1.0, -3.0)
    for enc in ("zenoh/bytes", "", "application/octet-stream"):
        m = codecs.decode_position(cdr, enc)
        assert (m.t, m.x, m.y, m.frame) == (2.5, 1.0, -3.0, "world")
    for bad in (b'{"t": 1, "x": 0, "y": 0}', b"\x01\x00\x00\x00" + cdr[4:], b"", cdr[:10]):
        with pytest.raises(CodecError):
            codecs.decode_position(bad, "zenoh/bytes")


def test_estimator_accepts_a_bridge_put_without_encoding(endpoint: str, estimator: RunningNode) -> None:
    """What zenoh-bridge-ros2dds does with a ROS 2 drone's PointStamped: a raw put, no encoding."""
    import zenoh

    from bridge.net.session import ZenohSettings, open_session
    from bridge.wire.keys import Keys

    keys = Keys()
    with open_session(ZenohSettings(connect=(endpoint,))) as session:
        beliefs: list[bytes] = []
        sub = session.declare_subscriber(
            keys.belief("drone_1"), lambda s: beliefs.append(s.payload.to_bytes())
        )
        deadline = time.monotonic() + 10.0
        t = 0.0
        while not beliefs and time.monotonic() < deadline:  # until the routes are up
            session.put(keys.position("drone_1"), ros.encode_point_stamped(t, 0.5 * t, 0.0))
            t += 1.0
            time.sleep(0.1)
        sub.undeclare()
        assert isinstance(zenoh.Encoding.ZENOH_BYTES, zenoh.Encoding)
    assert beliefs, "no belief for a position put without an encoding"
    msg = codecs.decode_belief(beliefs[0])
    assert msg.target_id == "drone_1"
    assert estimator.node.counters["accepted"] >= 1 and estimator.node.counters["rejected"] == 0
