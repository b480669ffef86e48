"""The simulator's view of an episode: the two ports wrapped, so the episode loop itself never sees a viewer.

``ViewedEstimator`` draws each measurement and remembers the beliefs the loop asked for;
``ViewedPlanner`` draws each depth frame, keeps a mirror of the planner's map (fused with the same frames
and the same beliefs, so it is the map the planner plans on) with its ellipsoid proxy, and draws every
plan: candidates by score, the chosen view, the predictive belief and the Monte Carlo samples the plan
scored against (``PlanResult.samples``: the planner's own, none for a policy that does not score).
After the episode ``log_episode`` adds the true object and completeness over time. With a
``NullViewer`` the wrappers only forward (no mirror is kept).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from estimator.belief import Belief
    from mapping import DepthFrame, MapConfig
    from planner import PlannerConfig, PlanRequest, PlanResult


class ViewedEstimator:
    """An ``EstimatorPort`` that draws measurements and remembers the beliefs it returned."""

    def __init__(self, inner: Any, viewer: Any) -> None:
        self.inner = inner
        self.viewer = viewer
        self.beliefs: dict[float, Belief] = {}

    def start_episode(self, episode_id: str) -> None:
        self.beliefs.clear()
        self.inner.start_episode(episode_id)

    def update(self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: Any = None) -> Belief:
        self.viewer.measurement(xy)
        return self.inner.update(t_s, xy, sigma_m, cov=cov)

    def belief_at(self, t_s: float) -> Belief:
        belief = self.inner.belief_at(t_s)
        self.beliefs[float(t_s)] = belief
        return belief

    def remembered(self, t_s: float) -> Belief:
        """The belief the loop got at ``t_s`` (asked again only if the loop never asked)."""
        b = self.beliefs.get(float(t_s))
        return b if b is not None else self.belief_at(t_s)


class ViewedPlanner:
    """A ``PlannerPort`` that draws frames and plans; the mirror map exists only when the view is on."""

    def __init__(
        self,
        inner: Any,
        viewer: Any,
        estimator: ViewedEstimator,
        map_config: MapConfig,
        planner_config: PlannerConfig,
        image_size_wh: tuple[int, int],
    ) -> None:
        self.inner = inner
        self.viewer = viewer
        self.estimator = estimator
        self.map_config = map_config
        self.planner_config = planner_config
        self.size_wh = image_size_wh
        self._mirror: Any = None
        self._proxy: Any = None
        self._K: np.ndarray = np.eye(3)

    def start_episode(self, episode_id: str) -> None:
        self.inner.start_episode(episode_id)
        if self.viewer.enabled:
            from planner import EllipsoidProxy, PlanningSession

            self._mirror = PlanningSession(self.map_config, self.planner_config)
            self._proxy = EllipsoidProxy.from_config(self.planner_config)

    def integrate(self, frame: DepthFrame) -> Any:
        outcome = self.inner.integrate(frame)
        if self._mirror is None:
            return outcome
        from planner.proxy import VoxelSets

        v = self.viewer
        self._K = np.asarray(frame.K, dtype=float)
        v.step(frame.seq, frame.t_s)
        v.camera(frame)
        belief = self.estimator.remembered(frame.t_s)
        v.belief("current", belief)
        self._mirror.integrate_frame(frame, belief)
        v.voxel_map(self._mirror.fusion_pose(belief), self._mirror.voxel_map)
        v.proxy(self._proxy.fit(VoxelSets.from_map(self._mirror.voxel_map)))
        return outcome

    def plan(self, request: PlanRequest) -> PlanResult:
        result = self.inner.plan(request)
        if self._mirror is not None:
            v = self.viewer
            v.step(request.iteration, request.t_exec_s)
            predicted = self.estimator.belief_at(request.t_exec_s)
            v.belief("predicted", predicted, result.samples[:, :2])
            v.plan(result, self._K, self.size_wh)
        return result


def log_episode(viewer: Any, result: Any, points_obj: np.ndarray | None) -> None:
    """The true object and completeness (true and estimated frame) at every iteration of an episode."""
    if not viewer.enabled:
        return
    from mapping.geometry import planar_T

    for i, it in enumerate(result.iterations):
        viewer.step(int(it["iteration"]), float(it["t_s"]))
        x, y, _, _, yaw = it["object_state"]
        viewer.truth(planar_T(x, y, yaw), points_obj if i == 0 else None)
        viewer.scalar("completeness", it["completeness"])
        viewer.scalar("completeness_estimated", it["completeness_estimated"])
