"""Depth-frame helpers: input checks, back-projection, and the per-frame evidence of a voxel grid.

Pixel convention (the one of ``mapping.camera.Camera``): pixel (u, v) with integer column u and row v
looks along the optical-frame ray ``((u - cx) / fx, (v - cy) / fy, 1)`` (no skew), i.e. a voxel centre
projecting to continuous image coordinates (u*, v*) belongs to pixel ``(round(u*), round(v*))``.
Depth is z-depth in metres along the optical axis; 0, NaN and +-inf mean "no return".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.errors import InvalidInputError
from mapping.geometry import check_rigid, invert_T, transform_points


def check_intrinsics(K: np.ndarray) -> np.ndarray:
    """Return ``K`` as float (3, 3) or raise: finite, upper-triangular, fx, fy > 0, K[2, 2] = 1."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise InvalidInputError(f"K must be a finite 3x3 matrix, got shape {K.shape}")
    if K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or not np.isclose(K[2, 2], 1.0):
        raise InvalidInputError("K must be upper-triangular with K[2, 2] = 1")
    if K[0, 0] <= 0.0 or K[1, 1] <= 0.0:
        raise InvalidInputError(f"K focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    return K


def check_depth(depth: np.ndarray) -> np.ndarray:
    """Return ``depth`` as float (H, W) or raise on a wrong shape or dtype or a negative finite value."""
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.shape[0] == 0 or depth.shape[1] == 0:
        raise InvalidInputError(f"depth must be a non-empty HxW array, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        # Integer images are usually millimetres (ROS 16UC1): refuse rather than read them as metres.
        raise InvalidInputError(f"depth must be a float array in metres, got dtype {depth.dtype}")
    depth = depth.astype(float, copy=False)
    with np.errstate(invalid="ignore"):
        if np.any(np.isfinite(depth) & (depth < 0.0)):
            raise InvalidInputError("depth has negative values (use 0, NaN or inf for no return)")
    return depth


def valid_depth_mask(depth: np.ndarray, max_range_m: float = np.inf) -> np.ndarray:
    """Pixels (H, W) with a return: finite, > 0 and <= ``max_range_m``."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0.0) & (depth <= max_range_m)


def _backproject_checked(depth: np.ndarray, K: np.ndarray, max_range_m: float) -> np.ndarray:
    v, u = np.nonzero(valid_depth_mask(depth, max_range_m))
    z = depth[v, u]
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.column_stack((x * z, y * z, z))


def backproject(depth: np.ndarray, K: np.ndarray, max_range_m: float = np.inf) -> np.ndarray:
    """Returned pixels of ``depth`` (H, W) as optical-frame points (M, 3), row-major pixel order.

    x = (u - cx) z / fx, y = (v - cy) z / fy (skew honoured through K^-1); pixels without a return or
    beyond ``max_range_m`` are dropped.
    """
    return _backproject_checked(check_depth(depth), check_intrinsics(K), max_range_m)


def depth_to_points(
    depth: np.ndarray, K: np.ndarray, T_a_cam: np.ndarray, max_range_m: float = np.inf
) -> np.ndarray:
    """Returned pixels of ``depth`` (H, W) as points (M, 3) in frame a, given the optical pose ``T_a_cam``."""
    T_a_cam = check_rigid(T_a_cam, "T_a_cam")
    return transform_points(T_a_cam, backproject(depth, K, max_range_m))


def _min_filter3(img: np.ndarray) -> np.ndarray:
    """3x3 minimum filter (H, W), edges replicated; no Python loop over pixels."""
    p = np.pad(img, 1, mode="edge")
    h, w = img.shape
    out = p[1 : h + 1, 1 : w + 1].copy()
    for dv in range(3):
        for du in range(3):
            np.minimum(out, p[dv : dv + h, du : du + w], out=out)
    return out


@dataclass(frozen=True)
class FrameEvidence:
    """Flat voxel indices seen by one frame: ``hit`` (occupied evidence), ``miss`` (seen through)."""

    hit: np.ndarray
    miss: np.ndarray
    points_used: int
    points_total: int


def _grid_field(coeffs: np.ndarray, axes: list[np.ndarray]) -> np.ndarray:
    """Flat (N,) float32 values of the affine function coeffs[:3] . c + coeffs[3] at every grid centre.

    The grid is regular, so an affine function of the centre is a separable sum over the three axes:
    two broadcast additions instead of a (N, 3) matrix product.
    """
    a = (coeffs[0] * axes[0]).astype(np.float32)[:, None, None]
    b = (coeffs[1] * axes[1]).astype(np.float32)[None, :, None]
    c = (coeffs[2] * axes[2] + coeffs[3]).astype(np.float32)[None, None, :]
    return (a + b + c).ravel()


def frame_evidence(
    depth: np.ndarray,
    K: np.ndarray,
    T_obj_cam: np.ndarray,
    origin_key: np.ndarray,
    resolution: float,
    shape: tuple[int, int, int],
    z_min_m: float,
    max_range_m: float,
    surface_margin_m: float,
) -> FrameEvidence:
    """Which voxels of a grid one (already checked) depth frame hits and which it sees through.

    The grid has ``shape`` voxels from lattice key ``origin_key`` (3,): voxel (i, j, k) holds the points
    with ``floor(p / resolution) = origin_key + (i, j, k)``. Hits: voxels containing a back-projected
    return (in range, inside the grid, not below ``z_min_m``). Misses: voxels whose
    centre projects into the image in front of the surface by more than ``surface_margin_m``; a no-return
    pixel counts as a surface at ``max_range_m``. The depth used for that test is the minimum over the
    3x3 pixel neighbourhood, so a centre rounded onto the wrong side of a silhouette edge or a depth
    discontinuity is not carved. A voxel hit in this frame is never also a miss (hits win), which makes
    one frame's update to every voxel a single signed step. Indices are flat, C order of (i, j, k).
    """
    n_voxels = int(np.prod(shape))
    valid = valid_depth_mask(depth, max_range_m)

    # Hits: back-project returns into the object frame and bin them.
    points_obj = transform_points(T_obj_cam, _backproject_checked(depth, K, max_range_m))
    idx = np.floor(points_obj / resolution).astype(np.int64) - origin_key
    inside = np.all((idx >= 0) & (idx < np.asarray(shape)), axis=1) & (points_obj[:, 2] >= z_min_m)
    hit_mask = np.zeros(n_voxels, dtype=bool)
    hit_mask[np.ravel_multi_index(tuple(idx[inside].T), shape)] = True

    # Misses: project every voxel centre; compare with the (eroded) surface depth at its pixel.
    surface = np.where(valid, depth, max_range_m)
    with np.errstate(invalid="ignore"):
        surface = np.where(np.isfinite(depth) & (depth > max_range_m), max_range_m, surface)
    h, w = depth.shape
    surface_flat = _min_filter3(surface).astype(np.float32).ravel()
    P = K @ invert_T(T_obj_cam)[:3, :]  # (3, 4): [u z, v z, z] of an object-frame point
    axes = [(k + np.arange(n) + 0.5) * resolution for k, n in zip(origin_key, shape, strict=True)]
    z = _grid_field(P[2], axes)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = _grid_field(P[0], axes) / z
        v = _grid_field(P[1], axes) / z
        # Pixel = round(u*), round(v*): in the image iff -0.5 <= u* < W - 0.5 (same for v*).
        in_img = (z > 1e-6) & (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
    cand = np.flatnonzero(in_img)
    pix = (v[cand] + 0.5).astype(np.int64) * w + (u[cand] + 0.5).astype(np.int64)
    miss = cand[z[cand] < surface_flat[pix] - np.float32(surface_margin_m)]
    miss = miss[~hit_mask[miss]]
    return FrameEvidence(
        hit=np.flatnonzero(hit_mask),
        miss=miss,
        points_used=int(np.count_nonzero(inside)),
        points_total=len(idx),
    )
