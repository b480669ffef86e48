"""RViz markers of a plan: the Monte Carlo samples drawn are the ones the plan carries."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("visualization_msgs")

from bridge.ros.markers import plan_markers
from planner import Candidate, PlanResult


def _result(samples: np.ndarray) -> PlanResult:
    best = Candidate((1.0, 0.0, np.pi), np.eye(4), True, 2.0)
    return PlanResult(best, 0, 2.0, (best,), {}, False, "", "mc", len(samples), samples)


def test_the_samples_marker_draws_the_plans_samples_on_the_ground() -> None:
    samples = np.array([[0.1, 0.2, 0.0], [0.3, -0.4, 1.0], [-0.5, 0.6, 2.0]])
    ns = {m.ns: m for m in plan_markers(_result(samples), 3.0, None).markers}
    got = np.array([[p.x, p.y, p.z] for p in ns["samples"].points])
    np.testing.assert_array_equal(got, np.column_stack([samples[:, :2], np.zeros(3)]))
    none = plan_markers(dataclasses.replace(_result(samples), samples=np.zeros((0, 3))), 3.0, None)
    assert "samples" not in {m.ns for m in none.markers}
