"""Shared scenes for the planner tests: random ellipsoid scenes, views around them, voxel shells."""

from __future__ import annotations

import numpy as np

from estimator.belief import Belief
from mapping.camera import Camera
from mapping.geometry import invert_T, planar_T
from planner.ellipsoids import Ellipsoids
from planner.proxy import VoxelSets

CAM = Camera()


def random_ellipsoids(rng: np.random.Generator, n: int, spread_m: float = 0.35) -> Ellipsoids:
    """n random ellipsoids (object frame) with centres in a box around (0, 0, 0.45), semi-axes 2-20 cm."""
    centers = rng.uniform(-spread_m, spread_m, (n, 3)) + np.array([0.0, 0.0, 0.45])
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    axes = rng.uniform(0.02, 0.2, (n, 3))
    dual = np.einsum("nij,nj,nkj->nik", q, axes**2, q)
    return Ellipsoids.from_dual(centers, dual)


def random_view(rng: np.random.Generator, radius_range: tuple[float, float] = (0.9, 2.0)) -> np.ndarray:
    """T_cam_obj (4, 4) of a camera on a circle around the object, yaw jittered so borders clip."""
    az = rng.uniform(-np.pi, np.pi)
    r = rng.uniform(*radius_range)
    yaw = az + np.pi + rng.uniform(-0.4, 0.4)
    T_obj_cam = planar_T(r * np.cos(az), r * np.sin(az), yaw) @ CAM.T_base_cam
    return invert_T(T_obj_cam)


def shell_sets(res: float = 0.03, seen_x_above: float = 0.1) -> VoxelSets:
    """A voxelized spherical shell (radius ~0.42 m, centre 0.45 m up): the part with x > seen_x_above
    is occupied, the band just below it is frontier (a half-seen object)."""
    g = np.mgrid[-0.45:0.45:res, -0.45:0.45:res, 0.02:0.92:res].reshape(3, -1).T
    r = np.linalg.norm(g - np.array([0.0, 0.0, 0.45]), axis=1)
    shell = g[(r > 0.40) & (r < 0.43)]
    occupied = shell[shell[:, 0] > seen_x_above]
    frontier = shell[(shell[:, 0] <= seen_x_above) & (shell[:, 0] > seen_x_above - 0.1)]
    return VoxelSets(frontier, occupied, res)


def moving_beliefs(cov_scale: float = 1.0) -> tuple[Belief, Belief]:
    """Current belief of an object moving along +x at 0.5 m/s, and its one-step prediction."""
    cov = np.diag([0.01, 0.01, 0.004, 0.004]) * cov_scale
    current = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), cov, q_c=0.01 * cov_scale)
    return current, current.predict(1.0)
