"""The map's occupied surface at sub-voxel accuracy, for scan-to-map registration.

A voxel centre can sit up to half a voxel (1.5 cm at 3 cm) off the surface that made it occupied, and
registering against centres biases the pose by several millimetres. ``MapSurface`` keeps, per voxel of
the map's lattice, the running mean of the fused points that fell in it; the target surface is that
mean for every voxel the map currently labels OCCUPIED (free-space carving still decides which voxels
count). It costs two float arrays over the grid and one ``bincount`` per frame.
"""

from __future__ import annotations

import math

import numpy as np

from mapping.errors import InvalidInputError
from mapping.voxel_map import Label, VoxelMap

_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

#: A voxel needs this many points for its own scatter to give a normal.
MIN_POINTS_FOR_NORMAL = 5


class MapSurface:
    """Per-voxel mean of the fused points of ``voxel_map`` (same lattice, map frame)."""

    def __init__(self, voxel_map: VoxelMap) -> None:
        self.voxel_map = voxel_map
        self.reset()

    def reset(self) -> None:
        """Forget every point (call with the map's own reset)."""
        n = math.prod(self.voxel_map.shape)
        self._sums = np.zeros((n, 3))
        self._outer = np.zeros((n, 6))  # sums of xx, xy, xz, yy, yz, zz
        self._counts = np.zeros(n, dtype=np.int64)

    def add(self, points_map: np.ndarray) -> int:
        """Accumulate map-frame points (N, 3) of a fused frame; returns how many fell in the grid above
        the ground (``z_min``), the others are ignored as the map ignores them."""
        p = np.asarray(points_map, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InvalidInputError(f"points_map must be (N, 3), got shape {p.shape}")
        p = p[np.all(np.isfinite(p), axis=1) & (p[:, 2] >= self.voxel_map.config.z_min)]
        idx = self.voxel_map.point_to_index(p)
        ok = self.voxel_map.in_bounds(idx)
        p, idx = p[ok], idx[ok]
        if len(p) == 0:
            return 0
        _, ny, nz = self.voxel_map.shape
        flat = (idx[:, 0] * ny + idx[:, 1]) * nz + idx[:, 2]
        n = len(self._counts)
        self._counts += np.bincount(flat, minlength=n)
        # Moments about the voxel centre keep the scatter well conditioned in float64.
        d = p - self.voxel_map.index_to_center(idx)
        for i in range(3):
            self._sums[:, i] += np.bincount(flat, weights=d[:, i], minlength=n)
        for j, (a, b) in enumerate(_PAIRS):
            self._outer[:, j] += np.bincount(flat, weights=d[:, a] * d[:, b], minlength=n)
        return len(p)

    def points(self) -> np.ndarray:
        """Surface points (M, 3), map frame: see ``points_and_normals``."""
        return self.points_and_normals()[0]

    def points_and_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """Surface points (M, 3) and unit normals (M, 3), map frame, one per OCCUPIED voxel: the mean of
        the voxel's points and the least-variance axis of their scatter. A voxel with fewer than
        ``MIN_POINTS_FOR_NORMAL`` points gets the zero normal (registration ignores it); one with none
        (a map fused before this surface was attached) is represented by its centre."""
        labels = self.voxel_map.labels.ravel()
        occ = np.flatnonzero(labels == Label.OCCUPIED)
        cnt = self._counts[occ].astype(float)
        ijk = np.column_stack(np.unravel_index(occ, self.voxel_map.shape))
        safe = np.maximum(cnt, 1.0)[:, None]
        mean_d = self._sums[occ] / safe
        out = self.voxel_map.index_to_center(ijk) + mean_d
        m = self._outer[occ] / safe
        cov = np.empty((len(occ), 3, 3))
        for j, (a, b) in enumerate(_PAIRS):
            cov[:, a, b] = cov[:, b, a] = m[:, j] - mean_d[:, a] * mean_d[:, b]
        normals = np.zeros((len(occ), 3))
        ok = cnt >= MIN_POINTS_FOR_NORMAL
        if np.any(ok):
            normals[ok] = np.linalg.eigh(cov[ok])[1][:, :, 0]
        return out, normals
