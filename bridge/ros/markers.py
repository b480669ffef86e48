"""What a plan looked like, for RViz: ``visualization_msgs/MarkerArray`` on ``robot/<id>/plan/markers``.

Namespaces (each replaces its previous markers: ``DELETEALL`` first):

- ``candidates``: one ``SPHERE_LIST`` of the candidate camera positions, green = feasible, grey = not;
- ``chosen``: an ``ARROW`` from the chosen camera along its optical axis (z of the optical frame);
- ``frustum``: a ``LINE_LIST`` of the chosen view's frustum to ``depth_m``, from the last ``CameraInfo``
  of the robot (K and size); none before the first one arrived;
- ``samples``: a ``SPHERE_LIST`` on the ground of the Monte Carlo object positions the plan scored
  against (``PlanResult.samples``, as the reply carries them); none for a policy that does not score;

The planner's ellipsoid proxy is internal to the planner service (not in its reply), so it is not drawn;
the target's uncertainty is in the ``Odometry`` covariance, which RViz draws itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bridge.wire.ros import stamp_from_seconds

_FEASIBLE = (0.2, 0.8, 0.2, 0.9)
_INFEASIBLE = (0.5, 0.5, 0.5, 0.4)
_CHOSEN = (1.0, 0.5, 0.0, 1.0)
_SAMPLE = (0.3, 0.6, 1.0, 0.8)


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
    samples = np.asarray(getattr(result, "samples", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    if len(samples):
        dots = _marker("samples", 0, Marker.SPHERE_LIST, t_s, _SAMPLE)
        dots.scale.x = dots.scale.y = dots.scale.z = 0.03
        dots.points = [_point((x, y, 0.0)) for x, y, _ in samples]
        out.markers.append(dots)
    return out
