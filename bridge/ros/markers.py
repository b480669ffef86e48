"""What a plan looked like, for RViz: ``visualization_msgs/MarkerArray`` on ``robot/<id>/plan/markers``.

Namespaces (each replaces its previous markers: ``DELETEALL`` first):

- ``candidates``: one ``SPHERE_LIST`` of the candidate camera positions, green = feasible, grey = not;
- ``chosen``: an ``ARROW`` from the chosen camera along its optical axis (z of the optical frame);
- ``frustum``: a ``LINE_LIST`` of the chosen view's frustum to ``depth_m``, from the last ``CameraInfo``
  of the robot (K and size); none before the first one arrived;
- ``belief``: a ``SPHERE`` scaled to the 2-sigma ellipse of the target's position belief (the estimator's
  ``Odometry`` covariance), at z = 0 -- the uncertainty the planner's ellipsoid proxy is propagated with.
  The proxy itself is internal to the planner service and not on the wire.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bridge.wire.ros import stamp_from_seconds
from bridge.wire.ros_sensors import quaternion_from_R

_FEASIBLE = (0.2, 0.8, 0.2, 0.9)
_INFEASIBLE = (0.5, 0.5, 0.5, 0.4)
_CHOSEN = (1.0, 0.5, 0.0, 1.0)


def _marker(ns: str, mid: int, kind: int, t_s: float, rgba: tuple[float, ...]) -> Any:
    from visualization_msgs.msg import Marker

    m = Marker()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp_from_seconds(max(t_s, 0.0))
    m.header.frame_id = "world"
    m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in rgba)
    return m


def _point(xyz: Any) -> Any:
    from geometry_msgs.msg import Point

    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def frustum_corners(
    T_world_cam: np.ndarray, K: np.ndarray, size_wh: tuple[int, int], depth_m: float
) -> np.ndarray:
    """The 4 far corners (4, 3) of a pinhole frustum in world, at z = ``depth_m`` in the optical frame."""
    w, h = size_wh
    uv = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    rays = np.column_stack([(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1], np.ones(4)])
    pts_cam = rays * depth_m
    return pts_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]


def plan_markers(
    result: Any, t_s: float, camera: tuple[np.ndarray, tuple[int, int]] | None, depth_m: float = 1.0
) -> Any:
    """``MarkerArray`` of one ``PlanResult`` (see the module docstring)."""
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    out = MarkerArray()
    clear = Marker()
    clear.action = Marker.DELETEALL
    out.markers.append(clear)
    cands = _marker("candidates", 0, Marker.SPHERE_LIST, t_s, _FEASIBLE)
    cands.scale.x = cands.scale.y = cands.scale.z = 0.05
    for c in result.candidates:
        cands.points.append(_point(np.asarray(c.T_world_cam)[:3, 3]))
        r, g, b, a = _FEASIBLE if c.feasible else _INFEASIBLE
        cands.colors.append(ColorRGBA(r=r, g=g, b=b, a=a))
    out.markers.append(cands)
    T = np.asarray(result.best.T_world_cam)
    arrow = _marker("chosen", 0, Marker.ARROW, t_s, _CHOSEN)
    arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.02, 0.04, 0.06
    arrow.points = [_point(T[:3, 3]), _point(T[:3, 3] + 0.3 * T[:3, 2])]
    out.markers.append(arrow)
    if camera is not None:
        K, size = camera
        corners = frustum_corners(T, K, size, depth_m)
        lines = _marker("frustum", 0, Marker.LINE_LIST, t_s, _CHOSEN)
        lines.scale.x = 0.01
        for i in range(4):
            lines.points += [_point(T[:3, 3]), _point(corners[i])]
            lines.points += [_point(corners[i]), _point(corners[(i + 1) % 4])]
        out.markers.append(lines)
    return out


def belief_marker(x_m: float, y_m: float, cov_xy: np.ndarray, t_s: float) -> Any:
    """A flat ``SPHERE`` on the 2-sigma ellipse of a position covariance (2, 2)."""
    from visualization_msgs.msg import Marker

    evals, evecs = np.linalg.eigh(np.asarray(cov_xy, dtype=float))
    evals = np.clip(evals, 1e-12, None)
    yaw = math.atan2(evecs[1, 1], evecs[0, 1])  # the major axis (largest eigenvalue last)
    m = _marker("belief", 0, Marker.SPHERE, t_s, (0.2, 0.4, 1.0, 0.4))
    m.pose.position.x, m.pose.position.y = float(x_m), float(y_m)
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    qx, qy, qz, qw = quaternion_from_R(R)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = qx, qy, qz, qw
    m.scale.x, m.scale.y, m.scale.z = 4 * math.sqrt(evals[1]), 4 * math.sqrt(evals[0]), 0.01
    return m
