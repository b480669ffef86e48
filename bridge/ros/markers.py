"""What a plan looked like, for RViz: ``visualization_msgs/MarkerArray`` on ``robot/<id>/plan/markers``.

Namespaces (each replaces its previous markers: ``DELETEALL`` first):

- ``candidates``: one ``SPHERE_LIST`` of the candidate camera positions, green = feasible, grey = not;
- ``chosen``: an ``ARROW`` from the chosen camera along its optical axis (z of the optical frame);
- ``frustum``: a ``LINE_LIST`` of the chosen view's frustum to ``depth_m``, from the last ``CameraInfo``
  of the robot (K and size); none before the first one arrived;
- ``belief``: a flat ``CYLINDER``, the 2-sigma position ellipse of the belief predicted to the execution
  time; ``samples``: a ``POINTS`` of the plan's Monte Carlo sample positions (z = 0);
- ``proxy_frontier``, ``proxy_occupied``: one ``SPHERE`` per ellipsoid of the proxy the score projects,
  placed at the predicted object pose (``bridge.ros.plan_view`` says where each comes from).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bridge.wire.ros import stamp_from_seconds

_FEASIBLE = (0.2, 0.8, 0.2, 0.9)
_INFEASIBLE = (0.5, 0.5, 0.5, 0.4)
_CHOSEN = (1.0, 0.5, 0.0, 1.0)
_BELIEF = (0.6, 0.2, 0.8, 0.35)
_SAMPLES = (0.6, 0.2, 0.8, 0.9)
_PROXY = {"frontier": (1.0, 0.6, 0.0, 0.35), "occupied": (0.15, 0.6, 1.0, 0.35)}
_SIGMAS = 2.0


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


def _orient(m: Any, R: np.ndarray) -> None:
    from bridge.wire.ros_sensors import quaternion_from_R

    if np.linalg.det(R) < 0:  # eigenvectors may come as a reflection: flip one axis
        R = R * np.array([1.0, 1.0, -1.0])
    x, y, z, w = quaternion_from_R(R)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = (
        float(x),
        float(y),
        float(z),
        float(w),
    )


def belief_markers(predicted: Any, samples_xy: np.ndarray | None, t_s: float) -> list[Any]:
    """The predicted belief's 2-sigma ellipse (``belief``) and the Monte Carlo positions (``samples``)."""
    from visualization_msgs.msg import Marker

    ellipse = _marker("belief", 0, Marker.CYLINDER, t_s, _BELIEF)
    var, vec = np.linalg.eigh(np.asarray(predicted.cov, dtype=float)[:2, :2])
    R = np.eye(3)
    R[:2, :2] = vec
    _orient(ellipse, R)
    ellipse.pose.position.x, ellipse.pose.position.y = (float(v) for v in predicted.mean[:2])
    ellipse.scale.x, ellipse.scale.y = (float(2.0 * _SIGMAS * np.sqrt(max(v, 0.0))) for v in var)
    ellipse.scale.z = 0.01
    out = [ellipse]
    if samples_xy is not None:
        pts = _marker("samples", 0, Marker.POINTS, t_s, _SAMPLES)
        pts.scale.x = pts.scale.y = 0.03
        pts.points = [_point((x, y, 0.0)) for x, y in np.asarray(samples_xy, dtype=float).reshape(-1, 2)]
        out.append(pts)
    return out


def proxy_markers(proxy: Any, T_world_obj: np.ndarray, t_s: float) -> list[Any]:
    """One ``SPHERE`` per ellipsoid ``(x - c)^T A (x - c) <= 1`` of the proxy (object frame -> world)."""
    from visualization_msgs.msg import Marker

    out = []
    T = np.asarray(T_world_obj, dtype=float)
    for name in ("frontier", "occupied"):
        ell = getattr(proxy, name)
        for i in range(ell.count):
            eig, vec = np.linalg.eigh(np.asarray(ell.shape[i], dtype=float))
            m = _marker(f"proxy_{name}", i, Marker.SPHERE, t_s, _PROXY[name])
            c = T[:3, :3] @ np.asarray(ell.centers[i], dtype=float) + T[:3, 3]
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in c)
            _orient(m, T[:3, :3] @ vec)
            m.scale.x, m.scale.y, m.scale.z = (float(2.0 / np.sqrt(max(e, 1e-12))) for e in eig)  # diameters
            out.append(m)
    return out


def plan_markers(
    result: Any,
    t_s: float,
    camera: tuple[np.ndarray, tuple[int, int]] | None,
    depth_m: float = 1.0,
    extra: list[Any] | None = None,
) -> Any:
    """``MarkerArray`` of one ``PlanResult`` (see the module docstring); ``extra`` markers appended
    (``belief_markers``, ``proxy_markers``)."""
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
    out.markers.extend(extra or [])
    return out
