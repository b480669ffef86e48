"""What a joint plan takes and returns (``planner.joint``): the joint settings, a robot, one robot's
part of the plan and the whole plan; and the robots' validation."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from planner.errors import ConfigError, InvalidInputError
from planner.planner import PlanResult, _check_step


@dataclass(frozen=True)
class JointConfig:
    """``separation_m``: least distance (m) between a robot's chosen base position and every teammate's
    straight path this step; a frontier ellipsoid counts as seen by a view when its projected area
    exceeds ``seen_min_area_px`` (pixels) and its depth-rank weight is at least ``seen_min_weight``
    (alpha^(rank-1); 0.25 = the three nearest ellipsoids at alpha = 0.5; 0 = anywhere in the image);
    ``refine_passes``: passes of coordinate ascent on the joint score after the greedy (0: none);
    ``restarts``: with ``refine_passes`` > 0, the search also starts again from the first robot's
    ``restarts`` runner-up candidates (``joint_search.refine``; 0: from the greedy only)."""

    separation_m: float = 1.0
    seen_min_area_px: float = 0.0
    seen_min_weight: float = 0.25
    #: coordinate-ascent passes after the greedy (``joint_search.improve``); 0 = the plain greedy
    refine_passes: int = 3
    #: greedy restarts from the first robot's runner-ups, each refined (``joint_search.refine``)
    restarts: int = 3

    def __post_init__(self) -> None:
        for name in ("refine_passes", "restarts"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ConfigError(f"{name}: expected an integer >= 0, got {n!r}")
        for name in ("separation_m", "seen_min_area_px", "seen_min_weight"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (math.isfinite(value) and value >= 0)
            ):
                raise ConfigError(f"{name}: expected a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class RobotState:
    """One robot of a joint plan: its id, base pose (x_m, y_m, yaw_rad) and limits
    (v_max_mps, omega_max_radps)."""

    robot_id: str
    pose: tuple[float, float, float]
    limits: tuple[float, float]


@dataclass(frozen=True)
class RobotPlan:
    """One robot's part: ``plan`` as ``Planner.plan`` reports it (candidate scores are this robot's
    MARGINAL scores given the robots before it), ``rank`` its place in the planning order (0 first),
    ``single_score`` its best expected score alone (nan for unscored policies)."""

    robot_id: str
    plan: PlanResult
    rank: int
    single_score: float


@dataclass(frozen=True)
class JointPlan:
    """Every robot's plan in the order the robots were given, the planning ``order`` (robot ids), the
    joint expected score (sum of the marginal scores; nan unscored), whether any robot is degraded
    and why (``"id: reason"`` joined by ``"; "``), stage timings (ms) of the whole step."""

    robots: tuple[RobotPlan, ...]
    order: tuple[str, ...]
    joint_score: float
    degraded: bool
    degraded_reason: str
    timing_ms: dict[str, float]

    def by_id(self, robot_id: str) -> RobotPlan:
        """The plan of robot ``robot_id`` (KeyError when it is not in this plan)."""
        return {r.robot_id: r for r in self.robots}[robot_id]


def check_robots(robots: Any, dt: float) -> tuple[RobotState, ...]:
    """Validated robots (non-empty, unique non-empty string ids, finite poses, limits >= 0)."""
    if isinstance(robots, RobotState) or not isinstance(robots, Sequence) or len(robots) == 0:
        raise InvalidInputError(f"robots must be a non-empty sequence of RobotState, got {robots!r}")
    out, seen = [], set()
    for robot in robots:
        if not isinstance(robot, RobotState):
            raise InvalidInputError(f"robots must be RobotState, got {type(robot).__name__}")
        if not isinstance(robot.robot_id, str) or not robot.robot_id:
            raise InvalidInputError(f"robot_id must be a non-empty string, got {robot.robot_id!r}")
        if robot.robot_id in seen:
            raise InvalidInputError(f"duplicate robot_id {robot.robot_id!r}")
        seen.add(robot.robot_id)
        pose, v_max, w_max, _ = _check_step(robot.pose, robot.limits, dt)
        out.append(RobotState(robot.robot_id, pose, (v_max, w_max)))
    return tuple(out)


def missing_teammates_reason(missing: Sequence[str], wait_s: float) -> str:
    """The degraded reason of a joint plan made without ``missing`` teammates (one line; the planner
    service and the in-process team give the same words)."""
    return f"teammate(s) {', '.join(missing)} sent no plan request within {wait_s:g} s: planned without them"
