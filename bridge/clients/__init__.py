"""Port clients: the episode's estimator and planner ports, implemented over Zenoh."""

from __future__ import annotations

from bridge.clients.estimator import ZenohEstimatorPort
from bridge.clients.planner import PlanAttempt, ZenohPlannerPort
from bridge.errors import BridgeTimeoutError, EstimatorTimeoutError, PlanTimeoutError

__all__ = [
    "BridgeTimeoutError",
    "EstimatorTimeoutError",
    "PlanAttempt",
    "PlanTimeoutError",
    "ZenohEstimatorPort",
    "ZenohPlannerPort",
]
