"""The policy registry: one entry per policy, read by the planner, the config and the experiments."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from planner_helpers import moving_beliefs, shell_sets

from planner import POLICIES, ConfigError, Planner, PlannerConfig, Policy, PolicySpec, policy_names
from planner.policies import Selection, policy_help, policy_spec
from sim.errors import SimConfigError
from sim.experiments import METHOD_NAMES, method_overrides

SETS = shell_sets()
ROBOT = (2.2, 0.3, np.pi)
LIMITS = (1.5, 1.2)


def test_the_registry_names_every_config_policy_in_order() -> None:
    assert policy_names() == ("mc", "mean", "nonpredictive", "tracking", "random")
    assert set(policy_names()) == {p.value for p in Policy}
    assert all(isinstance(POLICIES[n], PolicySpec) and POLICIES[n].name == n for n in policy_names())
    assert policy_spec(Policy.MEAN) is POLICIES["mean"] and policy_spec("tracking") is POLICIES["tracking"]
    with pytest.raises(ConfigError, match="unknown policy 'greedy'"):
        policy_spec("greedy")
    for name in policy_names():
        assert f"{name}: " in policy_help()


def test_what_each_entry_declares_is_what_the_planner_does() -> None:
    current, predicted = moving_beliefs()
    for name, spec in POLICIES.items():
        r = Planner(PlannerConfig(n_samples=6)).plan_sets(
            SETS, current, predicted, ROBOT, LIMITS, 1.0, rng_seed=3, policy=name
        )
        scores = np.array([c.score for c in r.candidates])
        assert r.policy == name
        assert bool(np.isfinite(scores).any()) is spec.scores, name
        assert r.n_samples == {"samples": 6, "mean": 1, "none": 0}[spec.poses], name


def test_a_replaced_selector_is_what_chooses() -> None:
    # the selector is the only difference between policies that share scoring: swap it, the choice follows
    _, predicted = moving_beliefs()
    last = dataclasses.replace(POLICIES["mc"], select=lambda s: int(np.flatnonzero(s.allowed)[-1]))
    plan = Planner(PlannerConfig(n_samples=6))
    basis = plan._with_threshold(predicted)
    ours = plan._plan(SETS, basis, last, ROBOT, LIMITS, 1.0, np.random.default_rng(0))
    stock = plan._plan(SETS, basis, POLICIES["mc"], ROBOT, LIMITS, 1.0, np.random.default_rng(0))
    feasible = np.flatnonzero([c.feasible for c in ours.candidates])
    assert ours.best_index == feasible[-1] != stock.best_index


def test_selection_carries_the_inputs_a_selector_reads() -> None:
    s = Selection(
        scores=np.array([0.1, 0.9, 0.9]),
        allowed=np.array([True, True, True]),
        travel=np.array([0.0, 2.0, 1.0]),
        xy=np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]),
        center_xy=np.array([2.9, 0.0]),
        rng=np.random.default_rng(0),
    )
    assert POLICIES["mc"].select(s) == 2  # equal best scores -> least travel
    assert POLICIES["tracking"].select(s) == 2  # closest to the centre
    assert POLICIES["random"].select(s) in (0, 1, 2)


def test_experiment_method_names_come_from_the_registry() -> None:
    for name in policy_names():
        assert name in METHOD_NAMES and method_overrides(name) == {"policy": name}
    assert method_overrides("mc10") == {"policy": "mc", "n_samples": 10}
    for bad in ("mean10", "mcx", "greedy", "mc-3"):
        with pytest.raises(SimConfigError, match="unknown method"):
            method_overrides(bad)


def test_the_proxy_takes_plain_arguments_and_the_planner_takes_a_proxy() -> None:
    from planner.proxy import EllipsoidProxy

    cfg = PlannerConfig(n_samples=6, max_cluster_points=200, k_max_frontier=4)
    plain = EllipsoidProxy(
        k_frontier=(1, 4),
        k_occupied=(1, 20),
        reg_covar_m2=None,
        seed=0,
        warm_start=True,
        bic_tie_tol=20.0,
        em_max_iter=100,
        em_tol=1e-3,
        mvee_tol=1e-2,
        max_cluster_points=200,
    )
    a, b = plain.fit(SETS), EllipsoidProxy.from_config(cfg).fit(SETS)
    assert a.k_frontier == b.k_frontier <= 4 and a.k_occupied == b.k_occupied
    np.testing.assert_array_equal(a.frontier.centers, b.frontier.centers)
    current, predicted = moving_beliefs()
    args = (SETS, current, predicted, ROBOT, LIMITS, 1.0)
    injected = Planner(cfg, proxy=plain).plan_sets(*args, rng_seed=1)
    built = Planner(cfg).plan_sets(*args, rng_seed=1)
    assert injected.best_index == built.best_index and injected.expected_score == built.expected_score
    # the injected proxy is the one the planner fits: one cluster per set changes the plan's scores
    single = EllipsoidProxy.from_config(dataclasses.replace(cfg, k_max_frontier=1, k_max_occupied=1))
    coarse = Planner(cfg, proxy=single).plan_sets(*args, rng_seed=1)
    assert single.fit(SETS).k_frontier == 1
    assert not np.array_equal(
        [c.score for c in coarse.candidates], [c.score for c in built.candidates], equal_nan=True
    )
