"""In-process implementations of the episode ports (``sim.ports``): direct calls into the cores.

``LocalEstimator`` wraps one ``estimator`` smoother per episode. ``LocalPlanner`` wraps one
``planner.PlanningSession`` per episode and asks a belief source for the object frame at a frame's time
(fusion) and for the current and one-step predictive beliefs (planning), exactly what the Zenoh planner
node obtains from the estimator's belief topic and queryable.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from estimator import Belief, Smoother, SmootherConfig, make_smoother
from mapping.voxel_map import MapConfig
from planner.config import PlannerConfig
from sim.errors import SimError
from sim.ports import DepthFrame, PlanRequest

if TYPE_CHECKING:
    from planner.planner import PlanResult
    from planner.session import PlanningSession


class LocalEstimator:
    """EstimatorPort over an in-process smoother."""

    def __init__(self, config: SmootherConfig) -> None:
        self.config = config
        self._smoother: Smoother | None = None

    def start_episode(self, episode_id: str) -> None:
        self._smoother = make_smoother(self.config)

    def _active(self) -> Smoother:
        if self._smoother is None:
            raise SimError("LocalEstimator: call start_episode first")
        return self._smoother

    def update(
        self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: np.ndarray | None = None
    ) -> Belief:
        return self._active().update(t_s, xy, sigma_m, cov=cov)

    def belief_at(self, t_s: float) -> Belief:
        return self._active().predict(t_s)


class LocalPlanner:
    """PlannerPort over an in-process ``PlanningSession``; ``beliefs(t_s)`` gives the belief at t_s."""

    def __init__(
        self, map_config: MapConfig, planner_config: PlannerConfig, beliefs: Callable[[float], Belief]
    ) -> None:
        self.map_config = map_config
        self.planner_config = planner_config
        self._beliefs = beliefs
        self._session: PlanningSession | None = None

    def start_episode(self, episode_id: str) -> None:
        from planner.session import PlanningSession

        self._session = PlanningSession(self.map_config, self.planner_config)

    def _active(self) -> PlanningSession:
        if self._session is None:
            raise SimError("LocalPlanner: call start_episode first")
        return self._session

    def integrate(self, frame: DepthFrame) -> None:
        self._active().integrate_frame(frame, self._beliefs(frame.t_s))

    def plan(self, request: PlanRequest) -> PlanResult:
        current = self._beliefs(request.t_s)
        return self._active().plan(request, current, self._beliefs(request.t_exec_s))


def local_ports(
    estimator_config: SmootherConfig, map_config: MapConfig, planner_config: PlannerConfig
) -> tuple[LocalEstimator, LocalPlanner]:
    """A connected pair of in-process ports (the planner reads beliefs from the estimator)."""
    est = LocalEstimator(estimator_config)
    return est, LocalPlanner(map_config, planner_config, est.belief_at)
