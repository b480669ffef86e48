"""Every codec round-trips, floats bit-exactly (JSON repr floats, little-endian float64 / float32 binary)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from bridge_strategies import (
    IDS,
    belief_msgs,
    beliefs,
    depth_frames,
    plan_requests,
    plan_results,
    positions,
    same_bits,
)
from hypothesis import given, settings

from bridge.errors import CodecError, PlanRemoteError
from bridge.wire import codecs
from bridge.wire.codecs import PositionMsg
from bridge.wire.ros import UNMODELLED_VAR, decode_odometry, seconds_from_stamp
from estimator.belief import UNIFORM_ANGLE_VAR, Belief
from sim.ports import PlanRequest

SETTINGS = settings(max_examples=150, deadline=None)


def assert_beliefs_identical(a: Belief, b: Belief) -> None:
    assert same_bits(a.t, b.t) and same_bits(a.mean, b.mean) and same_bits(a.cov, b.cov)
    assert same_bits(a.q_c, b.q_c) and same_bits(a.prev_heading_rad, b.prev_heading_rad)
    assert same_bits(a.min_speed_mps, b.min_speed_mps) and a.backend == b.backend


@SETTINGS
@given(positions())
def test_position_json_round_trip_is_bit_exact(msg: PositionMsg) -> None:
    out = codecs.decode_position(codecs.encode_position(msg), codecs.POSITION_JSON_ENCODING)
    assert out == msg
    assert same_bits([out.t, out.x, out.y], [msg.t, msg.x, msg.y])
    assert (out.cov is None) == (msg.cov is None)
    if msg.cov is not None:
        assert same_bits(out.cov, msg.cov)
        assert same_bits(out.cov_matrix(), [[msg.cov[0], msg.cov[1]], [msg.cov[1], msg.cov[2]]])


def test_position_cov_is_optional_on_the_wire_and_dropped_by_cdr() -> None:
    bare = PositionMsg(t=1.0, x=2.0, y=3.0)
    assert b'"cov"' not in codecs.encode_position(bare) and bare.cov_matrix() is None
    msg = PositionMsg(t=1.0, x=2.0, y=3.0, cov=(0.1, -0.02, 0.01))
    assert b'"cov":[0.1,-0.02,0.01]' in codecs.encode_position(msg).replace(b" ", b"")
    out = codecs.decode_position(codecs.encode_position_cdr(msg), codecs.POSITION_CDR_ENCODING)
    assert out.cov is None  # geometry_msgs/PointStamped has no covariance


@SETTINGS
@given(positions(with_optional=False))
def test_position_cdr_round_trip_with_rosbags(msg: PositionMsg) -> None:
    payload = codecs.encode_position_cdr(msg)
    out = codecs.decode_position(payload, codecs.POSITION_CDR_ENCODING)
    assert same_bits([out.x, out.y], [msg.x, msg.y]) and out.frame == msg.frame
    # ROS time is sec + nanosec: t survives to the nanosecond (plus float64 rounding of large t).
    assert abs(out.t - msg.t) <= 0.5e-9 + 4 * math.ulp(max(1.0, abs(msg.t)))
    # A CDR time is exactly representable the second time round.
    assert codecs.encode_position_cdr(out) == payload


def test_bare_third_party_position_json_is_accepted() -> None:
    out = codecs.decode_position(b'{"t": 3, "x": 1.5, "y": -2}', "application/json")
    assert out == PositionMsg(t=3.0, x=1.5, y=-2.0, sigma=None, seq=None, frame="world")


def test_position_encoding_chooses_the_codec() -> None:
    msg = PositionMsg(t=1.0, x=2.0, y=3.0)
    with pytest.raises(CodecError) as e:
        codecs.decode_position(codecs.encode_position(msg), codecs.POSITION_CDR_ENCODING)
    assert e.value.reason == "bad_cdr"
    with pytest.raises(CodecError) as e:
        codecs.decode_position(codecs.encode_position(msg), "zenoh/bytes")
    assert e.value.reason == "bad_encoding"


@SETTINGS
@given(belief_msgs())
def test_belief_msg_round_trip_is_bit_exact(msg: codecs.BeliefMsg) -> None:
    out = codecs.decode_belief(codecs.encode_belief(msg))
    assert_beliefs_identical(out.current, msg.current)
    assert_beliefs_identical(out.predicted, msg.predicted)
    assert (out.seq, out.backend, out.target_id) == (msg.seq, msg.backend, msg.target_id)


@SETTINGS
@given(beliefs())
def test_single_belief_round_trip_is_bit_exact(b: Belief) -> None:
    assert_beliefs_identical(codecs.decode_belief_single(codecs.encode_belief_single(b)), b)


def test_last_bit_asymmetry_of_a_smoother_covariance_survives() -> None:
    cov = np.diag([1.0, 2.0, 3.0, 4.0]) + 0.1
    cov[0, 1] = np.nextafter(cov[0, 1], 1.0)
    b = Belief(t=0.0, mean=np.zeros(4), cov=cov)
    assert same_bits(codecs.decode_belief_single(codecs.encode_belief_single(b)).cov, cov)


@SETTINGS
@given(depth_frames())
def test_depth_round_trip_is_bit_exact(frame: codecs.DepthFrame) -> None:
    out = codecs.decode_depth(codecs.encode_depth(frame))
    assert out.depth_m.dtype == np.float32 and out.depth_m.shape == frame.depth_m.shape
    assert out.depth_m.tobytes() == frame.depth_m.tobytes()  # NaN and inf pixels included
    assert same_bits(out.K, frame.K) and same_bits(out.T_world_cam, frame.T_world_cam)
    assert same_bits(out.t_s, frame.t_s) and out.seq == frame.seq


def test_depth_frame_of_the_default_camera_fits_well_under_the_limit() -> None:
    from mapping.camera import Camera

    cam = Camera()
    frame = codecs.DepthFrame(
        t_s=1.0, depth_m=np.ones((cam.height, cam.width), np.float32), K=cam.K, T_world_cam=np.eye(4)
    )
    payload = codecs.encode_depth(frame)
    assert len(payload) == 232 + 4 * cam.height * cam.width < codecs.MAX_DEPTH_BYTES


@SETTINGS
@given(plan_requests(), IDS)
def test_plan_request_round_trip(req: PlanRequest, episode_id: str) -> None:
    out, ep = codecs.decode_plan_request(codecs.encode_plan_request(req, episode_id))
    assert out == req and ep == episode_id
    assert same_bits(
        [*out.robot_pose, *out.limits, out.t_s, out.dt_s], [*req.robot_pose, *req.limits, req.t_s, req.dt_s]
    )


def test_plan_error_payload_raises_remote_error_with_the_reason() -> None:
    with pytest.raises(PlanRemoteError) as e:
        codecs.decode_plan_reply(codecs.encode_plan_error("no belief of target 'x'"))
    assert e.value.reason == "no belief of target 'x'"
    assert codecs.decode_error(codecs.encode_error("unknown_target: y")) == "unknown_target: y"


# ------------------------------------------------------------------------------------------- odometry
@SETTINGS
@given(beliefs())
def test_odometry_mirror_decodes_with_rosbags_to_the_belief(b: Belief) -> None:
    odom = decode_odometry(codecs.encode_odometry_cdr(b, frame_id="world", child_frame_id="object"))
    assert odom.header.frame_id == "world" and odom.child_frame_id == "object"
    assert abs(seconds_from_stamp(odom.header.stamp.sec, odom.header.stamp.nanosec) - b.t) <= 1e-9 * max(
        1, abs(b.t)
    )
    p = odom.pose.pose.position
    assert same_bits([p.x, p.y, p.z], [b.mean[0], b.mean[1], 0.0])
    q = odom.pose.pose.orientation
    yaw = math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z)
    assert abs(math.remainder(yaw - b.heading_rad, 2 * math.pi)) < 1e-9 and q.x == q.y == 0.0
    pose_cov = odom.pose.covariance.reshape(6, 6)
    assert same_bits(pose_cov[:2, :2], b.cov[:2, :2])
    assert np.all(pose_cov[2:5, :] == 0) and np.all(pose_cov[:, 2:5] == 0)
    twist_cov = odom.twist.covariance.reshape(6, 6)
    assert twist_cov[5, 5] == UNMODELLED_VAR
    # The twist is in the child (object) frame: its speed is the belief's speed, its covariance a rotation.
    v = odom.twist.twist.linear
    assert math.isclose(math.hypot(v.x, v.y), float(np.hypot(*b.mean[2:])), rel_tol=1e-9, abs_tol=1e-9)
    assert math.isclose(np.trace(twist_cov[:2, :2]), np.trace(b.cov[2:, 2:]), rel_tol=1e-9, abs_tol=1e-6)


def test_odometry_heading_variance_in_closed_form() -> None:
    cov = np.diag([0.01, 0.02, 0.3, 0.4])
    b = Belief(t=5.0, mean=np.array([1.0, 2.0, 0.0, 2.0]), cov=cov)  # moving along +y at 2 m/s
    odom = decode_odometry(codecs.encode_odometry_cdr(b))
    pose_cov = odom.pose.covariance.reshape(6, 6)
    # heading = atan2(vy, vx); d/dvx = -vy/s^2 = -0.5, d/dvy = 0 -> var = 0.25 * var(vx)
    assert math.isclose(pose_cov[5, 5], 0.25 * 0.3, rel_tol=1e-12)
    q = odom.pose.pose.orientation
    assert math.isclose(q.z, math.sin(math.pi / 4)) and math.isclose(q.w, math.cos(math.pi / 4))
    v = odom.twist.twist.linear
    assert math.isclose(v.x, 2.0) and abs(v.y) < 1e-12  # forward in the object frame
    tw = odom.twist.covariance.reshape(6, 6)
    assert math.isclose(tw[0, 0], 0.4) and math.isclose(tw[1, 1], 0.3)  # axes swap under a 90 deg rotation
    slow = Belief(t=5.0, mean=np.zeros(4), cov=cov, prev_heading_rad=0.7)
    slow_cov = decode_odometry(codecs.encode_odometry_cdr(slow)).pose.covariance.reshape(6, 6)
    assert slow_cov[5, 5] == UNIFORM_ANGLE_VAR and slow_cov[0, 5] == 0.0


def same_score(a: float, b: float) -> bool:
    """Bit-exact, except that every NaN ("not scored") is the same NaN: its payload bits carry nothing."""
    return (math.isnan(a) and math.isnan(b)) or same_bits(a, b)


@SETTINGS
@given(plan_results())
def test_plan_reply_round_trip_is_bit_exact(result: Any) -> None:
    out = codecs.decode_plan_reply(codecs.encode_plan_reply(result))
    assert (out.best_index, out.degraded, out.degraded_reason, out.policy, out.n_samples) == (
        result.best_index,
        result.degraded,
        result.degraded_reason,
        result.policy,
        result.n_samples,
    )
    assert same_score(out.expected_score, result.expected_score) and out.timing_ms == result.timing_ms
    assert same_bits(out.samples, result.samples) and out.samples.shape == result.samples.shape
    assert len(out.candidates) == len(result.candidates)
    for a, b in zip((out.best, *out.candidates), (result.best, *result.candidates), strict=True):
        assert same_bits(a.base_pose, b.base_pose) and same_bits(a.T_world_cam, b.T_world_cam)
        assert a.feasible == b.feasible and same_score(a.score, b.score)


def test_plan_reply_of_a_real_planner_result_round_trips() -> None:
    from mapping import VoxelMap
    from planner import Planner, PlannerConfig

    belief = Belief(t=0.0, mean=np.array([0.0, 0.0, 0.5, 0.0]), cov=np.eye(4) * 1e-3, q_c=0.01)
    result = Planner(PlannerConfig(n_samples=4)).plan(
        VoxelMap(), belief, belief.predict(1.0), (-1.7, 0.0, 0.0), (2.0, 1.0), 1.0, rng_seed=0
    )
    out = codecs.decode_plan_reply(codecs.encode_plan_reply(result))
    assert out.best_index == result.best_index and same_bits(out.best.T_world_cam, result.best.T_world_cam)
    assert all(same_score(a.score, b.score) for a, b in zip(out.candidates, result.candidates, strict=True))
    assert result.samples.shape == (4, 3) and same_bits(out.samples, result.samples)


def test_plan_reply_samples_are_optional_and_bounded() -> None:
    import dataclasses
    import json

    from bridge.wire.plans import MAX_PLAN_SAMPLES
    from planner import Candidate, PlanResult

    best = Candidate((0.0, 0.0, 0.0), np.eye(4), True, 1.0)
    bare = PlanResult(best, 0, 1.0, (best,), {}, False, "", "tracking", 0)
    payload = codecs.encode_plan_reply(bare)
    assert b'"samples"' not in payload  # a policy that draws none sends what it always sent
    assert codecs.decode_plan_reply(payload).samples.shape == (0, 3)
    many = dataclasses.replace(bare, samples=np.arange(3.0 * (MAX_PLAN_SAMPLES + 5)).reshape(-1, 3))
    sent = codecs.decode_plan_reply(codecs.encode_plan_reply(many)).samples
    np.testing.assert_array_equal(sent, many.samples[:MAX_PLAN_SAMPLES])  # the first ones, bounded
    obj = json.loads(codecs.encode_plan_reply(many))
    obj["samples"].append([0.0, 0.0, 0.0])
    with pytest.raises(CodecError, match="more than"):
        codecs.decode_plan_reply(json.dumps(obj).encode())
    obj["samples"] = [[0.0, 0.0]]
    with pytest.raises(CodecError):
        codecs.decode_plan_reply(json.dumps(obj).encode())
