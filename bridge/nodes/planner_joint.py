"""Joint plans in the planner service (a part of ``PlanStage``): the plan requests of one step whose
``team`` names several robots are answered together from one ``planner.joint.JointPlanner`` step.

Each robot of a team is its own participant and sends its own plan query (``team`` lists every robot
of the step, itself included). Requests of one step are those with the same team, planning time and
target. Once every teammate's request has come and may go ahead (its announced frames handled, its
beliefs in), the team is planned jointly on the target's shared map (``maps = "target"``) with the
first robot of the team's beliefs, seed and policy, and every query gets its robot's plan with the
joint part (``bridge.wire.plans.JointInfo``). A teammate whose request has not come ``joint_wait_s``
after the first one's is missing: the others are planned without it, ``degraded`` with the reason.
With per-robot maps there is no common map: each robot is planned alone, degraded with that reason.
Everything here runs in the node's loop thread.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from bridge.nodes.planner_state import mark_degraded
from planner.joint_types import missing_teammates_reason

if TYPE_CHECKING:
    from bridge.nodes.counters import Counters
    from bridge.nodes.planner_state import PendingPlan, PlannerNodeConfig
    from planner import PlanResult

log = logging.getLogger("bridge.nodes.planner")


class JointPlans:
    """Groups the waiting team requests by step and answers a group when it is due."""

    def __init__(self, stage: Any, cfg: PlannerNodeConfig, counters: Counters) -> None:
        # ``stage``: the ``PlanStage`` that owns this (its replies, beliefs and outputs; not imported:
        # the plan stage imports this module)
        self.stage = stage
        self.cfg = cfg
        self.counters = counters

    def _same_step(self, p: PendingPlan, q: PendingPlan) -> bool:
        a, b = p.request, q.request
        return a.team == b.team and a.t_s == b.t_s and self.stage.target_of(p) == self.stage.target_of(q)

    def answer_groups(self, pending: list[PendingPlan], now: float) -> list[PendingPlan]:
        """Answer every team whose members are all ready, or whose wait for the missing ones is over;
        returns the plans still waiting (in their order)."""
        answered: set[int] = set()
        for p in pending:
            if not p.request.team or id(p) in answered:
                continue
            members: dict[str, PendingPlan] = {}
            for q in pending:
                if id(q) not in answered and self._same_step(p, q):
                    members.setdefault(q.robot_id, q)  # a robot's earliest request of this step
            if any(q.ready is None for q in members.values()):
                continue  # a teammate that asked still waits for its frames or beliefs
            missing = tuple(r for r in p.request.team if r not in members)
            if missing and now - min(q.t_rx for q in members.values()) < self.cfg.joint_wait_s:
                continue
            team = [members[r] for r in p.request.team if r in members]
            self._answer(team, missing)
            answered.update(id(q) for q in team)
        return [q for q in pending if id(q) not in answered]

    def _answer(self, team: list[PendingPlan], missing: tuple[str, ...]) -> None:
        """Plan ``team`` (in the team's order) jointly and answer every member."""
        stage, lead = self.stage, team[0]
        self.counters.incr("plan.joint")
        notes = []
        if missing:
            self.counters.incr("plan.joint_missing")
            notes.append(missing_teammates_reason(missing, self.cfg.joint_wait_s))
        if self.cfg.maps != "target":
            for q in team:  # no common map: each alone, on its own
                robot, (current, predicted, reason) = q.ready
                why = "joint plans need planner_node.maps = 'target': planned alone"
                stage._answer_plan(q, robot, current, predicted, "; ".join(filter(None, [reason, why])))
            return
        robot, (current, predicted, reason) = lead.ready
        resolved = stage.resolve_beliefs(lead, current, predicted, reason)
        if resolved is None:
            for q in team[1:]:
                stage.reply_error(
                    q.query, f"no belief of target {stage.target_of(lead)!r} for the joint plan"
                )
            return
        notes = [n for n in [reason, *notes] if n]
        try:
            results = self._plan(team, robot.session, *resolved)
        except Exception as exc:  # a request the planner rejects gets an error reply
            self.counters.incr("plan.failed")
            log.warning(
                "planner: joint plan of %s failed: %s: %s", lead.request.team, type(exc).__name__, exc
            )
            for q in team:
                stage.reply_error(q.query, f"joint plan failed: {type(exc).__name__}: {exc}")
            return
        for q, (result, joint) in zip(team, results, strict=True):
            if notes:
                result = mark_degraded(result, "; ".join(filter(None, [result.degraded_reason, *notes])))
                self.counters.incr("plan.degraded")
            self._reply(q, result, joint, resolved)

    def _plan(
        self, team: list[PendingPlan], session: Any, current: Any, predicted: Any
    ) -> list[tuple[Any, Any]]:
        """One joint step on ``session``'s map: per member ``(PlanResult, JointInfo)``."""
        from bridge.wire.plans import JointInfo
        from planner import JointConfig, JointPlanner, RobotState

        req = team[0].request
        robots = [RobotState(q.robot_id, q.request.robot_pose, q.request.limits) for q in team]
        planner = JointPlanner(session.planner, JointConfig(separation_m=self.cfg.joint_separation_m))
        out = planner.plan(
            session.voxel_map, current, predicted, robots, req.dt_s, rng_seed=req.rng_seed, policy=req.policy
        )
        ids = tuple(r.robot_id for r in robots)
        missing = tuple(r for r in req.team if r not in ids)
        return [
            (rp.plan, JointInfo(ids, out.order, rp.rank, out.joint_score, rp.single_score, missing))
            for rp in out.robots
        ]

    def _reply(self, q: PendingPlan, result: PlanResult, joint: Any, beliefs: Any) -> None:
        from bridge.wire.plans import encode_plan_reply

        stage = self.stage
        self.counters.incr("plan.answered")
        with q.query as query:
            query.reply(query.key_expr, encode_plan_reply(result, joint))
        robot, _ = q.ready
        stage.outputs.on_plan(stage.link.session, q, robot, beliefs[0], beliefs[1], result)
