"""The plan as a ROS 2 service: ``nav_msgs/srv/GetPlan`` <-> our plan request and reply.

Request: ``start`` is the robot's base pose now (``header.stamp`` = the planning time ``t_s``, position
x/y, a rotation about z = yaw); ``goal.header.stamp``, when set, is the execution time ``t_s + dt_s``
(otherwise ``plan_dt_s`` of the ``[ros]`` table); the goal's pose and ``tolerance`` are not used (the
planner chooses the goal). Limits and the policy come from the node's parameters; the seed is
``planner.request.plan_seed(plan_seed, n)`` for the robot's ``n``-th call (1, 2, ...), the seeds the
simulator gives the plans of an episode of seed ``plan_seed``, so a ROS-driven episode plans as ours.

Response: ``plan`` (``nav_msgs/Path``, frame ``world``, stamped at the execution time) has two poses:
``poses[0]`` the chosen base goal (z = 0, yaw), ``poses[1]`` the chosen camera view (optical frame, the
same pose as ``robot/<id>/view``). GetPlan has no field for "degraded" or "why": every answer (also a
failure) is published on ``robot/<id>/plan/status`` as ``std_msgs/String`` JSON ``{"iteration",
"t_exec_s", "ok", "degraded", "reason", "expected_score", "chosen_index"}`` (``chosen_index``: the
chosen candidate's index in the ``candidates`` marker, null without a plan; ``iteration`` -1: the call
timed out before the node took it up), reliable and transient-local, before the response is returned,
so a caller reads it right after its call. A failed or timed-out plan answers with an empty path (no
poses) and ``ok: false`` with the reason; the service never leaves a call hanging.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.wire.ros import seconds_from_stamp, stamp_from_seconds
from bridge.wire.ros_keys import RosConfig
from bridge.wire.ros_sensors import R_from_quaternion, quaternion_from_R
from mapping.geometry import yaw_of

MAX_ABS_M = 1e6


def stamp_s(msg_header: Any) -> float:
    """Seconds of a ROS header's stamp."""
    return seconds_from_stamp(int(msg_header.stamp.sec), int(msg_header.stamp.nanosec))


def plan_request_from_ros(req: Any, iteration: int, cfg: RosConfig, policy: str | None = None) -> Any:
    """Our ``PlanRequest`` of a ``GetPlan.Request``; ``CodecError`` for a pose that is not a planar one."""
    from planner import PlanRequest
    from planner.request import plan_seed

    p, o = req.start.pose.position, req.start.pose.orientation
    values = (p.x, p.y, o.x, o.y, o.z, o.w)
    if not all(math.isfinite(v) for v in values) or max(abs(p.x), abs(p.y)) > MAX_ABS_M:
        raise CodecError("non_finite", "GetPlan start pose is not finite or out of range")
    q = np.array([o.x, o.y, o.z, o.w], dtype=float)
    n = float(np.linalg.norm(q))
    if not 0.5 < n < 2.0:
        raise CodecError("bad_value", f"GetPlan start orientation has norm {n!r:.20}, not about 1")
    R = R_from_quaternion(*(q / n))
    yaw = yaw_of(R)
    t_s = stamp_s(req.start.header)
    t_goal = stamp_s(req.goal.header)
    dt_s = t_goal - t_s if t_goal > t_s else cfg.plan_dt_s
    return PlanRequest(
        t_s=t_s,
        dt_s=dt_s,
        robot_pose=(float(p.x), float(p.y), yaw),
        limits=(float(cfg.plan_limits[0]), float(cfg.plan_limits[1])),
        rng_seed=plan_seed(int(cfg.plan_seed), int(iteration)),
        iteration=int(iteration),
        policy=policy,
    )


def pose_stamped(T: np.ndarray, t_s: float, frame_id: str = "world") -> Any:
    """rclpy ``geometry_msgs/PoseStamped`` of a (4, 4) transform (the same numbers as our CDR encoder)."""
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_from_seconds(t_s)
    msg.header.frame_id = frame_id
    x, y, z, w = quaternion_from_R(np.asarray(T)[:3, :3])
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in np.asarray(T)[:3, 3])
    msg.pose.orientation.x, msg.pose.orientation.y = float(x), float(y)
    msg.pose.orientation.z, msg.pose.orientation.w = float(z), float(w)
    return msg


def path_of_result(result: Any, t_exec_s: float) -> Any:
    """``nav_msgs/Path`` [base goal, camera view] of a ``PlanResult``."""
    from nav_msgs.msg import Path

    from mapping.geometry import planar_T

    path = Path()
    path.header.stamp.sec, path.header.stamp.nanosec = stamp_from_seconds(max(t_exec_s, 0.0))
    path.header.frame_id = "world"
    x, y, yaw = (float(v) for v in result.best.base_pose)
    path.poses = [
        pose_stamped(planar_T(x, y, yaw), t_exec_s),
        pose_stamped(result.best.T_world_cam, t_exec_s),
    ]
    return path


def empty_path(t_exec_s: float) -> Any:
    """The answer to a plan that failed: no poses (the reason goes on the status topic)."""
    from nav_msgs.msg import Path

    path = Path()
    path.header.stamp.sec, path.header.stamp.nanosec = stamp_from_seconds(max(t_exec_s, 0.0))
    path.header.frame_id = "world"
    return path


def status_json(iteration: int, t_exec_s: float, result: Any = None, reason: str = "") -> str:
    """The ``plan/status`` text of one answer (a result, or ``None`` and the reason it failed)."""
    if result is None:
        obj = {
            "iteration": iteration,
            "t_exec_s": t_exec_s,
            "ok": False,
            "degraded": True,
            "reason": reason,
            "expected_score": None,
            "chosen_index": None,
        }
    else:
        score = float(result.expected_score)
        obj = {
            "iteration": iteration,
            "t_exec_s": t_exec_s,
            "ok": True,
            "degraded": bool(result.degraded),
            "reason": str(result.degraded_reason),
            "expected_score": score if math.isfinite(score) else None,
            "chosen_index": int(result.best_index),
        }
    return json.dumps(obj)
