"""Voxelized surface completeness (paper, "Experimental Goals and Metrics").

Both clouds are binned on one grid anchored at the origin of the frame they are expressed in: a point
p falls in voxel ``floor(p / resolution)`` (integer keys, per axis). Consequences of that anchoring:

- Shifting both clouds by the same whole number of voxels leaves Comp unchanged.
- A common sub-voxel shift is NOT neutral: it moves the voxel boundaries through both clouds, so the
  two clouds are re-binned and Comp can change either way (points that shared a voxel may split).
- A relative shift between reconstruction and ground truth costs what it moves across a voxel
  boundary: a flat layer lying at height h inside its voxel layer survives a normal shift of
  -h < delta < resolution - h and is lost entirely beyond; a shift within the layer's own plane by less
  than one voxel loses at most the voxels at the patch border. ~0.1 m of registration error is several
  3 cm voxels, which is why completeness in an estimated object frame is much lower.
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


_BITS = 21  # per axis
_OFFSET = 1 << (_BITS - 1)  # keys in [-2^20, 2^20) per axis (+-31 km at 3 cm) pack into one int64
_MASK = (1 << _BITS) - 1


def _floor_keys(points: np.ndarray, resolution: float, name: str) -> np.ndarray:
    return np.floor(_check_points(points, name) / _check_resolution(resolution)).astype(np.int64)


def packable(keys: np.ndarray) -> bool:
    """Whether every integer voxel key row of ``keys`` (N, 3) fits ``pack_keys``."""
    return len(keys) == 0 or bool(np.all((keys >= -_OFFSET) & (keys < _OFFSET)))


def pack_keys(keys: np.ndarray) -> np.ndarray:
    """One int64 code (N,) per integer voxel key row (N, 3), ordered like the rows lexicographically.

    Raises ``InvalidInputError`` for a key outside [-2^20, 2^20) (check with ``packable``)."""
    if not packable(keys):
        raise InvalidInputError(f"voxel keys beyond +-{_OFFSET} voxels per axis cannot be packed")
    k = np.asarray(keys, dtype=np.int64).reshape(-1, 3) + _OFFSET
    return (k[:, 0] << (2 * _BITS)) | (k[:, 1] << _BITS) | k[:, 2]


def unpack_keys(codes: np.ndarray) -> np.ndarray:
    """Integer voxel keys (N, 3) of ``pack_keys`` codes (N,)."""
    c = np.asarray(codes, dtype=np.int64)
    return np.stack([(c >> (2 * _BITS)) & _MASK, (c >> _BITS) & _MASK, c & _MASK], axis=1) - _OFFSET


def voxelize(points: np.ndarray, resolution: float) -> np.ndarray:
    """Unique integer voxel keys (M, 3), sorted lexicographically, of points (N, 3): ``floor(p / res)``."""
    keys = _floor_keys(points, resolution, "points")
    if len(keys) == 0:
        return keys.reshape(0, 3)
    if not packable(keys):  # clouds tens of kilometres from the origin: slower row-wise unique
        return np.unique(keys, axis=0)
    return unpack_keys(np.unique(pack_keys(keys)))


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
    if packable(gt) and packable(rec):
        gt_codes, rec_codes = np.unique(pack_keys(gt)), np.unique(pack_keys(rec))
    else:
        gt_codes, rec_codes = _row_codes(np.unique(gt, axis=0)), _row_codes(np.unique(rec, axis=0))
    common = np.intersect1d(rec_codes, gt_codes, assume_unique=True)
    return 100.0 * len(common) / len(gt_codes)


def _row_codes(keys: np.ndarray) -> np.ndarray:
    """Rows (M, 3) of int64 keys as one opaque 1-D code per row, for set operations."""
    return np.ascontiguousarray(keys).view(np.dtype((np.void, keys.dtype.itemsize * 3))).ravel()
