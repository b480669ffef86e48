"""Map-pose measurements through the estimator node and the Zenoh estimator port, real sessions on
loopback: beliefs equal a direct smoother's ``update_pose`` to the last bit (JSON and CDR, in order and
late), bad poses are counted and change nothing, and ``ZenohEstimatorPort.update_pose`` is bit-identical
to the in-process port."""

from __future__ import annotations

from typing import Any

import numpy as np
import zenoh
from bridge_helpers import BeliefStream, position_publisher, put_position
from bridge_nodes import RunningNode
from bridge_strategies import same_bits

from bridge.net.presence import wait_matched
from bridge.wire.codecs import PositionMsg
from bridge.wire.keys import Keys
from bridge.wire.pose import (
    POSE_CDR_ENCODING,
    POSE_JSON_ENCODING,
    PoseMsg,
    cov_entries,
    decode_pose,
    encode_pose,
    encode_pose_cdr,
)
from estimator import SmootherConfig, make_smoother
from estimator.belief import Belief

KEYS = Keys()
COV = np.array([[4e-4, 1e-4, 2e-5], [1e-4, 9e-4, -3e-5], [2e-5, -3e-5, 2e-3]])


def assert_identical(a: Belief, b: Belief) -> None:
    assert same_bits(a.t, b.t) and same_bits(a.mean, b.mean) and same_bits(a.cov, b.cov)
    assert a.pose_tracking == b.pose_tracking and same_bits(a.prev_heading_rad, b.prev_heading_rad)
    if a.pose_tracking:
        assert same_bits(a.full_mean, b.full_mean) and same_bits(a.full_cov, b.full_cov)


def pose_publisher(session: Any, target_id: str, timeout_s: float = 5.0) -> Any:
    pub = session.declare_publisher(KEYS.pose(target_id), congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_matched(pub, timeout_s), "the estimator's pose subscriber never matched"
    return pub


def test_poses_on_the_wire_equal_a_direct_smoother_to_the_last_bit(
    estimator: RunningNode, client: Any
) -> None:
    beliefs = BeliefStream(client, KEYS)
    fixes, poses = position_publisher(client, KEYS, "p1"), pose_publisher(client, "p1")
    direct = make_smoother(SmootherConfig())
    for k in range(8):
        t = float(k)
        fix = PositionMsg(t=t, x=0.5 * t, y=0.1 * t, seq=2 * k)
        put_position(fixes, fix)
        assert_identical(beliefs.next().current, direct.update(t, np.array([fix.x, fix.y])))
        if k < 2:
            continue
        # every other pose arrives late (after the next fix's time, half a step back) and every third as CDR
        t_pose = t - 0.5 if k % 2 else t
        msg = PoseMsg(t=t_pose, x=0.5 * t_pose + 0.03, y=0.1 * t_pose, yaw=0.2 + 2 * np.pi * (k % 3),
                      cov=cov_entries(COV), source="robot0", seq=2 * k + 1)
        cdr = k % 3 == 0
        if cdr:
            poses.put(encode_pose_cdr(msg), encoding=POSE_CDR_ENCODING)
            # what the estimator decodes: the time quantized to 1 ns, the yaw through a quaternion
            wire = decode_pose(encode_pose_cdr(msg), POSE_CDR_ENCODING)
        else:
            poses.put(encode_pose(msg), encoding=POSE_JSON_ENCODING)
            wire = msg
        got = beliefs.next()
        cur = direct.update_pose(wire.t, wire.pose(), wire.cov_matrix())
        assert_identical(got.current, cur)
        assert_identical(got.predicted, direct.predict(cur.t + 1.0))
        assert got.current.pose_tracking and got.measurement == ("pose", wire.t, None if cdr else 2 * k + 1)
    counters = estimator.node.counters.as_dict()
    assert counters["accepted_poses"] == counters["received_poses"] == 6


def test_bad_and_premature_poses_are_counted_and_change_nothing(estimator: RunningNode, client: Any) -> None:
    beliefs = BeliefStream(client, KEYS)
    good = encode_pose(PoseMsg(t=1.0, x=0.0, y=0.0, yaw=0.0, cov=cov_entries(COV)))
    pose_publisher(client, "nofix").put(good, encoding=POSE_JSON_ENCODING)  # a target without a fix
    fixes, poses = position_publisher(client, KEYS, "p2"), pose_publisher(client, "p2")
    put_position(fixes, PositionMsg(t=1.0, x=0.0, y=0.0))
    direct = make_smoother(SmootherConfig())
    assert_identical(beliefs.next().current, direct.update(1.0, np.zeros(2)))
    tiny = cov_entries(np.diag([1e-12, 1e-4, 1e-4]))  # a position sigma of 1e-6 m: below the floor
    for payload, encoding in (
        (b'{"t": 1, "x": 0, "y": 0, "yaw": 0, "cov": [1, 0, 0, 1, 0, -1]}', POSE_JSON_ENCODING),
        (b"\x00\x01garbage", POSE_CDR_ENCODING),
        (encode_pose(PoseMsg(t=1.0, x=0.0, y=0.0, yaw=0.0, cov=tiny)), POSE_JSON_ENCODING),
        (encode_pose(PoseMsg(t=0.5, x=0.0, y=0.0, yaw=0.0, cov=cov_entries(COV))), POSE_JSON_ENCODING),
    ):
        poses.put(payload, encoding=encoding)
    beliefs.assert_empty()
    assert estimator.node.counters.rejected_by_reason() == {
        "not_initialized": 1, "bad_value": 1, "bad_cdr": 1, "invalid_measurement": 1, "too_old": 1,
    }
    poses.put(good, encoding=POSE_JSON_ENCODING)
    assert_identical(beliefs.next().current, direct.update_pose(1.0, np.zeros(3), COV))


def test_zenoh_estimator_port_update_pose_is_bit_identical_to_the_local_port(
    estimator: RunningNode, client: Any
) -> None:
    from bridge.clients import ZenohEstimatorPort
    from sim.local import LocalEstimator

    remote = ZenohEstimatorPort(client, KEYS, "port", timeout_s=5.0, source="robot7")
    local = LocalEstimator(SmootherConfig())
    local.start_episode("port")
    rng = np.random.default_rng(3)
    try:
        for k in range(10):
            t = float(k)
            xy = np.array([0.5 * t, 0.05 * t * t]) + rng.normal(0.0, 0.1, 2)
            assert_identical(remote.update(t, xy), local.update(t, xy))
            if k >= 1:
                t_pose = t - 0.25 if k % 2 else t  # late poses too
                pose = np.array([0.5 * t_pose, 0.05 * t_pose**2, 0.1 * t_pose - 3.0])
                pose += rng.normal(0.0, 0.01, 3)
                cov = COV.copy()
                cov[0, 1] += 1e-15  # rounding-level asymmetry: both ports symmetrize it the same way
                assert_identical(remote.update_pose(t_pose, pose, cov), local.update_pose(t_pose, pose, cov))
        for t in (9.0, 9.5, 12.0):
            assert_identical(remote.belief_at(t), local.belief_at(t))
        assert remote.fallbacks == 0
    finally:
        remote.close()


def test_a_late_fix_is_inserted_and_one_older_than_the_window_is_too_old(
    estimator: RunningNode, client: Any
) -> None:
    beliefs = BeliefStream(client, KEYS)
    pub = position_publisher(client, KEYS, "late")
    direct = make_smoother(SmootherConfig())
    window = SmootherConfig().window
    for t in range(window + 2):
        fix = PositionMsg(t=float(t), x=0.5 * t, y=0.0, seq=t)
        put_position(pub, fix)
        assert_identical(beliefs.next().current, direct.update(fix.t, np.array([fix.x, fix.y])))
    late = PositionMsg(t=5.5, x=2.8, y=0.05, seq=window + 2)
    put_position(pub, late)
    got = beliefs.next()
    assert got.current.t == float(window + 1) and got.measurement == ("position", 5.5, window + 2)
    assert_identical(got.current, direct.update(5.5, np.array([2.8, 0.05])))
    put_position(pub, PositionMsg(t=0.5, x=0.25, y=0.0, seq=window + 3))  # the window starts at t = 2
    beliefs.assert_empty()
    assert estimator.node.counters.rejected_by_reason() == {"too_old": 1}
