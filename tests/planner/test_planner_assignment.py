"""Robots to targets: the Hungarian assignment equals brute force on random small instances, the
greedy never beats it, and the re-assignment rule is a pure function of its inputs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner import PlannerError
from planner.assignment import (
    UNASSIGNED,
    Assignment,
    ReassignConfig,
    TargetStatus,
    assign_brute_force,
    assign_greedy,
    assign_optimal,
    reassign,
    value_of,
)

SHAPES = [(1, 1), (2, 2), (3, 2), (4, 2), (2, 3), (3, 3), (4, 3), (1, 3)]


@pytest.mark.parametrize(("R", "K"), SHAPES)
def test_hungarian_equals_brute_force_on_random_instances(R: int, K: int) -> None:
    rng = np.random.default_rng(R * 10 + K)
    for _ in range(25):
        G = rng.normal(size=(R, K)) * rng.uniform(0.1, 100.0)
        top = assign_brute_force(G)
        ours = assign_optimal(G)
        assert ours.value == pytest.approx(top.value, rel=1e-12, abs=1e-12)
        assert assign_greedy(G).value <= top.value + 1e-12
        served = {t for t in ours.target_of if t != UNASSIGNED}
        assert len(served) == min(R, K)  # R >= K: every target served; R < K: every robot alone
        assert UNASSIGNED not in ours.target_of


def test_greedy_can_lose_to_hungarian() -> None:
    G = np.array([[10.0, 9.0], [9.0, 0.0]])  # greedy takes 10 first and leaves 0
    assert assign_greedy(G).target_of == (0, 1) and assign_greedy(G).value == 10.0
    assert assign_optimal(G).target_of == (1, 0) and assign_optimal(G).value == 18.0


def test_extra_robots_go_where_their_marginal_team_value_is_highest() -> None:
    G = np.array([[10.0, 1.0], [9.0, 2.0], [8.0, 3.0]])

    def saturating(k: int, team: tuple[int, ...]) -> float:  # a second robot on target 0 adds little
        gains = sorted((G[r, k] for r in team), reverse=True)
        return float(gains[0] + 0.1 * sum(gains[1:])) if gains else 0.0

    ours = assign_optimal(G, saturating)
    assert ours.target_of.count(1) >= 1 and ours.target_of.count(0) >= 1
    assert ours.value == pytest.approx(value_of(ours.target_of, 2, saturating))
    assert ours.value <= assign_brute_force(G, saturating).value + 1e-12
    # the additive optimum would send both spare robots to target 0
    assert assign_optimal(G).target_of == (0, 0, 1)


def test_brute_force_enumerates_every_admissible_map() -> None:
    G = np.arange(6.0).reshape(3, 2)
    admissible = [m for m in itertools.product(range(2), repeat=3) if len(set(m)) == 2]
    assert assign_brute_force(G).value == max(
        value_of(m, 2, lambda k, t: float(G[list(t), k].sum())) for m in admissible
    )


ACTIVE = TargetStatus(500, 0.05)
CFG = ReassignConfig(complete_frontier_voxels=20, lost_cov_trace_m2=0.5)


def test_reassign_keeps_the_assignment_while_states_stay() -> None:
    G = np.array([[5.0, 1.0], [1.0, 5.0], [2.0, 2.0]])
    first, states, why = reassign(None, None, G, [ACTIVE, ACTIVE], CFG)
    assert why == "no assignment for these robots yet" and states == ("active", "active")
    again, states2, why2 = reassign(first, states, G * 0.0 + 7.0, [TargetStatus(400, 0.1), ACTIVE], CFG)
    assert again is first and why2 == "" and states2 == states  # new gains alone do not churn


@pytest.mark.parametrize(
    ("status", "state"), [(TargetStatus(20, 0.05), "complete"), (TargetStatus(500, 0.6), "lost"),
                          (TargetStatus(500, float("nan")), "lost"), (TargetStatus(5, 0.9), "lost")],
)  # fmt: skip
def test_reassign_moves_robots_off_a_complete_or_lost_target(status: TargetStatus, state: str) -> None:
    G = np.array([[5.0, 1.0], [1.0, 5.0], [2.0, 2.0]])
    first, states, _ = reassign(None, None, G, [ACTIVE, ACTIVE], CFG)
    assert 1 in first.target_of
    moved, states2, why = reassign(first, states, G, [ACTIVE, status], CFG)
    assert states2 == ("active", state) and why == f"target 1 {state}"
    assert moved.target_of == (0, 0, 0)  # every robot on the one active target
    # the same inputs give the same answer (a pure function)
    assert reassign(first, states, G, [ACTIVE, status], CFG) == (moved, states2, why)


def test_reassign_with_no_active_target_leaves_every_robot_idle() -> None:
    done = TargetStatus(0, 0.01)
    out, states, why = reassign(None, None, np.ones((2, 2)), [done, done], CFG)
    assert out.target_of == (UNASSIGNED, UNASSIGNED) and states == ("complete", "complete")
    assert "no active target" in why


def test_reassign_when_the_team_changes() -> None:
    old = Assignment((0, 1), 2.0, "hungarian")
    out, _, why = reassign(old, ("active", "active"), np.ones((3, 2)), [ACTIVE, ACTIVE], CFG)
    assert len(out.target_of) == 3 and why == "no assignment for these robots yet"


@pytest.mark.parametrize("gain", [np.zeros((0, 2)), np.zeros((2, 0)), np.array([[np.nan, 1.0]]), np.zeros(3)])
def test_bad_gains_are_one_line_errors(gain: np.ndarray) -> None:
    with pytest.raises(PlannerError, match="gain") as info:
        assign_optimal(gain)
    assert "\n" not in str(info.value)


def test_bad_reassign_inputs_are_errors() -> None:
    with pytest.raises(PlannerError, match="statuses"):
        reassign(None, None, np.ones((2, 2)), [ACTIVE], CFG)
    with pytest.raises(PlannerError, match="lost_cov_trace_m2"):
        ReassignConfig(lost_cov_trace_m2=0.0)
    with pytest.raises(PlannerError, match="complete_frontier_voxels"):
        ReassignConfig(complete_frontier_voxels=-1)
