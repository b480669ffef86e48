"""A plan carries the Monte Carlo samples it scored against (``PlanResult.samples``)."""

from __future__ import annotations

import numpy as np
import pytest
from planner_helpers import moving_beliefs, shell_sets

from estimator.belief import Belief
from planner import Planner, PlannerConfig, PlanResult

SETS = shell_sets()
ROBOT = (2.2, 0.3, np.pi)
LIMITS = (1.5, 1.2)


def _plan(policy: str, current: Belief, predicted: Belief, rng_seed: int | None, **cfg: object) -> PlanResult:
    return Planner(PlannerConfig(**cfg)).plan_sets(  # type: ignore[arg-type]
        SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=rng_seed, policy=policy
    )


@pytest.mark.parametrize("seed", [5, None])
def test_mc_samples_are_the_draws_of_the_plan_seed(seed: int | None) -> None:
    current, predicted = moving_beliefs()  # rng_seed None: the config's seed
    result = _plan("mc", current, predicted, seed, n_samples=12, seed=3)
    states = predicted.sample(np.random.default_rng(3 if seed is None else seed), 12)
    np.testing.assert_array_equal(result.samples[:, :2], states[:, :2])
    np.testing.assert_array_equal(result.samples[:, 2], predicted.sample_headings(states))
    assert result.samples.shape == (12, 3) and not result.samples.flags.writeable


def test_mean_carries_the_mean_and_unscored_policies_none() -> None:
    current, predicted = moving_beliefs()
    mean = _plan("mean", current, predicted, 0)
    np.testing.assert_array_equal(mean.samples[0, :2], predicted.position)
    assert mean.samples.shape == (1, 3) and mean.n_samples == 1
    for policy in ("tracking", "random"):
        assert _plan(policy, current, predicted, 0).samples.shape == (0, 3)


def test_pose_tracking_samples_are_map_poses() -> None:
    fm = np.array([0.0, 0.0, 0.5, 0.0, 0.3, 0.0, 0.15, -0.05, 0.4])
    fc = np.eye(9) * 1e-3
    belief = Belief(t=0.0, mean=fm[:4], cov=fc[:4, :4], q_c=0.01, full_mean=fm, full_cov=fc, q_yaw=0.05)
    predicted = belief.predict(1.0)
    result = _plan("mc", belief, predicted, 7, n_samples=9)
    # the map poses (object pose + anchor), not the object's: the map is what the candidates see
    np.testing.assert_array_equal(result.samples, predicted.sample_map_poses(9, np.random.default_rng(7)))
    assert not np.allclose(result.samples[:, :2], predicted.sample(np.random.default_rng(7), 9)[:, :2])
