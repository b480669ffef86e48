"""The planner facade: policies, Monte Carlo expectation, fallback, determinism and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from planner_helpers import CAM, moving_beliefs, shell_sets

from estimator.belief import Belief
from mapping.geometry import planar_T_batch
from planner import ConfigError, InvalidInputError, Planner, PlannerConfig, PlanResult, Policy, VoxelSets
from planner.proxy import EllipsoidProxy
from planner.score import expected_scores

SETS = shell_sets()
ROBOT = (2.2, 0.3, np.pi)
LIMITS = (1.5, 1.2)


def _scores(r: PlanResult) -> np.ndarray:
    return np.array([c.score for c in r.candidates])


def _plan(policy: str, current: Belief, predicted: Belief, seed: int = 0, **cfg: object) -> PlanResult:
    return Planner(PlannerConfig(**cfg)).plan_sets(  # type: ignore[arg-type]
        SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=seed, policy=policy
    )


def test_mc_expected_scores_are_the_average_over_the_same_samples_for_every_candidate() -> None:
    current, predicted = moving_beliefs()
    result = _plan("mc", current, predicted, seed=5, n_samples=12)
    states = predicted.sample(np.random.default_rng(5), 12)
    T_world_obj = planar_T_batch(states[:, :2], predicted.sample_headings(states))
    feasible = np.array([c.feasible for c in result.candidates])
    T_world_cam = np.stack([c.T_world_cam for c in result.candidates])[feasible]
    proxy = EllipsoidProxy.from_config(PlannerConfig(n_samples=12)).fit(SETS)
    manual = expected_scores(T_world_cam, T_world_obj, proxy.frontier, proxy.occupied, CAM, 0.5).mean(axis=1)
    np.testing.assert_allclose(_scores(result)[feasible], manual, rtol=1e-12)
    assert np.all(np.isnan(_scores(result)[~feasible]))
    assert result.best_index == int(np.flatnonzero(feasible)[np.argmax(manual)])
    assert result.expected_score == pytest.approx(manual.max())
    assert result.n_samples == 12 and result.policy == "mc" and not result.degraded


def test_zero_predictive_covariance_makes_mc_equal_mean_exactly() -> None:
    current = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.zeros((4, 4)))
    predicted = current.predict(1.0)
    mc, mean = _plan("mc", current, predicted), _plan("mean", current, predicted)
    assert mc.best_index == mean.best_index
    np.testing.assert_array_equal(_scores(mc), _scores(mean))


def test_mc_and_mean_differ_under_real_uncertainty() -> None:
    current, predicted = moving_beliefs(cov_scale=4.0)
    mc, mean = _plan("mc", current, predicted), _plan("mean", current, predicted)
    assert not np.allclose(_scores(mc), _scores(mean), equal_nan=True)
    assert mean.n_samples == 1


def test_nonpredictive_is_the_mc_pipeline_on_the_current_belief() -> None:
    current, predicted = moving_beliefs()
    nonpred = _plan("nonpredictive", current, predicted, seed=3)
    mc_on_current = _plan("mc", current, current, seed=3)
    np.testing.assert_array_equal(_scores(nonpred), _scores(mc_on_current))
    centre = np.mean([c.base_pose[:2] for c in nonpred.candidates], axis=0)
    np.testing.assert_allclose(centre, current.position, atol=1e-9)
    mc_centre = np.mean([c.base_pose[:2] for c in _plan("mc", current, predicted).candidates], axis=0)
    np.testing.assert_allclose(mc_centre, predicted.position, atol=1e-9)


def test_tracking_picks_the_feasible_candidate_closest_to_the_predicted_position() -> None:
    # anisotropic prediction: the ellipse is far from a circle, so distances to the centre differ
    current = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.diag([0.2, 0.01, 0.1, 0.001]), q_c=0.01)
    predicted = current.predict(1.0)
    result = _plan("tracking", current, predicted)
    xy = np.array([c.base_pose[:2] for c in result.candidates])
    feasible = np.array([c.feasible for c in result.candidates])
    dist = np.where(feasible, np.hypot(*(xy - predicted.position).T), np.inf)
    assert feasible.any() and not feasible.all()
    assert result.best_index == int(np.argmin(dist))
    assert np.all(np.isnan(_scores(result))) and np.isnan(result.expected_score)


def test_random_policy_is_uniform_over_feasible_and_reproducible_by_seed() -> None:
    current, predicted = moving_beliefs()
    picks = [_plan("random", current, predicted, seed=s).best_index for s in range(12)]
    again = [_plan("random", current, predicted, seed=s).best_index for s in range(12)]
    assert picks == again
    assert len(set(picks)) > 3
    feasible = {i for i, c in enumerate(_plan("random", current, predicted).candidates) if c.feasible}
    assert set(picks) <= feasible


def test_plans_are_deterministic_under_a_seed_and_vary_with_it() -> None:
    current, predicted = moving_beliefs()
    a, b = _plan("mc", current, predicted, seed=7), _plan("mc", current, predicted, seed=7)
    np.testing.assert_array_equal(_scores(a), _scores(b))
    assert a.best_index == b.best_index
    c = _plan("mc", current, predicted, seed=8)
    assert not np.array_equal(_scores(a), _scores(c))


def test_an_empty_feasible_set_falls_back_to_a_flagged_reachable_move() -> None:
    current, predicted = moving_beliefs()
    far = (6.0, 0.0, 0.0)
    planner = Planner()
    result = planner.plan_sets(SETS, current, predicted, far, (0.5, 0.3), 1.0, rng_seed=0)
    scores = _scores(result)
    assert result.degraded and "no candidate reachable" in result.degraded_reason
    assert not any(c.feasible for c in result.candidates)
    assert np.all(np.isfinite(scores))  # everything is scored to choose where to head
    assert result.best_index == int(np.argmax(scores))
    x, y, yaw = result.best.base_pose
    assert np.hypot(x - far[0], y - far[1]) == pytest.approx(0.5)
    assert abs(yaw - far[2]) <= 0.3 + 1e-12
    target = result.candidates[result.best_index].base_pose
    assert np.hypot(target[0] - x, target[1] - y) < np.hypot(target[0] - far[0], target[1] - far[1])
    assert result.best.feasible and np.isfinite(result.expected_score)
    tracking = planner.plan_sets(SETS, current, predicted, far, (0.5, 0.3), 1.0, policy="tracking")
    assert tracking.degraded and np.isnan(tracking.expected_score)


def test_an_empty_map_is_flagged_not_raised() -> None:
    current, predicted = moving_beliefs()
    empty = VoxelSets(np.zeros((0, 3)), np.zeros((0, 3)), 0.03)
    result = Planner().plan_sets(empty, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=0)
    assert result.degraded and "no frontier or occupied" in result.degraded_reason
    feasible = [c for c in result.candidates if c.feasible]
    assert all(c.score == 0.0 for c in feasible) and result.best.feasible


def test_timing_has_every_stage() -> None:
    current, predicted = moving_beliefs()
    timing = _plan("mc", current, predicted).timing_ms
    assert set(timing) == {"candidates", "clustering", "ellipsoids", "scoring", "total"}
    assert all(v >= 0 for v in timing.values())
    assert timing["total"] >= timing["clustering"] + timing["ellipsoids"]


@pytest.mark.parametrize(
    ("pose", "limits", "dt"),
    [
        ((np.nan, 0.0, 0.0), LIMITS, 1.0),
        ((0.0, 0.0), LIMITS, 1.0),
        (ROBOT, (-1.0, 1.0), 1.0),
        (ROBOT, LIMITS, 0.0),
        (ROBOT, LIMITS, float("inf")),
        ("abc", LIMITS, 1.0),
    ],
)
def test_bad_step_inputs_raise_one_line_errors_and_leave_the_planner_unchanged(
    pose: object, limits: object, dt: float
) -> None:
    current, predicted = moving_beliefs()
    planner = Planner()
    first = planner.plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=1)
    with pytest.raises(InvalidInputError) as info:
        planner.plan_sets(SETS, current, predicted, pose, limits, dt, rng_seed=1)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)
    reference = Planner()
    reference.plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=1)
    again = planner.plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=2)
    expected = reference.plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=2)
    np.testing.assert_array_equal(_scores(again), _scores(expected))
    assert first.best_index >= 0


def test_bad_policy_and_belief_are_rejected() -> None:
    current, predicted = moving_beliefs()
    with pytest.raises(ConfigError, match="unknown policy"):
        Planner().plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, policy="greedy")
    with pytest.raises(InvalidInputError, match="Belief"):
        Planner().plan_sets(SETS, current, "belief", ROBOT, LIMITS, 1.0)  # type: ignore[arg-type]


def test_config_validates_and_loads_from_toml_tables() -> None:
    from mua_config import ConfigFileError, from_mapping

    assert PlannerConfig(policy="tracking").policy is Policy.TRACKING  # type: ignore[arg-type]
    for bad in (
        {"n_samples": 0},
        {"alpha": 0.0},
        {"k_max_frontier": 0},
        {"candidate_shape": "square"},
        {"r_off_m": -1.0},
        {"policy": "greedy"},
        {"reg_covar_m2": -1.0},
        {"seed": -1},
        {"n_samples": 2.5},
        {"mvee_tol": 0.0},
    ):
        with pytest.raises(ConfigError) as info:
            PlannerConfig(**bad)  # type: ignore[arg-type]
        assert next(iter(bad)) in str(info.value)
    cfg = from_mapping(PlannerConfig, {"policy": "mean", "n_samples": 10, "camera": {"width": 640}})
    assert cfg.policy is Policy.MEAN and cfg.n_samples == 10 and cfg.camera.width == 640
    with pytest.raises(ConfigFileError, match="n_samples"):
        from_mapping(PlannerConfig, {"n_samples": "forty"})
    assert dataclasses.replace(cfg, seed=3).seed == 3


def test_bad_maps_seeds_and_voxel_sets_are_rejected() -> None:
    current, predicted = moving_beliefs()
    with pytest.raises(InvalidInputError, match="VoxelMap"):
        Planner().plan(object(), current, predicted, ROBOT, LIMITS, 1.0)
    with pytest.raises(InvalidInputError, match="rng_seed"):
        Planner().plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=-1)
    with pytest.raises(InvalidInputError, match=r"\(M, 3\)"):
        VoxelSets(np.zeros((4, 2)), np.zeros((0, 3)), 0.03)
    with pytest.raises(InvalidInputError, match="finite"):
        VoxelSets(np.full((2, 3), np.nan), np.zeros((0, 3)), 0.03)
    with pytest.raises(InvalidInputError, match="resolution"):
        VoxelSets(np.zeros((2, 3)), np.zeros((0, 3)), 0.0)


@pytest.mark.parametrize("policy", ["mc", "mean", "nonpredictive", "tracking"])
def test_translating_the_whole_world_changes_no_decision(policy: str) -> None:
    # object beliefs and robot moved together: the same samples (same covariance, same seed) shifted,
    # hence the same relative camera-object poses, scores and choice
    shift = np.array([3.25, -1.5])
    current, predicted = moving_beliefs()

    def moved(b: Belief) -> Belief:
        return Belief(
            b.t, b.mean + np.array([*shift, 0.0, 0.0]), b.cov, q_c=b.q_c, prev_heading_rad=b.prev_heading_rad
        )

    robot = (ROBOT[0] + shift[0], ROBOT[1] + shift[1], ROBOT[2])
    a = Planner().plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=4, policy=policy)
    b = Planner().plan_sets(
        SETS, moved(current), moved(predicted), robot, LIMITS, 1.0, rng_seed=4, policy=policy
    )
    assert a.best_index == b.best_index
    np.testing.assert_allclose(_scores(a), _scores(b), rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(np.array(b.best.base_pose[:2]) - a.best.base_pose[:2], shift, atol=1e-9)


def test_ring_candidates_and_border_blind_scoring_plan_too() -> None:
    current, predicted = moving_beliefs(cov_scale=3.0)
    ring = _plan("mc", current, predicted, candidate_shape="ring")
    radii = [np.hypot(*(np.array(c.base_pose[:2]) - predicted.position)) for c in ring.candidates]
    assert np.ptp(radii) < 1e-9 and ring.best.feasible
    exact = _plan("mc", current, predicted, seed=2)
    blind = _plan("mc", current, predicted, seed=2, exact_clipping=False)
    feasible = np.array([c.feasible for c in exact.candidates])
    # counting whole ellipses instead of their in-image part can only add frontier and occupied area
    assert not np.allclose(_scores(exact)[feasible], _scores(blind)[feasible])


def test_replanning_on_an_unchanged_map_reuses_the_ellipsoids_exactly() -> None:
    current, predicted = moving_beliefs()
    planner = Planner()
    first = planner.plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=3)
    retry = planner.plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=3)
    np.testing.assert_array_equal(_scores(first), _scores(retry))
    grown = VoxelSets(SETS.frontier[:-10], SETS.occupied, SETS.resolution_m)
    changed = planner.plan_sets(grown, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=3)
    assert not np.array_equal(_scores(first), _scores(changed), equal_nan=True)
    planner.reset()
    after_reset = planner.plan_sets(SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=3)
    np.testing.assert_array_equal(_scores(first), _scores(after_reset))  # reset == a fresh planner


@pytest.mark.parametrize(("reaction", "expected"), [("tracking", "tracking"), ("none", "mc")])
def test_an_inconsistent_belief_switches_to_tracking_only_when_asked(reaction: str, expected: str) -> None:
    current = Belief(
        0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.diag([0.2, 0.01, 0.1, 0.001]), q_c=0.01, consistency="high"
    )
    predicted = current.predict(1.0)
    result = _plan("mc", current, predicted, on_inconsistent=reaction, n_samples=5)
    assert str(getattr(result.policy, "value", result.policy)) == expected
    calm = dataclasses.replace(current, consistency="consistent")
    quiet = _plan("mc", calm, calm.predict(1.0), on_inconsistent=reaction, n_samples=5)
    assert str(getattr(quiet.policy, "value", quiet.policy)) == "mc"


def test_bad_reaction_is_a_one_line_error() -> None:
    with pytest.raises(ConfigError, match="on_inconsistent"):
        PlannerConfig(on_inconsistent="panic")
