"""The plan side of the planner service: plan queries in, replies out (a stage of ``PlannerNode``).

A plan waits, in order per robot, until its announced frames are handled and the estimator's
``belief/at`` answers for the planning and the execution time are in (``bridge.nodes.belief_queries``);
then it is planned on the robot's map and answered, degraded (with the reason) when the estimator is
lost or did not answer in time. Everything here runs in the node's loop thread.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.nodes.planner_state import (
    Link,
    PendingPlan,
    RobotState,
    mark_degraded,
    parse_frames_attachment,
    reject,
)

if TYPE_CHECKING:
    import zenoh

    from bridge.nodes.belief_queries import BeliefQueries
    from bridge.nodes.counters import Counters
    from bridge.nodes.estimator_watch import EstimatorWatch
    from bridge.nodes.planner_inbox import FrameInbox
    from bridge.nodes.planner_poses import PoseStage
    from bridge.nodes.planner_state import BeliefCache, PlannerNodeConfig
    from bridge.wire.keys import Keys
    from estimator.belief import Belief

log = logging.getLogger("bridge.nodes.planner")

#: a plan whose belief/at answers are in flight holds fusion back this long at most: the answers take
#: about a millisecond, a fusion tens of them (the plan would wait for the whole fusion)
PLAN_HOLD_S = 0.05


class _NoOutputs:
    def on_plan(self, *args: Any) -> None:
        pass


class PlanStage:
    """Plan queries waiting in order per robot, planned on the robot's map and answered (loop thread).

    ``outputs.on_plan(session, plan, robot, current, predicted, result)`` runs after every answered
    plan (``bridge.nodes.plan_outputs.PlanOutputs``: the chosen view, the map, the plan log, a viewer).
    ``scratch(robot_id)`` is the empty map a plan for a robot without frames is planned on.
    """

    def __init__(
        self,
        keys: Keys,
        cfg: PlannerNodeConfig,
        counters: Counters,
        shared: tuple[Link, OrderedDict[str, RobotState], FrameInbox, BeliefCache],
        estimator: tuple[EstimatorWatch, BeliefQueries, PoseStage],
        scratch: Callable[[str, str], RobotState],
        outputs: Any = None,
    ) -> None:
        self.keys = keys
        self.cfg = cfg
        self.counters = counters
        self.link, self.robots, self.inbox, self.beliefs = shared
        self.watch, self.queries, self.poses = estimator
        self.scratch = scratch
        self.outputs = _NoOutputs() if outputs is None else outputs
        self.pending: list[PendingPlan] = []
        from bridge.nodes.planner_joint import JointPlans

        self.joint = JointPlans(self, cfg, counters)

    def target_of(self, p: PendingPlan) -> str:
        """The request's target, else the robot's (of its last fused frame), else the node's rule."""
        robot = self.robots.get(p.robot_id)
        known = robot.target_id if robot is not None else None
        return p.request.target_id or known or self.cfg.target_id or p.robot_id

    def answer_near(self, now: float) -> bool:
        """A plan only waits for belief/at answers asked less than ``PLAN_HOLD_S`` ago."""
        for p in self.pending:
            for qid in p.queries:
                age = self.queries.age(qid, now)
                if age is not None and age < PLAN_HOLD_S:
                    return True
        return False

    def answer_due(self, now: float) -> None:
        """Answer every plan that may go ahead; the others keep waiting, in order per robot."""
        still: list[PendingPlan] = []
        waiting: set[str] = set()  # robots with an earlier plan still waiting: plans answer in order
        for p in self.pending:
            robot = self.robots.get(p.robot_id)  # a plan never creates a map
            self.inbox.touch(p.robot_id)
            if p.robot_id in waiting or not self._frames_ready(p, robot, now):
                waiting.add(p.robot_id)
                still.append(p)
                continue
            beliefs = self._plan_beliefs(p)
            if beliefs is None:  # the estimator's answers are on their way
                waiting.add(p.robot_id)
                still.append(p)
                continue
            robot = self._map_of(p, robot)
            if p.request.team:  # answered with its teammates (``planner_joint``)
                p.ready = (robot, beliefs)
                waiting.add(p.robot_id)
                still.append(p)
                continue
            self._answer_plan(p, robot, *beliefs)
        self.pending = self.joint.answer_groups(still, now)

    def _map_of(self, p: PendingPlan, robot: RobotState | None) -> RobotState:
        """The robot (its map) a plan is planned on: with ``maps = "target"`` the map of the target the
        request names, when that is not the robot's own."""
        target_id = self.target_of(p)
        if robot is not None and (self.cfg.maps != "target" or robot.target_id in (None, target_id)):
            return robot
        return self.scratch(p.robot_id, target_id)

    def close(self) -> None:
        """Finish every waiting plan with an error, so no client waits for its timeout."""
        for p in self.pending:
            self.reply_error(p.query, "planner shutting down")
        self.pending.clear()

    def on_plan(self, ev: Any) -> None:
        from bridge.wire.codecs import decode_plan_request

        query = ev.item
        self.counters.incr("plan.queries")
        try:
            robot_id = self.keys.parse_robot(str(query.key_expr))
            payload = query.payload
            if payload is None:
                raise CodecError("empty", "plan query without a payload")
            request, episode_id = decode_plan_request(payload.to_bytes())
            frames_expected = parse_frames_attachment(query.attachment)
            if request.team and robot_id not in request.team:
                why = f"team {list(request.team)} does not name the requesting robot {robot_id!r}"
                raise CodecError("bad_value", why)
        except CodecError as exc:
            reject(self.counters, "plan", exc)
            self.reply_error(query, f"bad plan request: {exc}")
            return
        self.pending.append(
            PendingPlan(
                query=query,
                robot_id=robot_id,
                request=request,
                episode_id=episode_id,
                frames_expected=frames_expected,
                t_rx=ev.t_rx,
            )
        )

    def _frames_ready(self, p: PendingPlan, robot: RobotState | None, now: float) -> bool:
        """The plan may go ahead: its announced frames 1..n are handled (or their wait is over), and no
        frame of its robot is waiting for a belief answer already asked for. ``robot`` is None while
        the robot has no map (no frame of it admitted yet)."""
        if robot is not None and any(pf.query is not None for pf in robot.pending):
            return False
        if p.frames_expected is None:
            return True
        self.inbox.protect(p.robot_id, p.frames_expected)  # the bound drops other frames first
        held = robot.pending[0].index if robot is not None and robot.pending else None
        handled = self.inbox.handled_through(p.robot_id, held)
        if handled >= p.frames_expected:
            return True
        if now - p.t_rx < self.cfg.plan_frames_wait_s:
            return False
        self.counters.incr("plan.frames_missing")
        log.warning(
            "planner: robot %s plan went ahead with frames 1..%d of %d announced handled",
            p.robot_id,
            handled,
            p.frames_expected,
        )
        return True

    def _plan_beliefs(self, p: PendingPlan) -> tuple[Belief | None, Belief | None, str] | None:
        """``(current, predicted, degraded reason)`` from the estimator, None while awaited."""
        req = p.request
        if not self.watch.alive:
            for qid in p.queries:
                self.queries.forget(qid)
            return None, None, "estimator lost"
        if not p.queries:
            session = self.link.session
            assert session is not None
            target_id = self.target_of(p)
            if self.poses.pending(target_id, time.monotonic()):
                return None  # the belief must have the last published registration in it
            p.queries = (
                self.queries.ask(session, target_id, req.t_s),
                self.queries.ask(session, target_id, req.t_exec_s),
            )
        for k, qid in enumerate(p.queries):
            if p.answers[k] is None:
                p.answers[k] = self.queries.result(qid)
        if p.answers[0] is None:
            return None
        current, err1 = p.answers[0]
        if current is None:
            self.queries.forget(p.queries[1])
            return None, None, f"belief query failed ({err1})"
        if p.answers[1] is None:
            return None
        predicted, err2 = p.answers[1]
        return current, predicted, "" if predicted is not None else f"belief query failed ({err2})"

    def _answer_plan(
        self,
        p: PendingPlan,
        robot: RobotState,
        current: Belief | None,
        predicted: Belief | None,
        reason: str,
    ) -> None:
        from bridge.wire.codecs import encode_plan_reply

        req = p.request
        resolved = self.resolve_beliefs(p, current, predicted, reason)
        if resolved is None:
            return
        current, predicted = resolved
        try:
            result = robot.session.plan(req, current, predicted)
        except Exception as exc:  # a request the planner rejects gets an error reply
            self.counters.incr("plan.failed")
            log.warning("planner: robot %s plan failed: %s: %s", p.robot_id, type(exc).__name__, exc)
            self.reply_error(p.query, f"plan failed: {type(exc).__name__}: {exc}")
            return
        if reason:
            result = mark_degraded(result, reason)
            self.counters.incr("plan.degraded")
        self.counters.incr("plan.answered")
        with p.query as q:
            q.reply(q.key_expr, encode_plan_reply(result))
        self.outputs.on_plan(self.link.session, p, robot, current, predicted, result)

    def resolve_beliefs(
        self, p: PendingPlan, current: Belief | None, predicted: Belief | None, reason: str
    ) -> tuple[Belief, Belief] | None:
        """The estimator's beliefs, else the last known ones propagated (degraded); None when there are
        none (the plan is then answered with an error)."""
        if current is not None and predicted is not None:
            return current, predicted
        target_id, req = self.target_of(p), p.request
        current = self.beliefs.predicted_to(target_id, req.t_s)
        predicted = self.beliefs.predicted_to(target_id, req.t_exec_s)
        if current is None or predicted is None:
            self.counters.incr("plan.no_belief")
            self.reply_error(
                p.query, f"no belief of target {target_id!r} at or before t={req.t_s!r} ({reason})"
            )
            return None
        return current, predicted

    def reply_error(self, query: zenoh.Query, reason: str) -> None:
        reply_error(self.counters, query, reason)


def reply_error(counters: Counters, query: zenoh.Query, reason: str) -> None:
    """Answer a plan query with an error (counted as ``plan.errors_sent``); a querier gone is no error."""
    from bridge.wire.codecs import encode_plan_error

    counters.incr("plan.errors_sent")
    try:
        with query as q:
            q.reply_err(encode_plan_error(reason))
    except Exception as exc:  # the querier may be gone; nothing else to do
        log.debug("planner: could not send an error reply: %s", exc)
