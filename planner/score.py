"""PB-NBV score of camera poses relative to the object (paper Eqs. projection, depth order, det score)
and its Monte Carlo expectation over object-pose samples (paper Eq. mc score).

S(T_obj_cam) = sum_u w_F,u |Omega_F,u| - sum_v w_O,v |Omega_O,v|, with w = alpha^(rank - 1) and the rank
taken over ALL ellipsoids (frontier and occupied together) sorted by the depth of their centres along
the optical axis, nearest first. Ellipsoids wholly behind the camera are ranked last (they have no
image, so they must not push visible ones down the ranking). Equal depths keep the input order
(frontier before occupied), so the ranking is deterministic.
"""

from __future__ import annotations

import numpy as np

from mapping.camera import Camera
from mapping.geometry import invert_T
from planner import kernels
from planner.ellipsoids import Ellipsoids
from planner.projection import project
from planner.raster import raster_areas
from planner.sensor_range import in_range_share


def _stack(frontier: Ellipsoids, occupied: Ellipsoids) -> tuple[Ellipsoids, np.ndarray]:
    ell = Ellipsoids(
        np.concatenate([frontier.centers, occupied.centers]),
        np.concatenate([frontier.shape, occupied.shape]),
        np.concatenate([frontier.dual, occupied.dual]),
    )
    sign = np.concatenate([np.ones(frontier.count), -np.ones(occupied.count)])
    return ell, sign


def depth_rank_weights(depth_m: np.ndarray, behind: np.ndarray, alpha: float) -> np.ndarray:
    """alpha^(rank - 1) (V, E) from centre depths (V, E); wholly-behind ellipsoids ranked last."""
    key = np.where(behind, np.inf, depth_m)
    # the E powers once, scattered to the ranked positions (np.power on every pair cost ~1 ms)
    weights = np.empty(key.shape)
    powers = np.power(alpha, np.arange(key.shape[1], dtype=float))
    compiled = kernels.get()
    if compiled is not None and not np.isnan(key).any():  # a compiled stable sort per view
        compiled["rank_weights"](np.ascontiguousarray(key, dtype=float), powers, weights)
        return weights
    order = np.argsort(key, axis=1, kind="stable")
    np.put_along_axis(weights, order, np.broadcast_to(powers, key.shape), axis=1)
    return weights


def view_scores(
    T_cam_obj: np.ndarray,
    frontier: Ellipsoids,
    occupied: Ellipsoids,
    cam: Camera,
    alpha: float,
    *,
    exact_clipping: bool = True,
    method: str = "fast",
    range_m: float | None = None,
) -> np.ndarray:
    """Deterministic PB-NBV score (V,) of each view T_cam_obj (V, 4, 4) (object -> optical frame).

    ``method="raster"`` counts pixels with the ray-casting reference instead of the closed form.
    ``range_m`` (the camera's max depth) weights each ellipsoid's area by the share of its depth span
    within it (``sensor_range.in_range_share``); None scores as the paper does.
    """
    weighted, sign = _weighted_areas(
        T_cam_obj, frontier, occupied, cam, alpha, exact_clipping, method, range_m
    )
    return weighted @ sign


def _weighted_areas(
    T_cam_obj: np.ndarray,
    frontier: Ellipsoids,
    occupied: Ellipsoids,
    cam: Camera,
    alpha: float,
    exact_clipping: bool,
    method: str,
    range_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Depth-rank weighted projected areas (V, E) of every ellipsoid and its sign (E,): +1 frontier,
    -1 occupied."""
    ell, sign = _stack(frontier, occupied)
    if ell.count == 0:
        return np.zeros((T_cam_obj.shape[0], 0)), sign
    proj = project(T_cam_obj, ell, cam, exact_clipping)
    area = proj.area if method == "fast" else raster_areas(T_cam_obj, ell, cam)
    if range_m is not None:  # what lies beyond the camera's range returns no depth
        area = area * in_range_share(T_cam_obj, ell.dual, proj.depth_m, range_m)
    w = depth_rank_weights(proj.depth_m, proj.behind, alpha)
    return w * area, sign


def expected_overlap(
    T_world_cam: np.ndarray,
    T_world_obj: np.ndarray,
    frontier: Ellipsoids,
    occupied: Ellipsoids,
    cam: Camera,
    alpha: float,
    *,
    exact_clipping: bool = True,
    range_m: float | None = None,
) -> np.ndarray:
    """Expected overlap (C,) of each camera with the known surface: E[weighted occupied area] /
    E[weighted frontier + occupied area] over the N object-pose samples (0 where nothing projects).

    Registration needs a view that sees part of what is already mapped; the plain score penalizes it."""
    C, N = T_world_cam.shape[0], T_world_obj.shape[0]
    T = relative_poses(T_world_cam, T_world_obj).reshape(C * N, 4, 4)
    weighted, sign = _weighted_areas(T, frontier, occupied, cam, alpha, exact_clipping, "fast", range_m)
    occ = (weighted @ (sign < 0).astype(float)).reshape(C, N).mean(axis=1)
    total = weighted.sum(axis=1).reshape(C, N).mean(axis=1)
    return np.where(total > 0, occ / np.where(total > 0, total, 1.0), 0.0)


def relative_poses(T_world_cam: np.ndarray, T_world_obj: np.ndarray) -> np.ndarray:
    """T_cam_obj (C, N, 4, 4) = inv(inv(T_world_obj[n]) @ T_world_cam[c]) for C cameras and N samples."""
    T_cam_world = invert_T(T_world_cam)
    return np.matmul(T_cam_world[:, None], T_world_obj[None, :])


def expected_scores(
    T_world_cam: np.ndarray,
    T_world_obj: np.ndarray,
    frontier: Ellipsoids,
    occupied: Ellipsoids,
    cam: Camera,
    alpha: float,
    *,
    exact_clipping: bool = True,
    method: str = "fast",
    range_m: float | None = None,
) -> np.ndarray:
    """Per-sample scores (C, N) of C camera poses against the SAME N object-pose samples (common random
    numbers: every candidate sees identical samples, so their differences carry no sampling noise)."""
    C, N = T_world_cam.shape[0], T_world_obj.shape[0]
    T = relative_poses(T_world_cam, T_world_obj).reshape(C * N, 4, 4)
    return view_scores(
        T, frontier, occupied, cam, alpha, exact_clipping=exact_clipping, method=method, range_m=range_m
    ).reshape(C, N)
