"""The planner service's depth registrations on ``{prefix}/v1/target/{id}/pose`` and each frame's fusion
outcome on ``{prefix}/v1/robot/{id}/fusion`` (a stage of ``PlannerNode``).

With ``[registration] mode = "on"`` every frame is registered to its robot's map before it is fused
(``PlanningSession.fuse``); each accepted registration is published on the pose key of the robot's
target, JSON, with the robot's own ``seq`` and ``source`` = the planner's id. The estimator answers
``belief/at`` before it applies queued measurements, so the next ``belief/at`` for that target waits
until the belief stream names the pose (``measurement = ("pose", t, seq)``) or ``pose_wait_s`` is
over (counted as ``pose.unconfirmed``): the belief it gets has the pose in it, as in-process.

Every handled frame gets one fusion outcome (``bridge.wire.fusion``), published when it is final: at
once without a pose, else when the pose is confirmed or its wait is over (``pose_status``), so a sender
that waits for it finds the estimator's belief already holding the pose.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from bridge.nodes.counters import Counters
    from bridge.nodes.planner_state import Link, RobotState
    from bridge.wire.fusion import FusionMsg, PoseStatus
    from bridge.wire.keys import Keys
    from planner.map_frame import FusionOutcome

log = logging.getLogger("bridge.nodes.planner")

#: what publishes a held fusion outcome once its pose is final (confirmed or unconfirmed)
Release = Callable[["PoseStatus"], None]


@dataclass
class _Awaited:
    t: float
    seq: int
    deadline: float
    release: Release | None = None


@dataclass
class PoseStage:
    """Pose publishing, the wait for its belief and the fusion outcomes (loop thread only)."""

    keys: Keys
    counters: Counters
    node_id: str
    pose_wait_s: float
    link: Link
    _awaited: dict[str, _Awaited] = field(default_factory=dict)

    def publish_pose(
        self, target_id: str, robot: RobotState, t_s: float, meas: Any, release: Release | None = None
    ) -> None:
        """Publish one accepted registration ``meas = (pose (3,), cov (3, 3))`` of a frame at ``t_s``;
        ``release(status)`` runs once the pose is final."""
        from bridge.wire.pose import POSE_JSON_ENCODING, PoseMsg, cov_entries, encode_pose

        pose, cov = meas
        seq = robot.pose_seq
        msg = PoseMsg(
            t=float(t_s),
            x=float(pose[0]),
            y=float(pose[1]),
            yaw=float(pose[2]),
            cov=cov_entries(cov),
            source=self.node_id,
            seq=seq,
        )
        session = self.link.session
        if session is None:
            return
        robot.pose_seq += 1
        session.put(self.keys.pose(target_id), encode_pose(msg), encoding=POSE_JSON_ENCODING)
        earlier = self._awaited.get(target_id)
        if earlier is not None:  # a later pose of the target is awaited instead
            self.counters.incr("pose.superseded")
            if earlier.release is not None:
                earlier.release("unconfirmed")
        self._awaited[target_id] = _Awaited(float(t_s), seq, time.monotonic() + self.pose_wait_s, release)
        self.counters.incr("pose.published")

    def confirmed(self, target_id: str, measurement: tuple[str, float, int | None] | None) -> None:
        """A belief of ``target_id`` arrived; it confirms the awaited pose when it names it."""
        w = self._awaited.get(target_id)
        if w is not None and measurement is not None and measurement[0] == "pose":
            if measurement[1] == w.t and measurement[2] == w.seq:
                del self._awaited[target_id]
                self.counters.incr("pose.confirmed")
                if w.release is not None:
                    w.release("confirmed")

    def pending(self, target_id: str, now: float) -> bool:
        """True while a pose published for ``target_id`` waits for its belief (bounded)."""
        w = self._awaited.get(target_id)
        if w is None:
            return False
        if now < w.deadline:
            return True
        del self._awaited[target_id]
        self.counters.incr("pose.unconfirmed")
        log.warning("planner: pose t=%r seq=%d of target %s not confirmed by a belief", w.t, w.seq, target_id)
        if w.release is not None:
            w.release("unconfirmed")
        return False

    def expire(self, now: float) -> None:
        """End the waits that ran out (their outcomes go out now, not when the next frame asks)."""
        for target_id in list(self._awaited):
            self.pending(target_id, now)

    # -- fusion outcomes -----------------------------------------------------------------------------
    def frame_fused(
        self, robot_id: str, target_id: str, robot: RobotState, frame: Any, outcome: FusionOutcome
    ) -> None:
        """Publish the pose of a fused frame, if any, and its outcome once final."""
        from bridge.wire.fusion import fusion_msg

        for late in outcome.late:  # kept frames registered now, each at its own time, before this one's
            reg = late.registration
            self.publish_pose(target_id, robot, late.t_s, (reg.pose.copy(), reg.cov.copy()))
            self.counters.incr("pose.late")
        pose_seq = robot.pose_seq  # the seq publish_pose gives this frame's pose

        def release(status: PoseStatus) -> None:
            seq = None if status == "none" else pose_seq
            self._send_outcome(fusion_msg(robot_id, frame.seq, frame.t_s, outcome, status, seq, self.node_id))

        meas = outcome.pose_measurement
        if meas is None:
            release("none")
        else:
            self.publish_pose(target_id, robot, frame.t_s, meas, release)

    def frame_dropped(self, robot_id: str, frame: Any, reason: str) -> None:
        """Tell the sender that a frame was not handled (so it stops waiting for its outcome)."""
        from bridge.wire.fusion import dropped_msg

        self._send_outcome(dropped_msg(robot_id, frame.seq, frame.t_s, reason, self.node_id))

    def _send_outcome(self, msg: FusionMsg) -> None:
        from bridge.wire.fusion import FUSION_ENCODING, encode_fusion

        session = self.link.session
        if session is None:
            return
        try:
            payload = encode_fusion(msg)
        except Exception as exc:  # an outcome that cannot be encoded must not stop the service
            self.counters.incr("fusion.encode_failed")
            log.warning("planner: fusion outcome of %s seq %d not encoded: %s", msg.robot_id, msg.seq, exc)
            return
        session.put(self.keys.fusion(msg.robot_id), payload, encoding=FUSION_ENCODING)
        self.counters.incr("fusion.published")
