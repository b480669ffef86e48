"""Next-best-view planning: candidates, reachability, PB-NBV score, Monte Carlo expectation, policies.

Pure core: may import ``mapping`` and ``estimator.belief``; never zenoh, pybullet, bridge or sim.
"""

from planner.config import PlannerConfig, Policy
from planner.errors import ConfigError, InvalidInputError, PlannerError
from planner.joint import JointPlanner
from planner.joint_types import JointConfig, JointPlan, RobotState
from planner.planner import Candidate, Planner, PlanResult, object_pose
from planner.policies import POLICIES, PolicySpec, policy_names
from planner.proxy import EllipsoidProxy, MapView, VoxelSets
from planner.request import PlanRequest
from planner.session import PlanningSession

__all__ = [
    "POLICIES",
    "Candidate",
    "ConfigError",
    "EllipsoidProxy",
    "InvalidInputError",
    "JointConfig",
    "JointPlan",
    "JointPlanner",
    "MapView",
    "PlanRequest",
    "PlanResult",
    "Planner",
    "PlannerConfig",
    "PlannerError",
    "PlanningSession",
    "Policy",
    "PolicySpec",
    "RobotState",
    "VoxelSets",
    "object_pose",
    "policy_names",
]
