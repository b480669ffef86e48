"""A planning session: the object-centric voxel map plus the planner, as one stateful unit.

Both the in-process simulator port and the Zenoh planner node hold one ``PlanningSession`` per episode,
so the same frames, beliefs and requests in the same order give bit-identical plans on either side.
Depth is fused in the object frame ESTIMATED from the belief at the frame's time (the true object pose
is never available to the planner): T_obj_cam = inv(object_pose(belief)) @ T_world_cam.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from estimator.belief import Belief
from mapping.errors import MappingError
from mapping.geometry import check_rigid, invert_T
from mapping.registration_types import RegistrationMode
from planner.config import PlannerConfig
from planner.errors import InvalidInputError
from planner.map_frame import FusionOutcome, MapFrameTracker
from planner.planner import Planner, PlanResult, object_pose
from planner.request import PlanRequest

if TYPE_CHECKING:
    from mapping import MapConfig, VoxelMap
    from mapping.frame import DepthFrame
    from mapping.registration import RegistrationConfig


class PlanningSession:
    """Voxel map (``mapping.VoxelMap.from_config(map_config)``) + ``Planner(planner_config)``.

    ``registration`` with ``mode == "on"`` registers every frame to the map before fusing it
    (``planner.map_frame``); otherwise frames are fused at the belief's object pose, as before."""

    def __init__(
        self,
        map_config: MapConfig,
        planner_config: PlannerConfig | None = None,
        registration: RegistrationConfig | None = None,
    ) -> None:
        from mapping import VoxelMap

        self.map_config = map_config
        self.planner = Planner(planner_config)
        self.voxel_map: VoxelMap = VoxelMap.from_config(map_config)
        on = RegistrationMode.of(registration) is RegistrationMode.ON
        self.tracker = MapFrameTracker(self.voxel_map, registration) if on and registration else None

    @property
    def config(self) -> PlannerConfig:
        return self.planner.config

    def reset(self) -> None:
        """Empty the map and forget the planner's warm-start state (a new episode)."""
        self.voxel_map.reset()
        self.planner.reset()
        if self.tracker is not None:
            self.tracker.reset()

    def fusion_pose(self, belief: Belief) -> np.ndarray:
        """``T_world_obj`` (4, 4) used to fuse a frame taken at the time of ``belief``."""
        if not isinstance(belief, Belief):
            raise InvalidInputError(f"expected an estimator Belief, got {type(belief).__name__}")
        return object_pose(belief.with_min_speed(self.config.min_speed_mps))

    def integrate(self, depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, belief: Belief) -> Any:
        """Fuse one depth image (H, W) with intrinsics K (3, 3) taken from ``T_world_cam`` (4, 4);
        returns the map's ``IntegrateStats``. A frame the map rejects raises ``InvalidInputError`` (the
        map's one-line reason) and leaves the map unchanged (the map validates before it writes)."""
        return self.fuse(depth, K, T_world_cam, belief).stats

    def fuse(
        self, depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, belief: Belief
    ) -> FusionOutcome:
        """``integrate`` with the whole outcome: the pose the frame was fused at and, with registration
        on, the registration (its accepted pose is a measurement for the estimator's ``update_pose``)."""
        try:
            T_world_cam = check_rigid(T_world_cam, "T_world_cam")
            if self.tracker is None:
                T_world_obj = self.fusion_pose(belief)
                stats = self.voxel_map.integrate(depth, K, invert_T(T_world_obj) @ T_world_cam)
                return FusionOutcome(stats=stats, T_world_map=T_world_obj)
            b = self._with_threshold(belief)
            return self.tracker.fuse(
                depth, K, T_world_cam, b.map_pose(), b.map_pose_cov(), anchor_prior=not b.pose_tracking
            )
        except MappingError as exc:
            raise InvalidInputError(str(exc)) from None

    def _with_threshold(self, belief: Belief) -> Belief:
        if not isinstance(belief, Belief):
            raise InvalidInputError(f"expected an estimator Belief, got {type(belief).__name__}")
        return belief.with_min_speed(self.config.min_speed_mps)

    def integrate_frame(self, frame: DepthFrame, belief: Belief) -> Any:
        """``integrate`` of a ``mapping.DepthFrame`` (taken at the time of ``belief``)."""
        return self.integrate(frame.depth_m, frame.K, frame.T_world_cam, belief)

    def plan(self, request: PlanRequest, current: Belief, predicted: Belief) -> PlanResult:
        """The viewpoint for ``request`` on this session's map; ``current`` is the belief at
        ``request.t_s``, ``predicted`` the belief at ``request.t_exec_s``."""
        if not isinstance(request, PlanRequest):
            raise InvalidInputError(f"expected a planner.PlanRequest, got {type(request).__name__}")
        return self.planner.plan(
            self.voxel_map,
            current,
            predicted,
            request.robot_pose,
            request.limits,
            request.dt_s,
            rng_seed=request.rng_seed,
            policy=request.policy,
        )
