"""In-process implementations of the episode ports (``sim.ports``): direct calls into the cores.

``LocalEstimator`` wraps one ``estimator`` smoother per episode. ``LocalPlanner`` wraps one
``planner.PlanningSession`` per episode and asks a belief source for the object frame at a frame's time
(fusion) and for the current and one-step predictive beliefs (planning), exactly what the Zenoh planner
node obtains from the estimator's belief topic and queryable.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from estimator import Belief, Smoother, SmootherConfig, make_smoother
from estimator.errors import EstimatorError
from mapping.registration import RegistrationConfig
from mapping.voxel_map import MapConfig
from planner.config import PlannerConfig
from sim.errors import SimError
from sim.ports import DepthFrame, PlanRequest

if TYPE_CHECKING:
    from planner.map_frame import FusionOutcome
    from planner.planner import PlanResult
    from planner.session import PlanningSession

log = logging.getLogger(__name__)

#: Where an accepted registration goes: ``update_pose(t_s, pose (3,), cov (3, 3))``.
PoseSink = Callable[[float, np.ndarray, np.ndarray], Any]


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

    def update_pose(self, t_s: float, pose_xyyaw: np.ndarray, cov3: np.ndarray) -> Belief:
        return self._active().update_pose(t_s, pose_xyyaw, cov3)

    def belief_at(self, t_s: float) -> Belief:
        return self._active().predict(t_s)


class LocalPlanner:
    """PlannerPort over an in-process ``PlanningSession``; ``beliefs(t_s)`` gives the belief at t_s.

    With registration on, every accepted registration goes to ``pose_sink`` (the estimator's
    ``update_pose``), as the planner service publishes it on the pose key; a pose the estimator refuses
    is counted in ``pose_rejected`` by reason and changes nothing else."""

    def __init__(
        self,
        map_config: MapConfig,
        planner_config: PlannerConfig,
        beliefs: Callable[[float], Belief],
        registration: RegistrationConfig | None = None,
        pose_sink: PoseSink | None = None,
    ) -> None:
        self.map_config = map_config
        self.planner_config = planner_config
        self.registration = registration
        self._beliefs = beliefs
        self._pose_sink = pose_sink
        self._session: PlanningSession | None = None
        self.pose_rejected: dict[str, int] = {}

    def start_episode(self, episode_id: str) -> None:
        from planner.session import PlanningSession

        self._session = PlanningSession(self.map_config, self.planner_config, self.registration)
        self.pose_rejected = {}

    def _active(self) -> PlanningSession:
        if self._session is None:
            raise SimError("LocalPlanner: call start_episode first")
        return self._session

    def integrate(self, frame: DepthFrame) -> FusionOutcome:
        out = self._active().fuse(frame.depth_m, frame.K, frame.T_world_cam, self._beliefs(frame.t_s))
        meas = out.pose_measurement
        if meas is not None and self._pose_sink is not None:
            try:
                self._pose_sink(frame.t_s, *meas)
            except EstimatorError as exc:
                reason = str(getattr(exc, "reason", "") or type(exc).__name__)
                self.pose_rejected[reason] = self.pose_rejected.get(reason, 0) + 1
                log.info("registration at t=%.3f not fused by the estimator: %s", frame.t_s, exc)
        return out

    def plan(self, request: PlanRequest) -> PlanResult:
        current = self._beliefs(request.t_s)
        return self._active().plan(request, current, self._beliefs(request.t_exec_s))


def local_ports(
    estimator_config: SmootherConfig,
    map_config: MapConfig,
    planner_config: PlannerConfig,
    registration: RegistrationConfig | None = None,
) -> tuple[LocalEstimator, LocalPlanner]:
    """A connected pair of in-process ports (the planner reads beliefs from the estimator and, with
    registration on, sends it every accepted registration)."""
    est = LocalEstimator(estimator_config)
    on = registration is not None and registration.mode == "on"
    sink = est.update_pose if on else None
    return est, LocalPlanner(map_config, planner_config, est.belief_at, registration, sink)
