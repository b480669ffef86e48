"""The depth side of the planner service (a stage of ``PlannerNode``): frames out of the bounded
per-robot inbox (``bridge.nodes.planner_inbox``), decoded one at a time, fused one per pass of the loop
with robots taken in turn; the maps.

A frame observes the target its ``target=<id>`` attachment names (else ``planner_node.target_id``, else
its robot id). With ``maps = "robot"`` each robot id has its own map; with ``maps = "target"`` every
frame is fused into the one map of its target, whichever robot sent it (robots keep their own inboxes,
sequence numbers and frame order; fusion stays one frame at a time, each one transaction of the map).

Everything here runs in the node's loop thread.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.nodes.planner_state import Link, PendingFrame, RobotState, reject
from estimator.sequence import SeqVerdict

if TYPE_CHECKING:
    from bridge.nodes.belief_queries import BeliefQueries
    from bridge.nodes.counters import Counters
    from bridge.nodes.estimator_watch import EstimatorWatch
    from bridge.nodes.planner_checkpoints import MapCheckpoints
    from bridge.nodes.planner_inbox import FrameInbox
    from bridge.nodes.planner_poses import PoseStage
    from bridge.nodes.planner_state import BeliefCache, PlannerNodeConfig
    from estimator.belief import Belief
    from mapping import MapConfig
    from mapping.registration import RegistrationConfig
    from planner import PlannerConfig

log = logging.getLogger("bridge.nodes.planner")

#: belief/at errors after which a frame stops waiting for its belief
_HOPELESS = ("time_order", "too_old", "bad_parameter")


class FrameStage:
    """Frames of every robot fused in turn into the robots' maps (``robots``, shared with the plans)."""

    def __init__(
        self,
        cfg: PlannerNodeConfig,
        counters: Counters,
        shared: tuple[Link, OrderedDict[str, RobotState], FrameInbox, BeliefCache],
        estimator: tuple[EstimatorWatch, BeliefQueries, PoseStage],
        checkpoints: MapCheckpoints,
        configs: tuple[MapConfig, PlannerConfig, RegistrationConfig | None],
    ) -> None:
        self.cfg = cfg
        self.counters = counters
        self.link, self.robots, self.inbox, self.beliefs = shared
        self.watch, self.queries, self.poses = estimator
        self.checkpoints = checkpoints
        self.map_config, self.planner_config, self.registration = configs
        self.fused_last_pass = False
        self._turn = 0  # round-robin position over robots with frames
        self.shared_maps: dict[str, Any] = {}  # maps = "target": target id -> its PlanningSession

    def target_of(self, robot_id: str) -> str:
        return self.cfg.target_id or robot_id

    def map_for(self, own: Any, target_id: str) -> Any:
        """The session a frame on ``target_id`` is fused into: its robot's own (``own``) or, with
        ``maps = "target"``, the target's shared one (created on first use)."""
        if self.cfg.maps != "target":
            return own
        session = self.shared_maps.get(target_id)
        if session is None:
            session = self.shared_maps[target_id] = self.planning_session()
            self.counters.incr("maps_created")
            log.info("planner: new shared map of target %s", target_id)
        return session

    def forget_unused_maps(self) -> None:
        """Shared maps no known robot fuses into are dropped (robots are bounded, so maps are too)."""
        used = {id(r.session) for r in self.robots.values()}
        for target_id in [t for t, s in self.shared_maps.items() if id(s) not in used]:
            del self.shared_maps[target_id]

    def _take_frame(self, robot_id: str, robot: RobotState) -> bool:
        """Decode the oldest waiting frame of ``robot_id`` into ``robot.pending``; False when none waits."""
        from bridge.wire.codecs import decode_depth

        while (qf := self.inbox.take(robot_id)) is not None:
            try:
                frame = decode_depth(qf.payload, max_bytes=self.cfg.max_depth_bytes)
            except CodecError as exc:
                robot.frames_handled += 1
                reject(self.counters, "depth", exc)
                continue
            verdict = self.inbox.admit_seq(robot_id, frame.seq, frame.t_s)
            if verdict is SeqVerdict.DUPLICATE:  # already fused (or on its way): the map must not change
                robot.frames_handled += 1
                why = f"robot {robot_id} frame seq {frame.seq} (t={frame.t_s!r}) was already accepted"
                reject(self.counters, "depth", CodecError("duplicate", why))
                continue
            if verdict is SeqVerdict.RESTARTED:
                self.counters.incr("depth.seq_restarted")
                # A sender stuck at one seq would restart on every frame: the first few are logged.
                level = logging.INFO if self.counters["depth.seq_restarted"] <= 5 else logging.DEBUG
                log.log(level, "planner: robot %s numbers its frames again from seq %d", robot_id, frame.seq)
            self.counters.incr("depth.received")  # a valid frame (as the other inputs count them)
            robot.pending.append(
                PendingFrame(frame=frame, t_rx=qf.t_rx, index=qf.index, target_id=qf.target_id)
            )
            return True
        return False

    def fuse_one(self, now: float, hold: bool = False) -> bool:
        """Fuse one frame of the next robot (after the last one served) that has one ready, unless
        ``hold`` (a plan's answer is near: plans go before frames)."""
        self.fused_last_pass = False
        if hold:
            return False
        for robot_id in self.inbox.robots_waiting():
            if robot_id not in self.robots:
                self.new_robot(robot_id)
        ids = [rid for rid, r in self.robots.items() if r.pending or self.inbox.waiting(rid)]
        if not ids:
            return False
        start = self._turn % len(ids)
        for k in range(len(ids)):
            robot_id = ids[(start + k) % len(ids)]
            if self._advance_frames(robot_id, self.robots[robot_id], now):
                self._turn = start + k + 1
                self.fused_last_pass = True
                return True
        return False

    def _advance_frames(self, robot_id: str, robot: RobotState, now: float) -> bool:
        """Fuse the robot's next frame (True when one was fused); a frame whose belief is not available
        yet blocks later ones (``_belief_for``). With no belief at all the frame waits, asking again
        every ``belief_retry_s``, and is dropped after ``frame_wait_s``."""
        while robot.pending or self._take_frame(robot_id, robot):
            pf = robot.pending[0]
            target_id = pf.target_id or self.target_of(robot_id)
            found = self._belief_for(pf, target_id, now)
            if found is None:
                return False  # waiting (an answer on its way, or a pose to be confirmed)
            belief, predicted, too_old = found
            if belief is None:
                if now - pf.t_rx < self.cfg.frame_wait_s and not too_old:
                    return False
                robot.pending.pop(0)
                robot.frames_handled += 1
                self.counters.incr("depth.dropped_no_belief")
                log.warning(
                    "planner: robot %s frame t=%r dropped: no belief of target %s at that time",
                    robot_id,
                    pf.frame.t_s,
                    target_id,
                )
                self.poses.frame_dropped(robot_id, pf.frame, "no_belief")
                continue
            robot.pending.pop(0)
            robot.frames_handled += 1
            self._fuse(robot_id, target_id, robot, pf, belief, predicted)
            return True
        return False

    def _belief_for(
        self, pf: PendingFrame, target_id: str, now: float
    ) -> tuple[Belief | None, bool, bool] | None:
        """``(belief, predicted, too_old)`` for the frame, None while it must wait.

        The belief at the frame's time: the stream's (exact ``t``), else the estimator's answer to
        ``belief/at?t=`` (what an in-process planner gets), else the last known belief predicted to
        that time (``predicted``, counted as ``depth.fused_predicted``); ``too_old`` when the
        estimator said waiting cannot bring one."""
        t = pf.frame.t_s
        belief = self.beliefs.exact(target_id, t)
        if belief is not None:
            self.counters.incr("depth.belief_from_stream")
            self.queries.forget(pf.query)
            pf.query = None
        predicted = False
        too_old = False
        if belief is None and pf.query is None and self.poses.pending(target_id, now):
            return None  # the belief must have the last published registration in it
        if belief is None and pf.query is None and self.watch.alive and now >= pf.next_query:
            assert self.link.session is not None
            pf.next_query = now + self.cfg.belief_retry_s
            pf.query = self.queries.ask(self.link.session, target_id, t)
        if belief is None and pf.query is not None:
            answer = self.queries.result(pf.query)
            if answer is None:
                return None  # the estimator's answer is on its way; later frames wait behind this one
            pf.query = None
            belief, err = answer
            # The estimator has moved past this time (e.g. frames sent again to a restarted planner)
            # or refuses the time itself: waiting cannot bring a belief for it.
            too_old = any(reason in err for reason in _HOPELESS)
        if belief is None:
            belief = self.beliefs.predicted_to(target_id, t)
            predicted = belief is not None
        return belief, predicted, too_old

    def _fuse(
        self,
        robot_id: str,
        target_id: str,
        robot: RobotState,
        pf: PendingFrame,
        belief: Belief,
        predicted: bool,
    ) -> None:
        """Fuse one frame into its map (a frame the map rejects is counted, not fused)."""
        f = pf.frame
        session = self.map_for(robot.session, target_id)
        if session is not robot.session:  # the robot observes another target now
            robot.session = session
            self.forget_unused_maps()
        robot.target_id = target_id
        try:
            outcome = robot.session.fuse(f.depth_m, f.K, f.T_world_cam, belief)
        except Exception as exc:  # a frame the map rejects must not stop the service
            self.counters.incr("depth.fuse_failed")
            log.warning("planner: robot %s frame t=%r not fused: %s", robot_id, f.t_s, exc)
            self.poses.frame_dropped(robot_id, f, "fuse_failed")
            return  # the attempt cost a fusion
        robot.frames_fused += 1
        self.counters.incr("depth.fused_predicted" if predicted else "depth.fused")
        self.poses.frame_fused(robot_id, target_id, robot, f, outcome)
        self.checkpoints.after_frame(robot_id, robot)  # durable maps (planner_checkpoints)

    def new_robot(self, robot_id: str) -> RobotState:
        """A fresh map for a robot whose first frame the inbox admitted (the inbox bounds their number)."""
        if self.cfg.maps == "target":  # its frames name their target; until one is fused, the default's
            robot = RobotState(session=self.map_for(None, self.target_of(robot_id)))
        else:
            robot = RobotState(session=self.planning_session())
        self.robots[robot_id] = robot
        self.counters.incr("robots_created")
        log.info("planner: new robot %s (fresh map)", robot_id)
        self.checkpoints.restore(robot_id, robot)  # durable maps: its checkpoint, if any
        return robot

    def scratch_robot(self, robot_id: str, target_id: str) -> RobotState:
        """For a plan of a robot that sent no frame: its target's shared map (``maps = "target"``)
        when there is one, else an empty map, not kept."""
        self.counters.incr("plan.unknown_robot")
        shared = self.shared_maps.get(target_id) if self.cfg.maps == "target" else None
        if shared is not None:
            return RobotState(session=shared, target_id=target_id)
        log.debug("planner: plan for robot %s, which sent no frame: planned on an empty map", robot_id)
        return RobotState(session=self.planning_session())

    def planning_session(self) -> Any:
        from planner import PlanningSession

        return PlanningSession(self.map_config, self.planner_config, self.registration)
