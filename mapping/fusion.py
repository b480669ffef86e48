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


def _block_min(depth: np.ndarray, max_range_m: float, b: int) -> np.ndarray:
    """Surface depth pooled over b x b pixel blocks (ceil(H / b), ceil(W / b)), float32: the minimum
    return of each block, capped at ``max_range_m``, or ``max_range_m`` when the block has none.

    The min runs on the float bits minus one, as uint32: for the non-negative floats that is the
    float order, and 0 (like -0.0, -inf and NaN) becomes larger than every return, so no-return
    pixels drop out without a masking pass. Whole-row slices first (contiguous), then columns on the
    b-times smaller result.
    """
    h, w = depth.shape
    ph, pw = -h % b, -w % b
    if ph or pw:
        depth = np.pad(depth, ((0, ph), (0, pw)), mode="edge")
    bits = np.ascontiguousarray(depth, dtype=np.float32).view(np.uint32)
    one = np.uint32(1)
    rows = bits[0::b] - one
    for i in range(1, b):
        np.minimum(rows, bits[i::b] - one, out=rows)
    out = rows[:, 0::b].copy()
    for i in range(1, b):
        np.minimum(out, rows[:, i::b], out=out)
    pooled = (out + one).view(np.float32)
    r = np.float32(max_range_m)
    with np.errstate(invalid="ignore"):
        return np.where(pooled > 0.0, np.fmin(pooled, r), r)


def _pair_index(n_pixels: int, b: int) -> np.ndarray:
    """Per pixel index p (n_pixels,): 2j when p - 1 and p + 1 (clipped) lie in block j, else 2j + 1
    (they straddle blocks j and j + 1); indexes the output of ``_pair_min``."""
    p = np.arange(n_pixels)
    lo, hi = np.maximum(p - 1, 0) // b, np.minimum(p + 1, n_pixels - 1) // b
    return 2 * lo + (hi > lo)


def _pair_min(a: np.ndarray, axis: int) -> np.ndarray:
    """Along ``axis`` (n -> 2n): entry 2j = a[j], entry 2j + 1 = min(a[j], a[j + 1]) (a[n] := a[n - 1])."""
    a = np.moveaxis(a, axis, -1)
    out = np.empty((*a.shape[:-1], 2 * a.shape[-1]), dtype=a.dtype)
    out[..., 0::2] = a
    out[..., 1:-1:2] = np.minimum(a[..., :-1], a[..., 1:])
    out[..., -1] = a[..., -1]
    return np.moveaxis(out, -1, axis)


def _pooled_surface_at(
    depth: np.ndarray, max_range_m: float, b: int, pu: np.ndarray, pv: np.ndarray
) -> np.ndarray:
    """Per pixel (pu, pv) (n,): the minimum pooled surface over the blocks covering its 3x3
    neighbourhood (b >= 2, so at most 2 x 2 blocks): a superset of the exact path's 3x3 minimum, so
    it never carves more. All 2 x 2 combinations are tabulated once; each voxel is one gather."""
    h, w = depth.shape
    table = np.ascontiguousarray(_pair_min(_pair_min(_block_min(depth, max_range_m, b), 0), 1))
    return table.ravel()[_pair_index(h, b)[pv] * table.shape[1] + _pair_index(w, b)[pu]]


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
    sampled = depth[first::stride, first::stride]
    rows, cols = np.nonzero(valid_depth_mask(sampled, max_range_m))
    z = sampled[rows, cols]
    M = T_obj_cam[:3, :3] @ np.linalg.inv(K)  # object-frame ray of pixel (u, v): M @ (u, v, 1)
    u = np.arange(first, depth.shape[1], stride)
    v = np.arange(first, depth.shape[0], stride)
    inv_res = 1.0 / resolution
    keep = np.ones(z.shape[0], dtype=bool)
    flat = np.zeros(z.shape[0], dtype=np.int64)
    for axis in range(3):
        a = ((M[axis, 0] * u + M[axis, 2]) * inv_res).astype(np.float32)
        c = (M[axis, 1] * v * inv_res).astype(np.float32)
        offset = T_obj_cam[axis, 3] * inv_res - origin_key[axis]
        i = np.floor(z * (a[cols] + c[rows]) + np.float32(offset)).astype(np.int64)
        keep &= (i >= 0) & (i < shape[axis])
        flat = flat * shape[axis] + i
    if z_min_m > origin_key[2] * resolution:  # returns below z_min are ground, never hits
        zc = M[2, 0] * u + M[2, 2]
        z_obj = z * (zc[cols] + M[2, 1] * v[rows]).astype(np.float32) + np.float32(T_obj_cam[2, 3])
        keep &= z_obj >= z_min_m
    return flat[keep], int(np.count_nonzero(keep)), int(z.shape[0])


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
    n_voxels = int(np.prod(shape))
    b = pool_size(K, resolution, max_range_m) if pool is None else int(pool)

    # Hits: back-project returns into the object frame and bin them.
    hit_mask = np.zeros(n_voxels, dtype=bool)
    if b == 1:
        points_obj = transform_points(T_obj_cam, _backproject_checked(depth, K, max_range_m))
        idx = np.floor(points_obj / resolution).astype(np.int64) - origin_key
        inside = np.all((idx >= 0) & (idx < np.asarray(shape)), axis=1) & (points_obj[:, 2] >= z_min_m)
        hit_mask[np.ravel_multi_index(tuple(idx[inside].T), shape)] = True
        n_used, n_total = int(np.count_nonzero(inside)), len(idx)
    else:
        hits, n_used, n_total = _sampled_hits(
            depth, K, T_obj_cam, max(1, b // 2), origin_key, resolution, shape, z_min_m, max_range_m
        )
        hit_mask[hits] = True

    # Misses: project every voxel centre; compare with the (eroded) surface depth at its pixel.
    h, w = depth.shape
    P = K @ invert_T(T_obj_cam)[:3, :]  # (3, 4): [u z, v z, z] of an object-frame point
    axes = [(k + np.arange(n) + 0.5) * resolution for k, n in zip(origin_key, shape, strict=True)]
    z = _grid_field(P[2], axes)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = _grid_field(P[0], axes) / z
        v = _grid_field(P[1], axes) / z
        # Pixel = round(u*), round(v*): in the image iff -0.5 <= u* < W - 0.5 (same for v*).
        in_img = (z > 1e-6) & (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
    cand = np.flatnonzero(in_img)
    pu, pv = (u[cand] + 0.5).astype(np.int64), (v[cand] + 0.5).astype(np.int64)
    if b == 1:
        valid = valid_depth_mask(depth, max_range_m)
        surface = np.where(valid, depth, max_range_m)
        with np.errstate(invalid="ignore"):
            surface = np.where(np.isfinite(depth) & (depth > max_range_m), max_range_m, surface)
        surface_at = _min_filter3(surface).astype(np.float32).ravel()[pv * w + pu]
    else:
        surface_at = _pooled_surface_at(depth, max_range_m, b, pu, pv)
    miss = cand[z[cand] < surface_at - np.float32(surface_margin_m)]
    miss = miss[~hit_mask[miss]]
    return FrameEvidence(
        hit=np.flatnonzero(hit_mask),
        miss=miss,
        points_used=n_used,
        points_total=n_total,
    )
