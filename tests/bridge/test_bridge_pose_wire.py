"""The pose key (map-pose measurements) and the pose-tracking belief fields on the wire: bit-exact JSON
round trips, the ROS 2 ``PoseWithCovarianceStamped`` CDR mapping, and malformed payloads fuzzed like the
other keys (``CodecError`` with a reason, nothing else)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from bridge_strategies import same_bits
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_bridge_codecs_malformed import _check, mutated_json

from bridge.errors import CodecError
from bridge.wire import codecs
from bridge.wire.pose import (
    POSE_CDR_ENCODING,
    POSE_JSON_ENCODING,
    PoseMsg,
    cov_entries,
    decode_pose,
    encode_pose,
    encode_pose_cdr,
)
from estimator import make_smoother
from estimator.belief import Belief

SETTINGS = settings(max_examples=200, deadline=None)
FUZZ = settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def pose_covs(draw: st.DrawFn) -> tuple[float, float, float, float, float, float]:
    a = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9))).reshape(3, 3)
    scale = draw(st.floats(1e-4, 1.0))
    return cov_entries(scale * (a @ a.T + 0.1 * np.eye(3)))


@st.composite
def pose_msgs(draw: st.DrawFn) -> PoseMsg:
    f = st.floats(-1e3, 1e3, allow_nan=False)
    return PoseMsg(
        t=draw(st.floats(0.0, 1e9)), x=draw(f), y=draw(f), yaw=draw(st.floats(-20.0, 20.0)),
        cov=draw(pose_covs()),
        source=draw(st.text(max_size=20)), seq=draw(st.none() | st.integers(0, 2**63 - 1)),
    )


def tracked_belief(seed: int) -> Belief:
    rng = np.random.default_rng(seed)
    sm = make_smoother("isam2", q_c=0.01, meas_sigma=0.1)
    for k in range(4):
        sm.update(float(k), np.array([0.5 * k, 0.1 * k]) + rng.normal(0, 0.1, 2))
    return sm.update_pose(3.0, [1.5, 0.3, float(rng.uniform(-3, 3))], np.diag([1e-3, 2e-3, 1e-2]))


@SETTINGS
@given(pose_msgs())
def test_pose_json_round_trip_is_bit_exact(msg: PoseMsg) -> None:
    out = decode_pose(encode_pose(msg), POSE_JSON_ENCODING)
    assert out == msg and same_bits(out.pose(), msg.pose()) and same_bits(out.cov_matrix(), msg.cov_matrix())


@SETTINGS
@given(pose_msgs())
def test_pose_cdr_round_trip_with_rosbags(msg: PoseMsg) -> None:
    out = decode_pose(encode_pose_cdr(msg), POSE_CDR_ENCODING)
    assert abs(out.t - msg.t) <= 1e-9 * max(1.0, msg.t) and (out.x, out.y) == (msg.x, msg.y)
    assert abs(math.remainder(out.yaw - msg.yaw, 2 * math.pi)) < 1e-12  # through a quaternion
    assert same_bits(out.cov_matrix(), msg.cov_matrix())  # the x, y, yaw block is copied
    assert out.source == "" and out.seq is None and out.frame == "world"


def test_pose_cdr_is_a_ros_pose_with_covariance_stamped() -> None:
    from bridge.wire.ros import _deserialize as deserialize

    msg = PoseMsg(t=5.25, x=1.0, y=2.0, yaw=0.5, cov=cov_entries(np.diag([1e-4, 2e-4, 3e-3])))
    ros = deserialize(encode_pose_cdr(msg), "geometry_msgs/msg/PoseWithCovarianceStamped")
    assert (ros.header.stamp.sec, ros.header.stamp.nanosec, ros.header.frame_id) == (5, 250_000_000, "world")
    q = ros.pose.pose.orientation
    assert (q.x, q.y) == (0.0, 0.0) and math.isclose(2 * math.atan2(q.z, q.w), 0.5)
    c = np.asarray(ros.pose.covariance).reshape(6, 6)
    assert (c[0, 0], c[1, 1], c[5, 5]) == (1e-4, 2e-4, 3e-3) and c[2, 2] == c[3, 3] == c[4, 4] == 1e3


def test_a_tilted_or_degenerate_cdr_pose_is_refused() -> None:
    from bridge.wire import ros

    ts = ros.typestore()
    T = ts.types
    for quat, words in (((0.1, 0.0, 0.0, 0.995), "planar"), ((0.0, 0.0, 0.0, 0.0), "norm")):
        bad = T["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=ros._header(1.0, "world"),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
                ),
                covariance=np.eye(6).reshape(36),
            ),
        )
        payload = bytes(ts.serialize_cdr(bad, "geometry_msgs/msg/PoseWithCovarianceStamped"))
        with pytest.raises(CodecError) as exc:
            decode_pose(payload, POSE_CDR_ENCODING)
        assert exc.value.reason == "bad_value" and words in str(exc.value)


@pytest.mark.parametrize(
    ("obj", "reason"),
    [
        ({"t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "cov": [1, 0, 0, 1, 0, -1]}, "bad_value"),  # not PD
        ({"t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "cov": [1, 2, 0, 1, 0, 1]}, "bad_value"),  # indefinite
        ({"t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "cov": [1, 0, 0, 1, 0]}, "bad_shape"),
        ({"t": 1.0, "x": 0.0, "y": 0.0, "cov": [1, 0, 0, 1, 0, 1]}, "missing_field"),
        ({"t": 1.0, "x": 0.0, "y": 0.0, "yaw": 1e7, "cov": [1, 0, 0, 1, 0, 1]}, "out_of_range"),
        ({"t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "cov": [1, 0, 0, 1, 0, 1], "sigma": 1}, "unknown_field"),
        ({"t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "cov": [1, 0, 0, 1, 0, 1], "seq": -1}, "out_of_range"),
        ({"t": 1.0, "x": 0.0, "y": 0.0, "yaw": 0.0, "cov": [1, 0, 0, 1, 0, 1], "v": 2}, "bad_version"),
    ],
)
def test_pose_rejections_name_their_reason(obj: dict[str, object], reason: str) -> None:
    with pytest.raises(CodecError) as exc:
        decode_pose(json.dumps(obj).encode(), POSE_JSON_ENCODING)
    assert exc.value.reason == reason
    with pytest.raises(CodecError) as exc:
        decode_pose(b"{}", "zenoh/bytes")
    assert exc.value.reason == "bad_encoding"


def test_bare_third_party_pose_json_is_accepted() -> None:
    out = decode_pose(b'{"t": 2, "x": 1, "y": 2, "yaw": 3, "cov": [1, 0, 0, 1, 0, 1]}', POSE_JSON_ENCODING)
    assert out == PoseMsg(t=2.0, x=1.0, y=2.0, yaw=3.0, cov=(1.0, 0.0, 0.0, 1.0, 0.0, 1.0))


def test_pose_tracking_beliefs_round_trip_bit_exactly_with_the_measurement_they_follow() -> None:
    cur = tracked_belief(1)
    msg = codecs.BeliefMsg(cur, cur.predict(cur.t + 1.0), 7, "isam2", "whale", ("pose", 2.5, 11))
    out = codecs.decode_belief(codecs.encode_belief(msg))
    for a, b in ((out.current, msg.current), (out.predicted, msg.predicted)):
        assert same_bits(a.full_mean, b.full_mean) and same_bits(a.full_cov, b.full_cov)
        assert (a.q_yaw, a.q_anchor, a.q_anchor_yaw) == (b.q_yaw, b.q_anchor, b.q_anchor_yaw)
        assert same_bits(a.map_pose(), b.map_pose())
    assert out.measurement == ("pose", 2.5, 11)
    single = codecs.decode_belief_single(codecs.encode_belief_single(cur))
    assert same_bits(single.full_cov, cur.full_cov) and single.pose_tracking
    # a 4-state belief has none of the fields: the bytes of today's wire
    plain = make_smoother("isam2", q_c=0.01, meas_sigma=0.1).update(0.0, [0.0, 0.0])
    assert b"full_mean" not in codecs.encode_belief_single(plain)


VALID_POSES = [
    encode_pose(PoseMsg(t=float(i), x=0.1 * i, y=-0.2 * i, yaw=0.3 * i - 1.0,
                        cov=cov_entries(np.diag([1e-4, 2e-4, 1e-3]) + 1e-5 * (i % 3)), source=f"r{i}",
                        seq=None if i % 2 else i))
    for i in range(8)
]
VALID_POSE_CDR = [encode_pose_cdr(decode_pose(p, POSE_JSON_ENCODING)) for p in VALID_POSES]
VALID_TRACKED = [
    codecs.encode_belief(codecs.BeliefMsg(b, b.predict(b.t + 1.0), i, "isam2", f"ep{i}", ("pose", b.t, i)))
    for i, b in enumerate(tracked_belief(s) for s in range(4))
]


@FUZZ
@given(mutated_json(VALID_POSES))
def test_pose_json_key(case: tuple[bytes, bool]) -> None:
    _check(lambda p: decode_pose(p, POSE_JSON_ENCODING), *case)


@FUZZ
@given(mutated_json(VALID_TRACKED))
def test_belief_key_with_pose_tracking_fields(case: tuple[bytes, bool]) -> None:
    _check(codecs.decode_belief, *case)


@FUZZ
@given(
    st.sampled_from(VALID_POSE_CDR), st.binary(max_size=80), st.integers(0, 400),
    st.sampled_from(["cut", "flip", "raw"]),
)
def test_pose_cdr_key(base: bytes, noise: bytes, at: int, kind: str) -> None:
    if kind == "raw":
        payload, must_fail = noise, False
    elif kind == "cut":
        payload, must_fail = base[: min(at, len(base) - 4)], True
    else:
        b = bytearray(base)
        for i, x in enumerate(noise[:4]):
            b[(at + i) % len(b)] ^= x | 1
        payload, must_fail = bytes(b), False
    _check(lambda p: decode_pose(p, POSE_CDR_ENCODING), payload, must_fail)
