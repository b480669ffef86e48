"""Planning inside the depth camera's range, and the fallback that looks at the object."""

from __future__ import annotations

import math

import numpy as np
import pytest
from planner_helpers import CAM, moving_beliefs, shell_sets

from mapping.geometry import invert_T, planar_T
from planner import ConfigError, Planner, PlannerConfig, PlanResult, VoxelSets
from planner.ellipsoids import Ellipsoids
from planner.reachability import feasible_mask
from planner.sensor_range import RangeRule, in_range_share, object_extent_m, usable_range_m

SETS = shell_sets()
#: a predictive spread whose paper ellipse (1.7 m + 2 sigma) lies beyond the camera's usable range
WIDE = 30.0
POLICIES = ("mc", "mean", "nonpredictive", "tracking", "random")


def _d_max(sets: VoxelSets = SETS) -> float:
    extent = object_extent_m(sets.frontier, sets.occupied, sets.resolution_m)
    return usable_range_m(CAM, extent, sets.resolution_m)


def _distances(result: PlanResult, center: np.ndarray) -> np.ndarray:
    xy = np.array([c.base_pose[:2] for c in result.candidates])
    return np.hypot(xy[:, 0] - center[0], xy[:, 1] - center[1])


def test_the_usable_range_is_max_depth_less_the_mapped_extent_and_one_voxel() -> None:
    extent = object_extent_m(SETS.frontier, SETS.occupied, SETS.resolution_m)
    radii = np.hypot(SETS.occupied[:, 0], SETS.occupied[:, 1])
    assert extent == pytest.approx(radii.max() + 0.015)
    assert _d_max() == pytest.approx(CAM.max_depth_m - extent - 0.03)
    empty = np.zeros((0, 3))
    assert object_extent_m(SETS.frontier, empty, 0.03) == pytest.approx(
        np.hypot(SETS.frontier[:, 0], SETS.frontier[:, 1]).max() + 0.015
    )
    assert object_extent_m(empty, empty, 0.03) == 0.0
    assert usable_range_m(CAM, 3.0, 0.03) == pytest.approx(CAM.min_depth_m + 3.0)  # floored


@pytest.mark.parametrize("rule", ["cap", "clip"])
@pytest.mark.parametrize("policy", POLICIES)
def test_the_range_rule_never_returns_a_view_beyond_range_when_one_in_range_exists(
    rule: str, policy: str
) -> None:
    current, predicted = moving_beliefs(WIDE)
    basis = current if policy == "nonpredictive" else predicted
    robot, limits = (float(basis.position[0]) + 2.0, float(basis.position[1]), math.pi), (1.5, 3.2)
    paper = Planner(PlannerConfig(range_rule="paper")).plan_sets(
        SETS, current, predicted, robot, limits, 1.0, rng_seed=3, policy=policy
    )
    assert _distances(paper, basis.position).min() > _d_max() + 0.1  # the paper's ring: all beyond
    result = Planner(PlannerConfig(range_rule=rule)).plan_sets(
        SETS, current, predicted, robot, limits, 1.0, rng_seed=3, policy=policy
    )
    assert not result.degraded
    assert np.all(_distances(result, basis.position) <= _d_max() + 1e-9)
    x, y, _ = result.best.base_pose
    assert math.hypot(x - basis.position[0], y - basis.position[1]) <= _d_max() + 1e-9


def test_cap_and_clip_leave_candidates_within_range_untouched() -> None:
    current, predicted = moving_beliefs()
    plans = [
        Planner(PlannerConfig(range_rule=r)).plan_sets(
            SETS, current, predicted, (2.2, 0.3, math.pi), (1.5, 1.2), 1.0
        )
        for r in ("paper", "cap", "clip")
    ]
    assert _distances(plans[0], predicted.position).max() < _d_max()
    poses = [[c.base_pose for c in p.candidates] for p in plans]
    assert poses[0] == poses[1] == poses[2]
    assert plans[0].best_index == plans[1].best_index == plans[2].best_index


def test_the_factor_counts_only_the_depth_span_within_range() -> None:
    ell = Ellipsoids.from_dual(np.zeros((1, 3)), np.eye(3)[None] * 0.1**2)
    T_cam_obj = np.stack([invert_T(planar_T(-d, 0.0, 0.0) @ CAM.T_base_cam) for d in (2.0, 2.5, 3.0)])
    depth = T_cam_obj[:, 2, 3][:, None] + 0.0  # the centre's depth in each view
    share = in_range_share(T_cam_obj, ell.dual, depth, CAM.max_depth_m)
    np.testing.assert_allclose(share[:, 0], [1.0, 0.5, 0.0], atol=1e-9)


def test_the_factor_weights_down_views_beyond_range_per_sample() -> None:
    current, predicted = moving_beliefs(WIDE)
    robot, limits = (float(predicted.position[0]) + 2.0, float(predicted.position[1]), math.pi), (9.0, 3.2)
    paper = Planner(PlannerConfig(range_rule="paper")).plan_sets(SETS, current, predicted, robot, limits, 1.0)
    factor = Planner(PlannerConfig(range_rule="factor")).plan_sets(
        SETS, current, predicted, robot, limits, 1.0
    )
    assert [c.base_pose for c in paper.candidates] == [c.base_pose for c in factor.candidates]
    gains = np.array([c.score for c in paper.candidates]) - np.array([c.score for c in factor.candidates])
    assert np.all(np.isfinite(gains)) and np.any(gains > 0)  # beyond-range frontier counted less


def test_an_unknown_range_rule_is_a_one_line_config_error() -> None:
    with pytest.raises(ConfigError, match="range_rule") as info:
        PlannerConfig(range_rule="nearest")  # type: ignore[arg-type]
    assert "\n" not in str(info.value) and "cap" in str(info.value)
    assert PlannerConfig(range_rule="paper").range_rule is RangeRule.PAPER  # type: ignore[arg-type]


def _axis_angle_deg(result: PlanResult, object_xy: np.ndarray) -> float:
    T = result.best.T_world_cam
    axis, cam = T[:2, 2], T[:2, 3]  # optical axis (camera z) and position, in the world plane
    to_obj = object_xy - cam
    cos = float(axis @ to_obj / (np.linalg.norm(axis) * np.linalg.norm(to_obj)))
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("start_yaw", [0.0, math.pi / 2, -2.5])
def test_the_fallback_looks_at_the_object_when_the_yaw_limit_allows(policy: str, start_yaw: float) -> None:
    current, predicted = moving_beliefs()
    basis = current if policy == "nonpredictive" else predicted
    robot = (6.0, -1.0, start_yaw)  # 4+ m away: no candidate within v_max*dt = 0.5 m
    result = Planner().plan_sets(
        SETS, current, predicted, robot, (0.5, math.pi), 1.0, rng_seed=0, policy=policy
    )
    assert result.degraded and "no candidate reachable" in result.degraded_reason
    assert "toward the object" in result.degraded_reason
    assert _axis_angle_deg(result, basis.position) < 10.0
    x, y, yaw = result.best.base_pose
    assert feasible_mask(np.array([[x, y]]), np.array([yaw]), robot, 0.5, math.pi, 1.0)[0]


def test_out_of_yaw_reach_the_fallback_turns_as_far_as_allowed_toward_the_object() -> None:
    current, predicted = moving_beliefs()
    robot, w_max = (6.0, -1.0, 0.0), 0.4  # the object is behind the robot: ~170 deg to turn
    result = Planner().plan_sets(SETS, current, predicted, robot, (0.5, w_max), 1.0, rng_seed=0)
    x, y, yaw = result.best.base_pose
    aim = math.atan2(predicted.position[1] - y, predicted.position[0] - x)
    assert abs(yaw - robot[2]) == pytest.approx(w_max)
    before = abs(math.remainder(aim - robot[2], 2 * math.pi))
    after = abs(math.remainder(aim - yaw, 2 * math.pi))
    assert after == pytest.approx(before - w_max)
