"""Voxelized surface completeness (paper, "Experimental Goals and Metrics"; design.md §4).

Both clouds are binned on one grid anchored at the origin of the frame they are expressed in: a point
p falls in voxel ``floor(p / resolution)`` (integer keys, per axis). Consequences of that anchoring:

- Shifting both clouds by the same whole number of voxels leaves Comp unchanged.
- A common sub-voxel shift is NOT neutral: it moves the voxel boundaries through both clouds, so the
  two clouds are re-binned and Comp can change either way (points that shared a voxel may split).
- A relative shift between reconstruction and ground truth costs what it moves across a voxel
  boundary: a flat layer lying at height h inside its voxel layer survives a normal shift of
  -h < delta < resolution - h and is lost entirely beyond; a shift within the layer's own plane by less
  than one voxel loses at most the voxels at the patch border. ~0.1 m of registration error is several
  3 cm voxels, which is why completeness in an estimated object frame is much lower (pitfalls.md).
"""

from __future__ import annotations

import math

import numpy as np

from mapping.errors import InvalidInputError


def _check_points(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"{name} must be an (M, 3) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InvalidInputError(f"{name} has non-finite values")
    return p


def _check_resolution(resolution: float) -> float:
    r = float(resolution)
    if not (math.isfinite(r) and r > 0.0):
        raise InvalidInputError(f"resolution must be positive and finite, got {resolution}")
    return r


_BITS = 21  # per axis: packed keys span up to 2^21 voxels (63 km at 3 cm) per axis


def _floor_keys(points: np.ndarray, resolution: float, name: str) -> np.ndarray:
    return np.floor(_check_points(points, name) / _check_resolution(resolution)).astype(np.int64)


def _pack(keys: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """One int64 code (N,) per key row (N, 3), ordered like the rows lexicographically."""
    k = keys - lo
    return (k[:, 0] << (2 * _BITS)) | (k[:, 1] << _BITS) | k[:, 2]


def _packable(*key_sets: np.ndarray) -> tuple[bool, np.ndarray]:
    rows = [k for k in key_sets if len(k)]
    if not rows:
        return True, np.zeros(3, dtype=np.int64)
    lo = np.min([k.min(axis=0) for k in rows], axis=0)
    hi = np.max([k.max(axis=0) for k in rows], axis=0)
    return bool(np.all(hi - lo < (1 << _BITS))), lo


def voxelize(points: np.ndarray, resolution: float) -> np.ndarray:
    """Unique integer voxel keys (M, 3), sorted lexicographically, of points (N, 3): ``floor(p / res)``."""
    keys = _floor_keys(points, resolution, "points")
    if len(keys) == 0:
        return keys.reshape(0, 3)
    ok, lo = _packable(keys)
    if not ok:  # clouds kilometres across: slower row-wise unique
        return np.unique(keys, axis=0)
    codes = np.unique(_pack(keys, lo))
    mask = (1 << _BITS) - 1
    return np.column_stack((codes >> (2 * _BITS), (codes >> _BITS) & mask, codes & mask)) + lo


def completeness(points_obj: np.ndarray, gt_points_obj: np.ndarray, resolution: float) -> float:
    """Comp = 100 |V_rec ∩ V_gt| / |V_gt| in percent, both clouds (M, 3) and (G, 3) in one frame.

    An empty reconstruction scores 0; an empty ground truth raises ``InvalidInputError``.
    """
    gt = _floor_keys(gt_points_obj, resolution, "gt_points_obj")
    rec = _floor_keys(points_obj, resolution, "points_obj")
    if len(gt) == 0:
        raise InvalidInputError("ground-truth cloud is empty: completeness is undefined")
    if len(rec) == 0:
        return 0.0
    ok, lo = _packable(gt, rec)
    if ok:
        gt_codes, rec_codes = np.unique(_pack(gt, lo)), np.unique(_pack(rec, lo))
    else:
        gt_codes, rec_codes = _row_codes(np.unique(gt, axis=0)), _row_codes(np.unique(rec, axis=0))
    common = np.intersect1d(rec_codes, gt_codes, assume_unique=True)
    return 100.0 * len(common) / len(gt_codes)


def _row_codes(keys: np.ndarray) -> np.ndarray:
    """Rows (M, 3) of int64 keys as one opaque 1-D code per row, for set operations."""
    return np.ascontiguousarray(keys).view(np.dtype((np.void, keys.dtype.itemsize * 3))).ravel()
