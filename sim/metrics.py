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
