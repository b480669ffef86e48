"""What each frame of an episode saw: depth points, whether it had data, where the camera stood.

Per frame (k = 0..K): the number of valid depth points, the planar distance from the camera's optical
centre to the TRUE object centre, and the angle between the optical axis and the direction to that
centre (seen in the ground plane). Per run: frames with data (at least ``MIN_FRAME_POINTS`` points),
the robot's path length (sum of the planar steps between executed poses) and the camera–object angle
of the degraded plans. Everything is computed from the episode's own records, so it is as
deterministic as they are.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: A frame "has data" with at least this many valid depth points (a 320x240 view of the object at the
#: paper's 1.7 m stand-off returns several thousand; a frame below 500 shows at most a sliver of it).
MIN_FRAME_POINTS = 500


def camera_geometry(T_world_cam: np.ndarray, object_xy: Sequence[float]) -> tuple[float, float]:
    """(planar distance m, angle deg) from the camera of ``T_world_cam`` (4, 4) to ``object_xy`` (2,):
    the distance of the optical centre to the object centre in the ground plane, and the angle between
    the optical axis (camera z, projected on the plane) and the direction to it (0 = looking at it)."""
    d = np.asarray(object_xy, dtype=float)[:2] - T_world_cam[:2, 3]
    axis = T_world_cam[:2, 2]
    dist = float(np.hypot(d[0], d[1]))
    norm = dist * float(np.hypot(axis[0], axis[1]))
    if norm == 0.0:
        return dist, math.nan
    cos = max(-1.0, min(1.0, float(axis @ d) / norm))
    return dist, math.degrees(math.acos(cos))


def run_stats(iterations: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-run frame statistics from the per-iteration records (see the module docstring)."""
    points = [int(it["n_depth_points"]) for it in iterations]
    poses = [it["robot_pose"] for it in iterations]
    path = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(poses))
    return {
        "depth_points": points,
        "frames_with_data": sum(p >= MIN_FRAME_POINTS for p in points),
        "frames": len(points),
        "camera_object_distance_m": [it["camera_object_distance_m"] for it in iterations],
        "camera_object_angle_deg": [it["camera_object_angle_deg"] for it in iterations],
        "degraded_angle_deg": [it["camera_object_angle_deg"] for it in iterations[1:] if it.get("degraded")],
        "path_length_m": path,
    }
