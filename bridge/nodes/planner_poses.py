"""The planner service's depth registrations on ``{prefix}/v1/target/{id}/pose`` (a part of
``PlannerNode``).

With ``[registration] mode = "on"`` every frame is registered to its robot's map before it is fused
(``PlanningSession.fuse``); each accepted registration is published on the pose key of the robot's
target, JSON, with the robot's own ``seq`` and ``source`` = the planner's id. The estimator answers
``belief/at`` before it applies queued measurements, so the next ``belief/at`` for that target waits
until the belief stream names the pose (``measurement = ("pose", t, seq)``) or ``pose_wait_s`` is
over (counted as ``pose.unconfirmed``): the belief it gets has the pose in it, as in-process.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import zenoh

    from bridge.nodes.counters import Counters
    from bridge.nodes.planner_state import RobotState
    from bridge.wire.keys import Keys

log = logging.getLogger("bridge.nodes.planner")

#: how long the next belief/at of a target waits for the estimator to confirm a published pose
POSE_WAIT_S = 1.0


@dataclass
class _Awaited:
    t: float
    seq: int
    deadline: float


class PoseHandling:
    """Pose publishing and the wait for its belief; the node owns the state declared here."""

    keys: Keys
    counters: Counters
    node_id: str
    _session: zenoh.Session | None
    _awaited: dict[str, _Awaited]

    def _publish_pose(self, target_id: str, robot: RobotState, t_s: float, meas: Any) -> None:
        """Publish one accepted registration ``meas = (pose (3,), cov (3, 3))`` of a frame at ``t_s``."""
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
        if self._session is None:
            return
        robot.pose_seq += 1
        self._session.put(self.keys.pose(target_id), encode_pose(msg), encoding=POSE_JSON_ENCODING)
        self._awaited[target_id] = _Awaited(float(t_s), seq, time.monotonic() + POSE_WAIT_S)
        self.counters.incr("pose.published")

    def _pose_confirmed(self, target_id: str, measurement: tuple[str, float, int | None] | None) -> None:
        """A belief of ``target_id`` arrived; it confirms the awaited pose when it names it."""
        w = self._awaited.get(target_id)
        if w is not None and measurement is not None and measurement[0] == "pose":
            if measurement[1] == w.t and measurement[2] == w.seq:
                del self._awaited[target_id]
                self.counters.incr("pose.confirmed")

    def _pose_pending(self, target_id: str, now: float) -> bool:
        """True while a pose published for ``target_id`` waits for its belief (bounded)."""
        w = self._awaited.get(target_id)
        if w is None:
            return False
        if now < w.deadline:
            return True
        del self._awaited[target_id]
        self.counters.incr("pose.unconfirmed")
        log.warning("planner: pose t=%r seq=%d of target %s not confirmed by a belief", w.t, w.seq, target_id)
        return False
