"""The reconstruction a robot keeps, scored where the robot believes the object is.

Two clouds of the same depth returns:

- with registration off, each frame's points are placed in the **estimated object frame** of their
  time, exactly as the planner fuses them; completeness there is the estimated-frame value;
- with registration on, the points join the reconstruction in the **map frame** at the pose the frame
  was fused at (frames the planner did not fuse are left out), and the whole reconstruction is placed
  in the estimated object frame through the estimator's current anchor estimate.

Completeness bins points on the ground truth's grid, so a reconstruction kept as coarse voxel
centres and then turned (the map frame's yaw against the object frame, or an alignment) loses
ground-truth voxels to the rotated grid alone: a map consistent to the millimetre, turned by 22°,
scored 14 points below the same map binned from its raw points. The points are therefore also kept
at a quarter of the resolution (``FINE``), and every transformed score bins those. The untransformed
estimated-frame score of registration off bins the raw points, as it always did.

With ``shape_voxel_m`` the same returns are also kept one per fine cell (``sim.metrics.FirstReturns``)
for the shape metrics (``sim.shape_episode``), placed like the rest; the completeness is unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from mapping import completeness
from mapping.geometry import invert_T, planar_T, transform_points
from sim.alignment import GroundTruthAligner
from sim.metrics import FirstReturns, RevealedVoxels

#: Subdivision of the stored points' grid: a stored point is within 0.43 * resolution / FINE of a return.
FINE = 4


class EstimatedReconstruction:
    """Accumulates one episode's estimated-frame reconstruction; see the module docstring."""

    def __init__(self, resolution: float, registering: bool, shape_voxel_m: float | None = None) -> None:
        self.resolution = float(resolution)
        self.registering = registering
        self.coarse = RevealedVoxels(resolution)
        self.fine = RevealedVoxels(resolution / FINE)
        self.shape = FirstReturns(shape_voxel_m) if shape_voxel_m else None
        self._T_obj_store = np.eye(4)  # the stored frame (object or map) in the estimated object frame
        self._T_gt_obj = np.eye(4)  # the last alignment (estimated object frame -> ground truth)

    def add_frame(
        self,
        k: int,
        T_world_cam: np.ndarray,
        points_cam: np.ndarray,
        belief: Any,
        outcome: Any,
        object_pose: Callable[[Any], np.ndarray],
        belief_after: Callable[[], Any],
    ) -> np.ndarray:
        """Add frame ``k``'s points (camera frame); returns the estimated ``T_world_obj`` (4, 4).

        ``belief`` is the one the frame was fused with; ``outcome`` the planner's fusion outcome (None
        when a remote planner's outcome did not arrive in time: taken as fused at the predicted map
        pose); ``belief_after()`` the
        belief after this frame's measurements (registration on only)."""
        if not self.registering:
            T_world_obj = np.asarray(object_pose(belief), dtype=float)
            self._add(transform_points(invert_T(T_world_obj) @ T_world_cam, points_cam), k)
            return T_world_obj
        if outcome is not None:
            T_world_map = np.asarray(outcome.T_world_map, dtype=float)
        else:
            T_world_map = planar_T(*(float(v) for v in belief.map_pose()))
        if outcome is None or outcome.fused:  # a frame the planner did not fuse is not in the map
            self._add(transform_points(invert_T(T_world_map) @ T_world_cam, points_cam), k)
        after = belief_after()
        T_world_obj = planar_T(*(float(v) for v in after.object_pose()))
        self._T_obj_store = invert_T(T_world_obj) @ planar_T(*(float(v) for v in after.map_pose()))
        return T_world_obj

    def _add(self, points: np.ndarray, k: int) -> None:
        self.coarse.add(points, k)
        self.fine.add(points, k)
        if self.shape is not None:
            self.shape.add(points)

    def completeness(self, gt: np.ndarray) -> float:
        """Completeness (%) in the estimated object frame."""
        if not self.registering:
            return self.coarse.completeness(gt)  # the raw points' bins, untransformed
        pts = transform_points(self._T_obj_store, self.fine.centers())
        return completeness(pts, gt, self.resolution) if len(pts) else 0.0

    def aligned(self, aligner: GroundTruthAligner) -> float:
        """Completeness (%) after planar alignment to the ground truth (fit on the voxel centres,
        scored on the fine points)."""
        fit = transform_points(self._T_obj_store, self.coarse.centers())
        score = transform_points(self._T_obj_store, self.fine.centers())
        comp, pose = aligner.aligned(fit, score)
        self._T_gt_obj = planar_T(*(float(v) for v in pose))
        return comp

    def shape_points(self, aligned: bool = False) -> np.ndarray:
        """The fine returns (M, 3) in the estimated object frame, or (``aligned``) moved by the last
        ``aligned`` call's transform; empty without ``shape_voxel_m``."""
        if self.shape is None:
            return np.zeros((0, 3))
        T = self._T_gt_obj @ self._T_obj_store if aligned else self._T_obj_store
        return transform_points(T, self.shape.points())
