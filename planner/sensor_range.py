"""Planning inside the depth camera's range (``docs/sensor-range.md``).

The paper places candidates at r_off + kappa*sigma from the predicted object whatever the camera can
see; with a large predictive spread that ring lies beyond ``max_depth`` and the frames come back
empty. The usable stand-off is

    d_max = max_depth - extent - margin

with ``extent`` the horizontal radius of the mapped object about its frame origin (the farthest
occupied voxel centre plus half a voxel; with nothing occupied yet, the farthest voxel the map holds)
and ``margin`` one map voxel (a surface that close to the limit fuses into a voxel partly beyond it).
A camera at d_max from the centre then has every point of the object within ``max_depth``.

Rules (``PlannerConfig.range_rule``): ``paper`` ignores the range; ``cap`` caps the ellipse's semi-axes
(the ring's radius) at d_max; ``clip`` pulls each candidate radially in to d_max; ``factor`` keeps the
paper's candidates and counts, per object-pose sample, only the part of each ellipsoid's depth span
that lies within ``max_depth``.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from mapping.camera import Camera
from planner.errors import ConfigError


class RangeRule(StrEnum):
    """How the planner keeps its views within the depth camera's range."""

    PAPER = "paper"  # no range term: candidates at r_off + kappa*sigma, as published
    CAP = "cap"  # semi-axes (ring radius) capped at the usable stand-off d_max
    CLIP = "clip"  # each candidate pulled radially in to d_max (the same as cap for a circle)
    FACTOR = "factor"  # paper candidates; each ellipsoid's area weighted by its in-range depth share

    @classmethod
    def parse(cls, value: RangeRule | str) -> RangeRule:
        """``RangeRule`` from a member or its value; ``ConfigError`` for an unknown name."""
        if isinstance(value, RangeRule):
            return value
        try:
            return cls(str(value))
        except ValueError:
            raise ConfigError(
                f"unknown range_rule {value!r} (known: {', '.join(r.value for r in cls)})"
            ) from None


def object_extent_m(frontier: np.ndarray, occupied: np.ndarray, resolution_m: float) -> float:
    """Horizontal radius (m) of the mapped object about its frame origin, from voxel centres (M, 3).

    The occupied voxels are what has been seen of the object; before any, the whole map (frontier)
    bounds it. Half a voxel is added so the radius reaches the voxel's outer face. 0 for an empty map."""
    points = occupied if len(occupied) else frontier
    if len(points) == 0:
        return 0.0
    return float(np.hypot(points[:, 0], points[:, 1]).max()) + 0.5 * resolution_m


def usable_range_m(camera: Camera, extent_m: float, margin_m: float) -> float:
    """d_max (m): the largest centre distance at which the whole object lies within ``max_depth``.

    Never below ``min_depth + extent`` (the near side must stay beyond the near limit)."""
    return max(camera.max_depth_m - extent_m - margin_m, camera.min_depth_m + extent_m)


def clip_offsets(offsets: np.ndarray, max_radius_m: float) -> np.ndarray:
    """Candidate offsets (n, 2) from the centre, each shortened to at most ``max_radius_m``."""
    r = np.hypot(offsets[:, 0], offsets[:, 1])
    scale = np.where(r > max_radius_m, max_radius_m / np.where(r > 0, r, 1.0), 1.0)
    return offsets * scale[:, None]


def in_range_share(
    T_cam_obj: np.ndarray, dual: np.ndarray, depth_m: np.ndarray, max_depth_m: float
) -> np.ndarray:
    """Share (V, E) of each ellipsoid's depth span [depth - h, depth + h] within ``max_depth_m``.

    h = sqrt(u^T S u) is the ellipsoid's half extent along the optical axis u (the third row of
    R_cam_obj, in the object frame); S (E, 3, 3) the dual shape; ``depth_m`` (V, E) the centre depths."""
    if dual.shape[0] == 0:
        return np.ones(depth_m.shape)
    u = T_cam_obj[:, 2, :3]
    h = np.sqrt(np.maximum(np.einsum("vi,eij,vj->ve", u, dual, u), 0.0))
    near = depth_m - h
    span = np.maximum(2.0 * h, 1e-12)
    return np.clip((max_depth_m - near) / span, 0.0, 1.0)
