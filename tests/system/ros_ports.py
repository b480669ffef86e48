"""The episode's two ports from the ROS 2 side: what a ROS 2 drone and robot do, through the native node.

``RosEstimatorPort`` publishes each fix as ``PointStamped`` and waits for the estimator's ``Odometry`` of
that stamp; ``RosPlannerPort`` publishes each depth frame as an ``Image`` + ``CameraInfo`` + camera
``PoseStamped`` triple and waits for the planner's outcome of it on ``.../fusion``, and asks for each view
with a ``GetPlan`` call, reading the status the node publishes before it answers. Nothing here touches
Zenoh: every message crosses the ROS 2 graph (rclpy over Fast DDS) and the node.

What ROS 2 messages cannot carry is said where it is dropped: a fix's own sigma (the estimator's
``meas_sigma`` applies; the test configures them equal) and the belief's position-velocity covariance
(``Odometry`` has none), so ``update`` returns the belief the ``Odometry`` describes.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Odometry
from nav_msgs.srv import GetPlan
from rclpy.serialization import deserialize_message
from ros_graph import RosSide, drain
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from bridge.wire.fusion import decode_fusion
from bridge.wire.ros import stamp_from_seconds
from bridge.wire.ros_sensors import R_from_quaternion, depth_frame_to_ros, quaternion_from_R
from estimator.belief import Belief
from mapping.geometry import planar_T, yaw_of
from planner import Candidate, PlanResult

_RESEND_AFTER_S = 8.0  # a fix or triple with no answer by then was lost (best-effort) and goes again


def _stamp(msg: Any) -> tuple[int, int]:
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


def _T_of(pose: Any) -> np.ndarray:
    p, o = pose.position, pose.orientation
    T = np.eye(4)
    T[:3, :3] = R_from_quaternion(o.x, o.y, o.z, o.w)
    T[:3, 3] = [p.x, p.y, p.z]
    return T


def belief_of_odometry(odom: Any, q_c: float, min_speed_mps: float) -> Belief:
    """The ``Belief`` an ``Odometry`` mirror describes (no position-velocity covariance: zero)."""
    o = odom.pose.pose.orientation
    yaw = 2.0 * math.atan2(o.z, o.w)
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])  # world <- object
    v_world = R @ np.array([odom.twist.twist.linear.x, odom.twist.twist.linear.y])
    pose_cov = np.asarray(odom.pose.covariance, dtype=float).reshape(6, 6)
    twist_cov = np.asarray(odom.twist.covariance, dtype=float).reshape(6, 6)
    cov = np.zeros((4, 4))
    cov[:2, :2] = pose_cov[:2, :2]
    cov[2:, 2:] = R @ twist_cov[:2, :2] @ R.T
    sec, nsec = _stamp(odom)
    return Belief(
        t=sec + nsec * 1e-9,
        mean=np.array([odom.pose.pose.position.x, odom.pose.pose.position.y, *v_world]),
        cov=0.5 * (cov + cov.T),
        q_c=q_c,
        prev_heading_rad=yaw,
        min_speed_mps=min_speed_mps,
    )


class RosEstimatorPort:
    """``EstimatorPort`` of a ROS 2 drone: ``PointStamped`` out, the estimator's ``Odometry`` back."""

    def __init__(self, side: RosSide, root: str, target_id: str, q_c: float, min_speed_mps: float) -> None:
        self.side, self.target_id = side, target_id
        self.q_c, self.min_speed_mps = q_c, min_speed_mps
        self.topic = f"{root}/target/{target_id}/position"
        self.pub = side.publisher(PointStamped, self.topic, sensor=False)
        self.odom = side.collect(Odometry, f"{root}/target/{target_id}/odom")
        self.odom_topic = f"{root}/target/{target_id}/odom"
        self.last: Belief | None = None
        self.resent = 0

    def start_episode(self, episode_id: str) -> None:
        assert episode_id == self.target_id, "the node carries one target id: the episode's"
        assert self.side.wait_matched(self.pub), f"nobody subscribes to {self.topic}"
        assert self.side.wait_publisher(self.odom_topic), f"nobody publishes {self.odom_topic}"

    def update(self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: Any = None) -> Belief:
        assert cov is None, "PointStamped carries no covariance"
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_from_seconds(t_s)
        msg.header.frame_id = "world"
        msg.point.x, msg.point.y = float(xy[0]), float(xy[1])
        want = stamp_from_seconds(t_s)
        for attempt in range(3):
            self.pub.publish(msg)
            self.resent += attempt > 0
            deadline = time.monotonic() + (30.0 if self.last is None else _RESEND_AFTER_S)  # a cold smoother
            while (left := deadline - time.monotonic()) > 0:
                for raw in drain(self.odom, 1, left):
                    odom = deserialize_message(raw, Odometry)
                    if _stamp(odom) == want:
                        self.last = belief_of_odometry(odom, self.q_c, self.min_speed_mps)
                        return self.last
        raise AssertionError(f"no Odometry of t={t_s!r} after 3 fixes")

    def belief_at(self, t_s: float) -> Belief:
        assert self.last is not None, "no belief yet"
        return self.last.predict(t_s) if t_s > self.last.t else self.last


class RosPlannerPort:
    """``PlannerPort`` of a ROS 2 robot: depth triples out, fusion outcomes back, plans by ``GetPlan``."""

    def __init__(self, side: RosSide, root: str, robot_id: str, call_timeout_s: float) -> None:
        self.side, self.robot_id, self.call_timeout_s = side, robot_id, call_timeout_s
        base = f"{root}/robot/{robot_id}"
        self.service = f"{base}/plan"
        self.pubs = {
            part: side.publisher(msgtype, f"{base}/depth/{part}", sensor=False)
            for part, msgtype in (("image", Image), ("camera_info", CameraInfo), ("camera_pose", PoseStamped))
        }
        self.fusion = side.collect(String, f"{base}/fusion")
        self.fusion_topic = f"{base}/fusion"
        self.status = side.collect(String, f"{base}/plan/status")
        self.resent = 0

    def start_episode(self, episode_id: str) -> None:
        assert episode_id == self.robot_id, "the node carries one robot id: the episode's"
        for part, pub in self.pubs.items():
            assert self.side.wait_matched(pub), f"nobody subscribes to the depth {part}"
        assert self.side.wait_publisher(self.fusion_topic), f"nobody publishes {self.fusion_topic}"

    def integrate(self, frame: Any) -> Any:
        parts = [
            deserialize_message(payload, msgtype)  # typed messages, as a ROS robot publishes them
            for payload, msgtype in zip(
                depth_frame_to_ros(frame), (Image, CameraInfo, PoseStamped), strict=True
            )
        ]
        for attempt in range(3):
            for part, msg in zip(self.pubs, parts, strict=True):
                self.pubs[part].publish(msg)
            self.resent += attempt > 0
            deadline = time.monotonic() + _RESEND_AFTER_S
            while (left := deadline - time.monotonic()) > 0:
                for raw in drain(self.fusion, 1, left):
                    out = decode_fusion(deserialize_message(raw, String).data.encode())
                    if out.seq == frame.seq and out.t == frame.t_s:
                        return None if out.dropped is not None else out.outcome()
        raise AssertionError(f"no fusion outcome of frame seq {frame.seq} after 3 triples")

    def plan(self, request: Any) -> PlanResult:
        req = GetPlan.Request()
        req.start.header.stamp.sec, req.start.header.stamp.nanosec = stamp_from_seconds(request.t_s)
        req.start.header.frame_id = req.goal.header.frame_id = "world"
        x, y, yaw = request.robot_pose
        qx, qy, qz, qw = quaternion_from_R(planar_T(x, y, yaw)[:3, :3])
        req.start.pose.position.x, req.start.pose.position.y = float(x), float(y)
        o = req.start.pose.orientation
        o.x, o.y, o.z, o.w = float(qx), float(qy), float(qz), float(qw)
        req.goal.header.stamp.sec, req.goal.header.stamp.nanosec = stamp_from_seconds(request.t_exec_s)
        resp = self.side.call(GetPlan, self.service, req, timeout_s=self.call_timeout_s)
        assert resp is not None, f"GetPlan {self.service} (iteration {request.iteration}) unanswered"
        status = [json.loads(deserialize_message(raw, String).data) for raw in drain(self.status, 1, 5.0)]
        assert status and status[-1]["iteration"] == request.iteration, status
        st = status[-1]
        assert st["ok"] and len(resp.plan.poses) == 2, st
        T_base = _T_of(resp.plan.poses[0].pose)
        base = (float(T_base[0, 3]), float(T_base[1, 3]), yaw_of(T_base))
        score = float("nan") if st["expected_score"] is None else float(st["expected_score"])
        best = Candidate(
            base_pose=base, T_world_cam=_T_of(resp.plan.poses[1].pose), feasible=True, score=score
        )
        return PlanResult(
            best=best,
            best_index=int(st["chosen_index"]),
            expected_score=score,
            candidates=(),  # on the markers topic, not needed by the episode
            timing_ms={},
            degraded=bool(st["degraded"]),
            degraded_reason=str(st["reason"]),
            policy="",
            n_samples=0,
        )
