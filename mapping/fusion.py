"""Depth-frame helpers: input checks, back-projection, and the per-frame evidence of a voxel grid.

Pixel convention (the one of ``mapping.camera.Camera``): pixel (u, v) with integer column u and row v
looks along the optical-frame ray ``((u - cx) / fx, (v - cy) / fy, 1)`` (no skew), i.e. a voxel centre
projecting to continuous image coordinates (u*, v*) belongs to pixel ``(round(u*), round(v*))``.
Depth is z-depth in metres along the optical axis; 0, NaN and +-inf mean "no return".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping import fusion_kernels
from mapping.carve import carve_misses, carve_setup, valid_depth_mask
from mapping.errors import InvalidInputError
from mapping.geometry import check_rigid, transform_points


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


def _backproject_checked(depth: np.ndarray, K: np.ndarray, max_range_m: float, stride: int = 1) -> np.ndarray:
    # stride > 1: only the centre pixel of every stride x stride block
    first = stride // 2
    sampled = depth[first::stride, first::stride] if stride > 1 else depth
    v, u = np.nonzero(valid_depth_mask(sampled, max_range_m))
    z = sampled[v, u]
    if stride > 1:
        v, u = v * stride + first, u * stride + first
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.column_stack((x * z, y * z, z))


def _returns(
    depth: np.ndarray, K: np.ndarray, max_range_m: float, surface_out: np.ndarray | None
) -> np.ndarray:
    """``_backproject_checked`` of a float32 frame: the returned pixels found in one compiled pass
    (same pixels, same order, same arithmetic), which also fills ``surface_out`` when given."""
    kernels = fusion_kernels.get()
    if kernels is None or depth.dtype != np.float32:
        if surface_out is not None:
            surface_out.flat[0] = np.nan
        return _backproject_checked(depth, K, max_range_m)
    rows, cols = np.empty(depth.size, dtype=np.int64), np.empty(depth.size, dtype=np.int64)
    surface = surface_out if surface_out is not None else np.empty(depth.shape, dtype=np.float32)
    n = kernels["returns"](depth, np.float32(max_range_m), rows, cols, surface)
    v, u = rows[:n], cols[:n]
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


def check_depth_f32(depth: np.ndarray) -> np.ndarray:
    """``check_depth``, but returning float32 (H, W) without a float64 copy (the fusion hot path).

    Accepts and refuses exactly what ``check_depth`` does.
    """
    depth = np.asarray(depth)
    if (
        depth.ndim != 2
        or depth.shape[0] == 0
        or depth.shape[1] == 0
        or not np.issubdtype(depth.dtype, np.floating)
    ):
        return check_depth(depth).astype(np.float32)  # raises with the right message
    with np.errstate(invalid="ignore"):
        if np.any(depth < 0.0):  # rare: -inf (no return) is allowed, other negatives are not
            check_depth(depth)
    return depth.astype(np.float32, copy=False)


#: Samples per voxel side at the far end of the range that the pooled path keeps (see ``pool_size``).
POOL_SAMPLES_PER_VOXEL = 3.0


def pool_size(K: np.ndarray, resolution: float, max_range_m: float) -> int:
    """Pixel block size b of the pooled fusion path; 1 means the exact per-pixel path.

    A voxel at ``max_range_m`` spans ``resolution * f / max_range_m`` pixels (f the smaller focal
    length); b is that footprint over ``POOL_SAMPLES_PER_VOXEL``, so every voxel side still gets at
    least three samples. With the default 3 cm voxels and 2.5 m range: 1 at 320x240 (exact), 2 at
    640x480, 4 at 1280x720 (same field of view), i.e. a pooled image of about 320x240 at every size.
    """
    footprint = resolution * min(float(K[0, 0]), float(K[1, 1])) / max_range_m
    return max(1, int(footprint / POOL_SAMPLES_PER_VOXEL))


def _sampled_hits(
    depth: np.ndarray,
    K: np.ndarray,
    T_obj_cam: np.ndarray,
    stride: int,
    origin_key: np.ndarray,
    resolution: float,
    shape: tuple[int, int, int],
    z_min_m: float,
    max_range_m: float,
) -> tuple[np.ndarray, int, int]:
    """Flat indices of the voxels holding the returns of every ``stride``-th pixel (block centres),
    the returns used and sampled. float32 and separable: an object-frame point is z * (a[u] + b[v]) + t
    per axis, with a and b tabulated once per image column and row."""
    first = stride // 2
    M = T_obj_cam[:3, :3] @ np.linalg.inv(K)  # object-frame ray of pixel (u, v): M @ (u, v, 1)
    u = np.arange(first, depth.shape[1], stride)
    v = np.arange(first, depth.shape[0], stride)
    inv_res = 1.0 / resolution
    a = np.stack([((M[axis, 0] * u + M[axis, 2]) * inv_res).astype(np.float32) for axis in range(3)])
    c = np.stack([(M[axis, 1] * v * inv_res).astype(np.float32) for axis in range(3)])
    offset = np.array([T_obj_cam[a, 3] * inv_res - origin_key[a] for a in range(3)], dtype=np.float32)
    z_check = z_min_m > origin_key[2] * resolution  # returns below z_min are ground, never hits
    zc_u, zc_v = M[2, 0] * u + M[2, 2], M[2, 1] * v
    kernels = fusion_kernels.get()
    if kernels is not None:
        hit = np.zeros(int(np.prod(shape)), dtype=bool)
        used, total = kernels["sampled_hits"](
            depth, first, stride, np.float32(max_range_m), a, c, offset, np.asarray(shape, dtype=np.int64),
            z_check, zc_u, zc_v, np.float32(T_obj_cam[2, 3]), np.float32(z_min_m), hit,
        )  # fmt: skip
        return np.flatnonzero(hit), int(used), int(total)
    sampled = depth[first::stride, first::stride]
    rows, cols = np.nonzero(valid_depth_mask(sampled, max_range_m))
    z = sampled[rows, cols]
    keep = np.ones(z.shape[0], dtype=bool)
    flat = np.zeros(z.shape[0], dtype=np.int64)
    for axis in range(3):
        i = np.floor(z * (a[axis][cols] + c[axis][rows]) + offset[axis]).astype(np.int64)
        keep &= (i >= 0) & (i < shape[axis])
        flat = flat * shape[axis] + i
    if z_check:
        z_obj = z * (zc_u[cols] + zc_v[rows]).astype(np.float32) + np.float32(T_obj_cam[2, 3])
        keep &= z_obj >= z_min_m
    return flat[keep], int(np.count_nonzero(keep)), int(z.shape[0])


def frame_hits(
    depth: np.ndarray,
    K: np.ndarray,
    T_obj_cam: np.ndarray,
    origin_key: np.ndarray,
    resolution: float,
    shape: tuple[int, int, int],
    z_min_m: float,
    max_range_m: float,
    b: int,
    surface_out: np.ndarray | None = None,
) -> tuple[np.ndarray, int, int]:
    """Flat (N,) bool mask of the voxels holding a return of a checked frame (see ``frame_evidence``),
    the returns used and sampled; pixel block ``b`` (1: every pixel). With b = 1 and the compiled
    kernels, ``surface_out`` (H, W) float32, if given, receives the return or ``max_range_m`` per pixel
    (the exact rule's surface before its 3x3 minimum) from the same pass; its first element is set
    to NaN when it was not filled."""
    n_voxels = int(np.prod(shape))
    hit_mask = np.zeros(n_voxels, dtype=bool)
    if b == 1:
        points_obj = transform_points(T_obj_cam, _returns(depth, K, max_range_m, surface_out))
        idx = np.floor(points_obj / resolution).astype(np.int64) - origin_key
        inside = np.all((idx >= 0) & (idx < np.asarray(shape)), axis=1) & (points_obj[:, 2] >= z_min_m)
        hit_mask[np.ravel_multi_index(tuple(idx[inside].T), shape)] = True
        n_used, n_total = int(np.count_nonzero(inside)), len(idx)
    else:
        hits, n_used, n_total = _sampled_hits(
            depth, K, T_obj_cam, max(1, b // 2), origin_key, resolution, shape, z_min_m, max_range_m
        )
        hit_mask[hits] = True

    return hit_mask, n_used, n_total


@dataclass(frozen=True)
class FrameEvidence:
    """Flat voxel indices seen by one frame: ``hit`` (occupied evidence), ``miss`` (seen through)."""

    hit: np.ndarray
    miss: np.ndarray
    points_used: int
    points_total: int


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
    pool: int | None = None,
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

    Cost independent of the image size: with a pixel block b = ``pool`` (None: ``pool_size``) above 1,
    hits come from every (b // 2)-th pixel in u and v only (``points_*`` count those samples; every
    4th pixel lost ~15 % of the sliver hits at 720p, every 2nd keeps labels within 0.3 %), and
    the surface depth of a voxel is the minimum over the blocks covering its pixel's 3x3
    neighbourhood (a superset of the exact neighbourhood: it never carves more). b = 1 is the exact
    per-pixel rule; ``pool_size`` gives 1 at 320x240 with the default grid.
    """
    b = pool_size(K, resolution, max_range_m) if pool is None else int(pool)

    surface = np.empty(depth.shape, dtype=np.float32) if b == 1 else None
    hit_mask, n_used, n_total = frame_hits(
        depth, K, T_obj_cam, origin_key, resolution, shape, z_min_m, max_range_m, b, surface
    )

    # Misses: voxel centres in front of the (eroded) surface depth at their pixel.
    setup = carve_setup(
        depth, K, T_obj_cam, origin_key, resolution, shape, max_range_m, b, surface_margin_m, surface
    )
    miss = carve_misses(setup, hit_mask)
    return FrameEvidence(
        hit=np.flatnonzero(hit_mask),
        miss=miss,
        points_used=n_used,
        points_total=n_total,
    )
