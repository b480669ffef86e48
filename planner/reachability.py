"""Reachability under unicycle limits (paper Eq. reachability) and the documented fallback move.

A candidate is feasible when ``|p - p_robot| <= v_max*dt`` and the WRAPPED yaw change
``|wrap(yaw - yaw_robot)| <= omega_max*dt`` (the paper writes the plain difference; wrapping is what a
robot can actually turn, and makes yaw = pi and yaw = -pi the same heading).

Fallback when no candidate is feasible: from the current pose, move straight toward the target
candidate by at most ``v_max*dt``, then turn toward the object centre AS SEEN FROM WHERE THE ROBOT ENDS
UP by at most ``omega_max*dt`` (the yaw-rate limit holds: out of yaw reach, the camera turns as far as
allowed toward the object). The target's own inward yaw points at the object only from the target, so
keeping it leaves the camera looking past the object from anywhere short of it. The camera looks
along the base's x axis, so the base yaw is the camera's azimuth. The result is always reachable; the
planner flags it ``degraded``.
"""

from __future__ import annotations

import numpy as np

from mapping.geometry import wrap_angle

#: Slack on the limits so a pose exactly on the boundary is not lost to rounding (m, rad). The one slack
#: of every reach check: the planner's candidates, the plan client's check of a reply (its floats cross
#: the wire exactly) and the episode's ``reachable`` record.
BOUNDARY_SLACK = 1e-9


def travel(
    xy: np.ndarray, yaw_rad: np.ndarray, robot_pose: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) and wrapped turn magnitude (rad) from ``robot_pose`` to each candidate, both (n,)."""
    rx, ry, ryaw = robot_pose
    dist = np.hypot(xy[:, 0] - rx, xy[:, 1] - ry)
    turn = np.abs(wrap_angle(yaw_rad - ryaw))
    return dist, turn


def feasible_mask(
    xy: np.ndarray,
    yaw_rad: np.ndarray,
    robot_pose: tuple[float, float, float],
    v_max_mps: float,
    omega_max_radps: float,
    dt_s: float,
) -> np.ndarray:
    """Boolean mask (n,) of candidates (xy (n, 2), yaw (n,)) reachable from ``robot_pose`` in ``dt_s``."""
    dist, turn = travel(xy, yaw_rad, robot_pose)
    return (dist <= v_max_mps * dt_s + BOUNDARY_SLACK) & (turn <= omega_max_radps * dt_s + BOUNDARY_SLACK)


def within_reach(
    pose_from: tuple[float, float, float],
    pose_to: tuple[float, float, float],
    v_max_mps: float,
    omega_max_radps: float,
    dt_s: float,
) -> bool:
    """``pose_to`` ``(x, y, yaw)`` is reachable from ``pose_from`` in ``dt_s`` (``feasible_mask`` of one)."""
    x, y, yaw = pose_to
    xy, yaws = np.array([[x, y]], dtype=float), np.array([yaw], dtype=float)
    return bool(feasible_mask(xy, yaws, pose_from, v_max_mps, omega_max_radps, dt_s)[0])


def travel_cost(xy: np.ndarray, yaw_rad: np.ndarray, robot_pose: tuple[float, float, float]) -> np.ndarray:
    """Robot travel to each candidate (n,): distance (m), then turn (rad) as a lexicographic tie-break.

    Returned as distance + 1e-6 * |turn| so equal distances are ordered by the smaller turn.
    """
    dist, turn = travel(xy, yaw_rad, robot_pose)
    return dist + 1e-6 * turn


def fallback_pose(
    robot_pose: tuple[float, float, float],
    target_xy: np.ndarray,
    look_at_xy: np.ndarray,
    v_max_mps: float,
    omega_max_radps: float,
    dt_s: float,
) -> tuple[float, float, float]:
    """The reachable pose closest to ``target_xy`` (2,) along the straight line, its yaw turned toward
    ``look_at_xy`` (2,) from there as far as ``omega_max*dt`` allows (kept when the two coincide)."""
    rx, ry, ryaw = robot_pose
    d = np.asarray(target_xy, dtype=float) - np.array([rx, ry])
    dist = float(np.hypot(d[0], d[1]))
    step = min(dist, v_max_mps * dt_s)
    x, y = (rx, ry) if dist == 0.0 else (rx + step * d[0] / dist, ry + step * d[1] / dist)
    aim = np.asarray(look_at_xy, dtype=float) - np.array([x, y])
    aim_yaw = float(np.arctan2(aim[1], aim[0])) if np.hypot(aim[0], aim[1]) > 0.0 else ryaw
    turn = float(wrap_angle(aim_yaw - ryaw))
    max_turn = omega_max_radps * dt_s
    yaw = float(wrap_angle(ryaw + float(np.clip(turn, -max_turn, max_turn))))
    return float(x), float(y), yaw
