"""The in-process team port of ``sim.team_episode``: one map per target (a ``PlanningSession``) fused
from every robot's frames, and the joint plan of the robots that asked, exactly as the planner service
with ``maps = "target"`` computes them (``bridge.nodes.planner_joint``).

``plan(requests)`` takes one step's requests of every robot still there. Coordinated requests name
their ``team``: they are planned by one ``JointPlanner`` step with the first robot's beliefs, seed and
policy, in the team's order; a teammate named but absent is missing and the others' plans are
``degraded`` with the service's reason. Requests without a team are planned one after the other, each
alone on the shared map (independent robots).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

from planner.joint import JointPlanner
from planner.joint_types import JointConfig, RobotState, missing_teammates_reason
from sim.errors import SimError

if TYPE_CHECKING:
    from estimator.belief import Belief
    from mapping.voxel_map import MapConfig
    from planner.config import PlannerConfig
    from planner.map_frame import FusionOutcome
    from planner.planner import PlanResult
    from planner.session import PlanningSession
    from sim.ports import DepthFrame, PlanRequest


class LocalTeam:
    """The team port in process; ``beliefs(t_s)`` gives the belief of the target at ``t_s``."""

    def __init__(
        self,
        map_config: MapConfig,
        planner_config: PlannerConfig,
        beliefs: Callable[[float], Belief],
        separation_m: float = 1.0,
        joint_wait_s: float = 0.5,
    ) -> None:
        self.map_config = map_config
        self.planner_config = planner_config
        self.separation_m = separation_m
        self.joint_wait_s = joint_wait_s  # only for the words of the missing-teammate reason
        self._beliefs = beliefs
        self._session: PlanningSession | None = None

    def start_episode(self, episode_id: str, robot_ids: tuple[str, ...]) -> None:
        from planner.session import PlanningSession

        self._session = PlanningSession(self.map_config, self.planner_config)

    def _active(self) -> PlanningSession:
        if self._session is None:
            raise SimError("LocalTeam: call start_episode first")
        return self._session

    def integrate(self, robot_id: str, frame: DepthFrame) -> FusionOutcome:
        return self._active().fuse(frame.depth_m, frame.K, frame.T_world_cam, self._beliefs(frame.t_s))

    def frontier_voxels(self) -> int:
        """The number of frontier voxels of the map (a map with none is complete)."""
        return int(self._active().voxel_map.frontier_mask().sum())

    def plan(self, requests: dict[str, PlanRequest]) -> dict[str, PlanResult]:
        """Every robot's plan of one step (``requests`` by robot id, in the robots' order)."""
        session = self._active()
        alone = {r: q for r, q in requests.items() if not q.team}
        out = {r: session.plan(q, self._beliefs(q.t_s), self._beliefs(q.t_exec_s)) for r, q in alone.items()}
        teams = {q.team for q in requests.values() if q.team}
        for team in teams:
            out.update(self._joint(team, {r: q for r, q in requests.items() if q.team == team}))
        return {r: out[r] for r in requests}

    def _joint(self, team: tuple[str, ...], asked: dict[str, PlanRequest]) -> dict[str, PlanResult]:
        session = self._active()
        present = [r for r in team if r in asked]
        lead = asked[present[0]]
        robots = [RobotState(r, asked[r].robot_pose, asked[r].limits) for r in present]
        planner = JointPlanner(session.planner, JointConfig(separation_m=self.separation_m))
        current, predicted = self._beliefs(lead.t_s), self._beliefs(lead.t_exec_s)
        plan = planner.plan(
            session.voxel_map,
            current,
            predicted,
            robots,
            lead.dt_s,
            rng_seed=lead.rng_seed,
            policy=lead.policy,
        )
        missing = [r for r in team if r not in asked]
        note = missing_teammates_reason(missing, self.joint_wait_s) if missing else ""
        out = {}
        for rp in plan.robots:
            result = rp.plan
            if note:
                why = "; ".join(filter(None, [result.degraded_reason, note]))
                result = dataclasses.replace(result, degraded=True, degraded_reason=why)
            out[rp.robot_id] = result
        return out
