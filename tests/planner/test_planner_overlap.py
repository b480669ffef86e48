"""Registration-aware selection: expected overlap with the known surface and the min_overlap rule."""

from __future__ import annotations

import numpy as np
import pytest
from planner_helpers import CAM, moving_beliefs, shell_sets

from mapping.geometry import planar_T_batch
from planner import ConfigError, Planner, PlannerConfig, VoxelSets
from planner.proxy import EllipsoidProxy
from planner.score import expected_overlap

SETS = shell_sets()  # occupied where x > 0.1 (the +x side), frontier in a band below it
ROBOT = (2.2, 0.3, np.pi)
LIMITS = (3.0, 3.2)  # everything reachable: the selection rule alone decides


def _overlaps(result: object, predicted: object, n: int = 12, seed: int = 5) -> np.ndarray:
    states = predicted.sample(np.random.default_rng(seed), n)  # type: ignore[attr-defined]
    T_world_obj = planar_T_batch(states[:, :2], predicted.sample_headings(states))  # type: ignore[attr-defined]
    proxy = EllipsoidProxy.from_config(PlannerConfig()).fit(SETS)
    T_world_cam = np.stack([c.T_world_cam for c in result.candidates])  # type: ignore[attr-defined]
    return expected_overlap(T_world_cam, T_world_obj, proxy.frontier, proxy.occupied, CAM, 0.5)


def test_overlap_is_a_fraction_and_larger_facing_the_seen_side() -> None:
    current, predicted = moving_beliefs()
    result = Planner(PlannerConfig(n_samples=12)).plan_sets(
        SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=5, policy="mc"
    )
    ov = _overlaps(result, predicted)
    assert np.all((ov >= 0.0) & (ov <= 1.0))
    xs = np.array([c.base_pose[0] for c in result.candidates]) - predicted.position[0]
    assert ov[xs > 0.5].mean() > ov[xs < -0.5].mean() + 0.2  # +x cameras see the occupied half


def test_min_overlap_keeps_only_overlapping_candidates() -> None:
    current, predicted = moving_beliefs()
    plain = Planner(PlannerConfig(n_samples=12)).plan_sets(
        SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=5, policy="mc"
    )
    ov = _overlaps(plain, predicted)
    target = 0.5
    assert ov[plain.best_index] < target  # the plain score prefers the unseen side
    aware = Planner(PlannerConfig(n_samples=12, min_overlap=target)).plan_sets(
        SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=5, policy="mc"
    )
    assert ov[aware.best_index] >= target
    scores = np.array([c.score for c in aware.candidates])
    ok = ov >= target
    assert aware.best_index == int(np.flatnonzero(ok)[np.argmax(scores[ok])])
    # Scores themselves are unchanged: only the selection is constrained.
    assert np.array_equal(scores, np.array([c.score for c in plain.candidates]), equal_nan=True)


def test_no_known_surface_falls_back_to_the_plain_choice() -> None:
    current, predicted = moving_beliefs()
    frontier_only = VoxelSets(SETS.frontier, np.zeros((0, 3)), SETS.resolution_m)
    plain = Planner(PlannerConfig(n_samples=12)).plan_sets(
        frontier_only, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=5, policy="mc"
    )
    aware = Planner(PlannerConfig(n_samples=12, min_overlap=0.9)).plan_sets(
        frontier_only, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=5, policy="mc"
    )
    assert aware.best_index == plain.best_index


@pytest.mark.parametrize("value", [-0.1, 1.0, float("nan")])
def test_bad_min_overlap_is_a_config_error(value: float) -> None:
    with pytest.raises(ConfigError, match="min_overlap"):
        PlannerConfig(min_overlap=value)
