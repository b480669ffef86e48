"""The sequential greedy against the exhaustive optimum on seeded random small instances (same joint
score, same separation rules); the gap statistics live in docs/multi-robot.md, not here."""

from __future__ import annotations

import numpy as np
import pytest

from mua_bench.joint import random_problem
from planner.joint_score import JointProblem, paths_to, segment_distance
from planner.joint_search import (
    BLOCKED,
    admissible,
    brute_force,
    exhaustive,
    gain_order,
    greedy,
    improve,
    joint_score,
    values_at,
)


@pytest.mark.parametrize(("n_robots", "n_candidates"), [(2, 6), (3, 5)])
@pytest.mark.parametrize("seed", range(4))
def test_the_pruned_search_is_the_true_maximum(n_robots: int, n_candidates: int, seed: int) -> None:
    problem = random_problem(seed, n_robots, n_candidates, n_samples=4)
    order = gain_order(problem)
    best, top = brute_force(problem, order)
    plain_best, plain_top = exhaustive(problem, order)
    assert (best is None) == (plain_best is None)
    if best is not None:
        assert top == pytest.approx(plain_top, rel=1e-12, abs=1e-9)
        assert joint_score(problem, order, best) == top


@pytest.mark.parametrize(("n_robots", "n_candidates"), [(2, 16), (3, 12)])
def test_the_greedy_never_beats_the_optimum_and_keeps_the_rules(n_robots: int, n_candidates: int) -> None:
    compared = 0
    for seed in range(12):
        problem = random_problem(100 + seed, n_robots, n_candidates)
        order, choice, score = greedy(problem)
        assert sorted(order) == list(range(n_robots))
        if BLOCKED in choice:
            continue
        for p, c in enumerate(choice):  # every greedy choice is admissible where it was made
            assert problem.selectable(order, choice[:p])[c]
        best, top = brute_force(problem, order)
        assert best is not None  # the greedy's tuple is one of the admissible ones
        assert score <= top + 1e-9 * max(1.0, abs(top))
        assert score == joint_score(problem, order, choice)
        compared += 1
    assert compared >= 6


def test_segment_and_path_distances_in_closed_form() -> None:
    pts = np.array([[0.0, 1.0], [-1.0, 0.0], [3.0, 4.0], [1.0, 0.0]])
    d = segment_distance(pts, np.array([0.0, 0.0]), np.array([2.0, 0.0]))
    assert np.allclose(d, [1.0, 1.0, np.hypot(1.0, 4.0), 0.0])
    assert np.allclose(segment_distance(pts[:1], np.zeros(2), np.zeros(2)), [1.0])  # a point
    # the distance of (1, 1) to the paths (0, 0) -> goal
    goals = np.array([[2.0, 0.0], [0.0, 0.0], [-1.0, 0.0]])
    assert np.allclose(paths_to(goals, np.zeros(2), np.array([1.0, 1.0])), [1.0, np.sqrt(2), np.sqrt(2)])


@pytest.mark.parametrize("n_robots", [2, 3])
def test_coordinate_ascent_lies_between_the_greedy_and_the_optimum(n_robots: int) -> None:
    for seed in range(6):
        problem = random_problem(200 + seed, n_robots, 10)
        order, choice, score = greedy(problem)
        if BLOCKED in choice:
            continue
        better, value = improve(problem, order, choice)
        assert admissible(problem, order, better)
        assert score <= value <= brute_force(problem, order)[1] + 1e-9 * max(1.0, abs(value))
        assert value == joint_score(problem, order, better)


def _unblocked(seed: int) -> tuple[object, tuple[int, ...], tuple[int, ...]]:
    while True:  # the first instance from ``seed`` on where the greedy places every robot
        problem = random_problem(seed, 3, 10)
        order, choice, _ = greedy(problem)
        if BLOCKED not in choice:
            return problem, order, choice
        seed += 1000


@pytest.mark.parametrize("seed", range(4))
def test_the_vectorized_replacement_scores_are_the_joint_scores(seed: int) -> None:
    problem, order, choice = _unblocked(300 + seed)
    assert isinstance(problem, JointProblem)
    for p in range(3):
        values, mask = values_at(problem, order, choice, p)
        for c in range(10):
            trial = [*choice[:p], c, *choice[p + 1 :]]
            assert mask[c] == admissible(problem, order, trial)
            assert values[c] == pytest.approx(joint_score(problem, order, trial), rel=1e-10, abs=1e-9)
