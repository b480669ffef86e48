"""Which frontier voxels some candidate view could ever see: the view frustum's height band.

Candidates stand on a ring (or ellipse) of radii ``[r_min, r_max]`` around the object centre, with the
camera at height ``h`` above the ground and looking horizontally toward the centre (pitch from the
mount). A voxel at height ``z`` and horizontal distance ``rho`` from the centre is at most
``r_max + rho`` and at least ``max(r_min - rho, 0)`` away from any candidate, horizontally. It can be
inside some candidate's frustum only if its elevation angle from a camera at one of those distances is
within the vertical field of view: ``h + d tan(pitch - down) <= z <= h + d tan(pitch + up)``, with ``d``
also capped by the depth range. The test is conservative (the whole voxel cube, the farthest and the
nearest candidate): a voxel it drops is out of every candidate's frustum; one it keeps may still be
occluded. With the level camera at 0.3 m the band's top is ~1.1 m over the object centre, so
unknown voxels above it (which no ray of ours can ever reach) stop weighing in every score.
"""

from __future__ import annotations

import math

import numpy as np

from mapping.camera import Camera


def vertical_fov(camera: Camera) -> tuple[float, float, float]:
    """``(pitch, up, down)`` in radians: the optical axis' elevation (up positive) and the angles from it
    to the top and bottom image edges (pixel edges, not centres)."""
    R = camera.T_base_cam[:3, :3]
    pitch = math.asin(float(np.clip(R[2, 2], -1.0, 1.0)))  # optical z in the base frame
    up = math.atan((camera.cy + 0.5) / camera.fy)
    down = math.atan((camera.height - 0.5 - camera.cy) / camera.fy)
    return pitch, up, down


def height_band(
    camera: Camera, d_min: np.ndarray | float, d_max: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest height (m) inside the vertical field of view at horizontal distances in
    ``[d_min, d_max]`` from the camera (arrays broadcast)."""
    pitch, up, down = vertical_fov(camera)
    h = float(camera.mount_xyz_m[2])
    hfov_half = math.atan((camera.width / 2.0) / camera.fx)
    steepest = max(abs(pitch + up), abs(pitch - down))
    # a point farther than this horizontally is beyond max_depth whatever its bearing in the image
    d_cap = camera.max_depth_m / (math.cos(hfov_half) * math.cos(min(steepest, 1.5)))
    lo_d = np.minimum(np.asarray(d_min, dtype=float), d_cap)
    hi_d = np.minimum(np.asarray(d_max, dtype=float), d_cap)
    t_top, t_bottom = math.tan(pitch + up), math.tan(pitch - down)
    top = h + np.where(t_top > 0, hi_d, lo_d) * t_top
    bottom = h + np.where(t_bottom < 0, hi_d, lo_d) * t_bottom
    return bottom, top


def visible_frontier_mask(
    frontier: np.ndarray, camera: Camera, r_min: float, r_max: float, resolution: float
) -> np.ndarray:
    """Boolean (M,): which frontier voxel centres (M, 3), object frame, could be inside some candidate's
    frustum for candidate radii ``[r_min, r_max]`` (m) around the object centre."""
    P = np.asarray(frontier, dtype=float).reshape(-1, 3)
    half_diag = resolution * math.sqrt(2.0) / 2.0
    rho = np.hypot(P[:, 0], P[:, 1])
    d_max = r_max + rho + half_diag
    d_min = np.maximum(r_min - rho - half_diag, 0.0)
    bottom, top = height_band(camera, d_min, d_max)
    z = P[:, 2]
    half = resolution / 2.0
    return (z + half >= bottom) & (z - half <= top)  # type: ignore[no-any-return]
