"""In-process implementations of the episode ports (``sim.ports``): direct calls into the cores.

``LocalEstimator`` wraps one ``estimator.track.Track`` per episode: every fix passes the same checks as
in the estimator service (duplicate, noise floor, time jump, chi-square gate, restart rule) before it
reaches the smoother; a refused one is counted in ``rejected`` by reason and changes nothing. The
service's wire-only limits (coordinates and ROS stamps a message can carry) do not apply here.

``LocalPlanner`` wraps one
``planner.PlanningSession`` per episode and asks a belief source for the object frame at a frame's time
(fusion) and for the current and one-step predictive beliefs (planning), exactly what the Zenoh planner
node obtains from the estimator's belief topic and queryable.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from estimator import Belief, Smoother, SmootherConfig
from estimator.errors import EstimatorError, NotInitializedError
from estimator.track import Track, TrackPolicy
from mapping.registration import RegistrationConfig, RegistrationMode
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
    """EstimatorPort over an in-process track (checks, then the smoother)."""

    def __init__(self, config: SmootherConfig, policy: TrackPolicy | None = None) -> None:
        self.config = config
        self.policy = TrackPolicy() if policy is None else policy
        self._track: Track | None = None
        self.rejected: dict[str, int] = {}

    def start_episode(self, episode_id: str) -> None:
        self._track = Track(self.config, self.policy)
        self.rejected = {}

    def _active(self) -> Track:
        if self._track is None:
            raise SimError("LocalEstimator: call start_episode first")
        return self._track

    def _smoother(self) -> Smoother:
        smoother = self._active().smoother
        if smoother is None:
            raise NotInitializedError("no position fix accepted yet")
        return smoother

    def update(
        self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: np.ndarray | None = None
    ) -> Belief:
        """The belief after the fix; after a refused one (counted, logged) the latest belief unchanged."""
        track = self._active()
        try:
            outcome = track.offer(track.stamped(t_s, xy, sigma_m, cov))
        except EstimatorError as exc:  # the fix itself is malformed
            outcome = None
            reason, message = str(exc.reason), str(exc)
        if outcome is not None and outcome.belief is not None:
            return outcome.belief
        if outcome is not None:
            reason, message = outcome.verdict.reason, outcome.verdict.message
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        log.info("fix at t=%r refused by the estimator checks (%s): %s", t_s, reason, message)
        latest = self._smoother().latest
        assert latest is not None  # a smoother exists only after its first accepted fix
        return latest

    def update_pose(self, t_s: float, pose_xyyaw: np.ndarray, cov3: np.ndarray) -> Belief:
        return self._smoother().update_pose(t_s, pose_xyyaw, cov3)

    def belief_at(self, t_s: float) -> Belief:
        return self._smoother().predict(t_s)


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
    on = RegistrationMode.of(registration) is RegistrationMode.ON
    sink = est.update_pose if on else None
    return est, LocalPlanner(map_config, planner_config, est.belief_at, registration, sink)
