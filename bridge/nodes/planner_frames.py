"""The depth side of the planner service (a part of ``PlannerNode``): frames out of the bounded
per-robot inbox (``bridge.nodes.planner_inbox``), decoded one at a time, fused one per pass of the loop
with robots taken in turn; the robots' maps.

Everything here runs in the node's loop thread.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.nodes.planner_plans import PlanHandling
from bridge.nodes.planner_state import PendingFrame, RobotState
from estimator.sequence import SeqVerdict

if TYPE_CHECKING:
    from bridge.nodes.planner_checkpoints import MapCheckpoints
    from mapping import MapConfig
    from mapping.registration import RegistrationConfig
    from planner import PlannerConfig

log = logging.getLogger("bridge.nodes.planner")

#: belief/at errors after which a frame stops waiting for its belief
_HOPELESS = ("time_order", "too_old", "bad_parameter")
#: a plan whose belief/at answers are in flight holds fusion back this long at most: the answers take
#: about a millisecond, a fusion tens of them (the plan would wait for the whole fusion)
PLAN_HOLD_S = 0.05


class FrameHandling(PlanHandling):
    """Frame handling of ``PlannerNode``; the node owns the state declared here."""

    map_config: MapConfig
    planner_config: PlannerConfig
    registration: RegistrationConfig | None
    _robots: OrderedDict[str, RobotState]
    _turn: int
    _checkpoints: MapCheckpoints
    _fused_last_pass: bool = False

    def _take_frame(self, robot_id: str, robot: RobotState) -> bool:
        """Decode the oldest waiting frame of ``robot_id`` into ``robot.pending``; False when none waits."""
        from bridge.wire.codecs import decode_depth

        while (qf := self._inbox.take(robot_id)) is not None:
            try:
                frame = decode_depth(qf.payload, max_bytes=self.cfg.max_depth_bytes)
            except CodecError as exc:
                robot.frames_handled += 1
                self._reject("depth", exc)
                continue
            verdict = self._inbox.admit_seq(robot_id, frame.seq, frame.t_s)
            if verdict is SeqVerdict.DUPLICATE:  # already fused (or on its way): the map must not change
                robot.frames_handled += 1
                why = f"robot {robot_id} frame seq {frame.seq} (t={frame.t_s!r}) was already accepted"
                self._reject("depth", CodecError("duplicate", why))
                continue
            if verdict is SeqVerdict.RESTARTED:
                self.counters.incr("depth.seq_restarted")
                # A sender stuck at one seq would restart on every frame: the first few are logged.
                level = logging.INFO if self.counters["depth.seq_restarted"] <= 5 else logging.DEBUG
                log.log(level, "planner: robot %s numbers its frames again from seq %d", robot_id, frame.seq)
            self.counters.incr("depth.received")  # a valid frame (as the other inputs count them)
            robot.pending.append(PendingFrame(frame=frame, t_rx=qf.t_rx, index=qf.index))
            return True
        return False

    def _plan_answer_near(self, now: float) -> bool:
        """A plan only waits for belief/at answers asked less than ``PLAN_HOLD_S`` ago."""
        for p in self._pending_plans:
            for qid in p.queries:
                age = self._queries.age(qid, now)
                if age is not None and age < PLAN_HOLD_S:
                    return True
        return False

    def _loop_timeout(self) -> float:
        """How long the loop may wait for an event: a short wait while a plan's answers are near, none
        after a pass that fused a frame (more may be ready), else 50 ms (a frame blocked on its belief
        is woken by the answer's event, a new frame by its own)."""
        if self._plan_answer_near(time.monotonic()):
            return 0.002
        return 0.0 if self._fused_last_pass else 0.05

    def _fuse_one(self, now: float) -> bool:
        """Fuse one frame of the next robot (after the last one served) that has one ready, unless a
        plan's answer is near (plans go before frames)."""
        self._fused_last_pass = False
        if self._plan_answer_near(now):
            return False
        for robot_id in self._inbox.robots_waiting():
            if robot_id not in self._robots:
                self._new_robot(robot_id)
        ids = [rid for rid, r in self._robots.items() if r.pending or self._inbox.waiting(rid)]
        if not ids:
            return False
        start = self._turn % len(ids)
        for k in range(len(ids)):
            robot_id = ids[(start + k) % len(ids)]
            if self._advance_frames(robot_id, self._robots[robot_id], now):
                self._turn = start + k + 1
                self._fused_last_pass = True
                return True
        return False

    def _advance_frames(self, robot_id: str, robot: RobotState, now: float) -> bool:
        """Fuse the robot's next frame (True when one was fused); a frame whose belief is not available
        yet blocks later ones.

        The belief at the frame's time: the stream's (exact ``t``), else the estimator's answer to
        ``belief/at?t=`` (what an in-process planner gets), else the last known belief predicted to
        that time (counted as ``depth.fused_predicted``). With no belief at all the frame waits,
        asking again every ``belief_retry_s``, and is dropped after ``frame_wait_s``.
        """
        target_id = self._target_of(robot_id)
        while robot.pending or self._take_frame(robot_id, robot):
            pf = robot.pending[0]
            t = pf.frame.t_s
            belief = self._beliefs.exact(target_id, t)
            if belief is not None:
                self.counters.incr("depth.belief_from_stream")
                self._queries.forget(pf.query)
                pf.query = None
            predicted = False
            too_old = False
            if belief is None and pf.query is None and self._pose_pending(target_id, now):
                return False  # the belief must have the last published registration in it
            if belief is None and pf.query is None and self.estimator_alive and now >= pf.next_query:
                assert self._session is not None
                pf.next_query = now + self.cfg.belief_retry_s
                pf.query = self._queries.ask(self._session, target_id, t)
            if belief is None and pf.query is not None:
                answer = self._queries.result(pf.query)
                if answer is None:
                    return False  # the estimator's answer is on its way; later frames wait behind this one
                pf.query = None
                belief, err = answer
                # The estimator has moved past this time (e.g. frames sent again to a restarted planner)
                # or refuses the time itself: waiting cannot bring a belief for it.
                too_old = any(reason in err for reason in _HOPELESS)
            if belief is None:
                belief = self._beliefs.predicted_to(target_id, t)
                predicted = belief is not None
            if belief is None:
                if now - pf.t_rx < self.cfg.frame_wait_s and not too_old:
                    return False
                robot.pending.pop(0)
                robot.frames_handled += 1
                self.counters.incr("depth.dropped_no_belief")
                log.warning(
                    "planner: robot %s frame t=%r dropped: no belief of target %s at that time",
                    robot_id,
                    t,
                    target_id,
                )
                self._frame_dropped(robot_id, pf.frame, "no_belief")
                continue
            robot.pending.pop(0)
            robot.frames_handled += 1
            try:
                f = pf.frame
                outcome = robot.session.fuse(f.depth_m, f.K, f.T_world_cam, belief)
            except Exception as exc:  # a frame the map rejects must not stop the service
                self.counters.incr("depth.fuse_failed")
                log.warning("planner: robot %s frame t=%r not fused: %s", robot_id, t, exc)
                self._frame_dropped(robot_id, pf.frame, "fuse_failed")
                return True  # the attempt cost a fusion
            robot.frames_fused += 1
            self.counters.incr("depth.fused_predicted" if predicted else "depth.fused")
            self._frame_fused(robot_id, target_id, robot, pf.frame, outcome)
            self._checkpoints.after_frame(robot_id, robot)  # durable maps (planner_checkpoints)
            return True
        return False

    def _new_robot(self, robot_id: str) -> RobotState:
        """A fresh map for a robot whose first frame the inbox admitted (the inbox bounds their number)."""
        robot = RobotState(session=self._planning_session())
        self._robots[robot_id] = robot
        self.counters.incr("robots_created")
        log.info("planner: new robot %s (fresh map)", robot_id)
        self._checkpoints.restore(robot_id, robot)  # durable maps: its checkpoint, if any
        return robot

    def _scratch_robot(self, robot_id: str) -> RobotState:
        """An empty map, not kept: a plan for a robot that sent no frame is planned on it."""
        self.counters.incr("plan.unknown_robot")
        log.debug("planner: plan for robot %s, which sent no frame: planned on an empty map", robot_id)
        return RobotState(session=self._planning_session())

    def _planning_session(self) -> Any:
        from planner import PlanningSession

        return PlanningSession(self.map_config, self.planner_config, self.registration)
