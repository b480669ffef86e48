"""Aligned completeness: the reconstruction rigidly aligned to the ground truth before it is scored.

Reconstruction benchmarks score a map after aligning it to the reference, so the number measures how
consistent the map is, apart from where it sits. Here the alignment is planar (x, y, yaw: the object
stays upright on the ground), by point-to-plane ICP (``mapping.planar_icp``) of the reconstruction's
voxel centres onto the ground-truth voxel centres, started from several yaws because an estimated
heading can be tens of degrees off: a coarse fit on a subsample from each start, the full fit from the
start with the highest mean Tukey weight. If that scores below the unaligned placement, the unaligned
value is kept, so the aligned value is never below the estimated-frame one.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from mapping import completeness
from mapping.geometry import invert_T, planar_T, transform_points, yaw_of
from mapping.planar_icp import align_planar, estimate_normals

#: Yaw starts (degrees) of the alignment search.
START_YAWS_DEG = (0.0, 45.0, -45.0, 90.0, -90.0, 180.0)


class GroundTruthAligner:
    """Aligns reconstructions (object-frame voxel centres) to one ground-truth cloud (G, 3)."""

    def __init__(self, gt_centers: np.ndarray, resolution: float) -> None:
        self.gt = np.asarray(gt_centers, dtype=float)
        self.resolution = float(resolution)
        self.normals = estimate_normals(self.gt, 2.7 * self.resolution)
        self.tree = cKDTree(self.gt)

    def aligned(self, points: np.ndarray, score_points: np.ndarray | None = None) -> tuple[float, np.ndarray]:
        """(completeness in percent, pose (3,) = the planar transform applied to the points, x y yaw).

        The transform is fitted to ``points``; completeness is of ``score_points`` (default: the same
        points) under it, e.g. a finer sampling of the same surface, which a turned grid of voxel
        centres would under-count."""
        if len(points) == 0:
            return 0.0, np.zeros(3)
        scored_cloud = points if score_points is None else np.asarray(score_points, dtype=float)
        identity = completeness(scored_cloud, self.gt, self.resolution)
        centre = points[:, :2].mean(axis=0)
        coarse = points[:: max(1, len(points) // 400)]
        # Coarse search over the yaw starts on a subsample, then the full fit from the best start.
        scored = []
        for yaw_deg in START_YAWS_DEG:
            yaw = math.radians(yaw_deg)
            # A start that turns the points about their own centroid: R(-yaw) (p - t), t = m - R(yaw) m.
            c, s = math.cos(yaw), math.sin(yaw)
            shift = centre - np.array([c * centre[0] - s * centre[1], s * centre[0] + c * centre[1]])
            start = np.array([shift[0], shift[1], yaw])
            fit = align_planar(
                coarse,
                self.gt,
                self.normals,
                start,
                tree=self.tree,
                max_iterations=3,
                max_correspondence_m=(0.2, 0.1),
            )
            scored.append((fit.score, -abs(yaw_deg), fit.pose))
        start = max(scored, key=lambda f: (f[0], f[1]))[2]
        fit = align_planar(points, self.gt, self.normals, start, tree=self.tree, max_iterations=6)
        T_gt_est = invert_T(planar_T(*fit.pose))
        comp = completeness(transform_points(T_gt_est, scored_cloud), self.gt, self.resolution)
        if comp <= identity:
            return identity, np.zeros(3)
        return comp, np.array([T_gt_est[0, 3], T_gt_est[1, 3], yaw_of(T_gt_est)])
