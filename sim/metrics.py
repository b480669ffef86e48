"""Accumulated reconstruction as revealed voxels, and completeness against a ground truth (paper Comp(k)).

Points are binned exactly as ``mapping.voxelize`` does (``floor(p / resolution)`` in the frame they are
given in), so a voxel's centre falls in its own voxel and ``mapping.completeness`` of the centres
equals ``mapping.completeness`` of all the raw points. Keeping one entry per voxel (with the iteration
that first revealed it) keeps episodes small enough to ship between processes and to write as PLY.
"""

from __future__ import annotations

import numpy as np

from mapping import completeness, voxelize
from mapping.metrics import pack_keys, unpack_keys


def voxel_centers(points: np.ndarray, resolution: float) -> np.ndarray:
    """Centres (M, 3) of the unique voxels occupied by ``points`` (N, 3)."""
    return (voxelize(points, resolution) + 0.5) * resolution


class RevealedVoxels:
    """Union of the voxels seen so far, each tagged with the iteration that revealed it first."""

    def __init__(self, resolution: float) -> None:
        self.resolution = float(resolution)
        self._codes = np.zeros(0, dtype=np.int64)
        self._iteration = np.zeros(0, dtype=np.int64)

    def add(self, points: np.ndarray, iteration: int) -> int:
        """Add points (N, 3); return how many new voxels they revealed."""
        if len(points) == 0:
            return 0
        codes = pack_keys(voxelize(points, self.resolution))
        new = np.setdiff1d(codes, self._codes, assume_unique=True)
        merged = np.concatenate([self._codes, new])
        order = np.argsort(merged, kind="stable")
        self._codes = merged[order]
        self._iteration = np.concatenate([self._iteration, np.full(len(new), iteration, dtype=np.int64)])[
            order
        ]
        return len(new)

    def __len__(self) -> int:
        return len(self._codes)

    def centers(self) -> np.ndarray:
        """Voxel centres (M, 3) float64, sorted by voxel key."""
        return (unpack_keys(self._codes) + 0.5) * self.resolution

    def iterations(self) -> np.ndarray:
        """Revealing iteration (M,) of each voxel of ``centers()``."""
        return self._iteration.copy()

    def completeness(self, gt_points: np.ndarray) -> float:
        """Comp in percent against ground-truth points (G, 3) in the same frame (``mapping.completeness``)."""
        if len(self._codes) == 0:
            return 0.0
        return completeness(self.centers(), gt_points, self.resolution)


class FirstReturns:
    """The first depth return that fell in each cell of a fine grid (``voxel_m``, e.g. 5 mm).

    The shape metrics read this cloud: its points are real returns (no binning error, unlike voxel
    centres), at most one per cell, so its size is bounded by the observed surface area over voxel_m²
    (~60 000 points for a 0.9 m bunny at 5 mm). Within one frame the first return of a cell is the
    one with the lowest index, so the cloud is deterministic. Returns beyond the packable key range
    (kilometres away) are dropped."""

    def __init__(self, voxel_m: float) -> None:
        self.voxel_m = float(voxel_m)
        self._codes = np.zeros(0, dtype=np.int64)
        self._points = np.zeros((0, 3))

    def add(self, points: np.ndarray) -> int:
        """Add points (N, 3); return how many new cells they filled."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        keys = np.floor(p / self.voxel_m).astype(np.int64)
        ok = np.all(np.abs(keys) < (1 << 19), axis=1)
        if not np.all(ok):
            p, keys = p[ok], keys[ok]
        if len(p) == 0:
            return 0
        codes, first = np.unique(pack_keys(keys), return_index=True)
        new = ~np.isin(codes, self._codes, assume_unique=True)
        merged = np.concatenate([self._codes, codes[new]])
        order = np.argsort(merged, kind="stable")
        self._codes = merged[order]
        self._points = np.concatenate([self._points, p[first[new]]])[order]
        return int(np.count_nonzero(new))

    def __len__(self) -> int:
        return len(self._codes)

    def points(self) -> np.ndarray:
        """The kept returns (M, 3) float64, sorted by cell key."""
        return self._points.copy()
