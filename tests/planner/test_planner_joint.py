"""Joint planning of several robots on one target: one robot is today's planner bit for bit, a
teammate's view removes exactly the frontier it sees, robots keep the separation, bad input fails."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner import Planner, PlannerConfig, PlannerError
from planner.candidates import camera_poses
from planner.ellipsoids import Ellipsoids
from planner.joint import JointConfig, JointPlanner, RobotState
from planner.joint_score import segment_distance, view_terms
from planner.score import view_scores
from tests.planner.planner_helpers import CAM, moving_beliefs, shell_sets

CFG = PlannerConfig(n_samples=8, n_candidates=36)


def _same_plan(a, b) -> None:  # type: ignore[no-untyped-def]
    assert a.best_index == b.best_index
    assert a.best.base_pose == b.best.base_pose
    assert np.array_equal(a.best.T_world_cam, b.best.T_world_cam)
    assert a.expected_score == b.expected_score or (
        math.isnan(a.expected_score) and math.isnan(b.expected_score)
    )
    sa = np.array([c.score for c in a.candidates])
    sb = np.array([c.score for c in b.candidates])
    assert np.array_equal(sa, sb, equal_nan=True)
    assert [c.feasible for c in a.candidates] == [c.feasible for c in b.candidates]
    assert (a.degraded, a.degraded_reason, a.policy, a.n_samples) == (
        b.degraded, b.degraded_reason, b.policy, b.n_samples,
    )  # fmt: skip


@pytest.mark.parametrize("policy", ["mc", "mean", "nonpredictive", "tracking", "random"])
@pytest.mark.parametrize("limits", [(1.5, math.pi), (0.01, 0.01)])  # reachable; nothing reachable
def test_one_robot_is_the_single_planner_bit_for_bit(policy: str, limits: tuple[float, float]) -> None:
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    pose = (2.0, 0.4, math.pi)
    single = Planner(CFG).plan(sets, cur, pred, pose, limits, 1.0, rng_seed=5, policy=policy)
    joint = JointPlanner(Planner(CFG)).plan(
        sets, cur, pred, [RobotState("a", pose, limits)], 1.0, rng_seed=5, policy=policy
    )
    _same_plan(joint.robots[0].plan, single)
    assert joint.order == ("a",)
    assert joint.degraded == single.degraded


def _sphere(x: float, y: float, r: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    return np.array([x, y, 0.3]), np.eye(3) * r * r


def test_a_teammate_view_removes_exactly_the_frontier_it_sees() -> None:
    # view A at x=+1.7 looks along -x, view B at x=-1.7 along +x (camera 0.3 m up, 30 deg half-FOV):
    # A sees the three spheres near the origin, not the two behind it (x=2.3) nor the one 50 deg aside
    front = [_sphere(0.0, 0.0), _sphere(0.0, 0.3), _sphere(0.0, -0.3)]
    behind_a = [_sphere(2.3, 0.0), _sphere(2.3, 0.2)]
    aside = [_sphere(0.0, 2.0)]
    parts = front + behind_a + aside
    frontier = Ellipsoids.from_dual(np.array([c for c, _ in parts]), np.array([s for _, s in parts]))
    occ_c, occ_s = _sphere(0.3, 0.1, 0.08)
    occupied = Ellipsoids.from_dual(occ_c[None], occ_s[None])
    T_world_cam = camera_poses(np.array([[1.7, 0.0], [-1.7, 0.0]]), np.array([math.pi, 0.0]), CAM.T_base_cam)
    T_world_obj = np.eye(4)[None]
    terms = view_terms(T_world_cam, T_world_obj, frontier, occupied, CAM, 0.5, seen_min_weight=0.0)
    assert terms.seen[0, 0].tolist() == [True, True, True, False, False, False]
    assert terms.seen[1, 0].tolist() == [True, True, True, True, True, False]
    # B's plain score is the PB-NBV score; given A, exactly A's seen ellipsoids stop counting for B
    plain_b = view_scores(np.linalg.inv(T_world_cam[1])[None], frontier, occupied, CAM, 0.5)[0]
    assert terms.plain_scores()[1] == pytest.approx(plain_b, rel=1e-12)
    given_a = terms.marginal_scores(terms.seen[0])[1]
    gain_b = terms.gain[1, 0]
    assert given_a == pytest.approx(gain_b[3:].sum() - terms.occupied[1, 0], rel=1e-12)
    assert gain_b[:3].min() > 0 and gain_b[3:5].min() > 0  # the removed and the kept parts both matter
    # with the depth-order rule (weight >= 0.25) A sees only what ranks 1-3 of its depth order hold: the
    # occupied sphere (nearest, rank 1), then the first two front spheres (equal depths: input order)
    ranked = view_terms(T_world_cam, T_world_obj, frontier, occupied, CAM, 0.5, seen_min_weight=0.25)
    assert ranked.seen[0, 0].tolist() == [True, True, False, False, False, False]
    assert np.array_equal(ranked.gain, terms.gain)
    assert ranked.marginal_scores(ranked.seen[0])[1] == pytest.approx(
        gain_b[2:].sum() - terms.occupied[1, 0], rel=1e-12
    )


def test_later_robots_score_with_the_earlier_views_removed() -> None:
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    robots = [
        RobotState("a", (2.0, 0.5, math.pi), (1.5, math.pi)),
        RobotState("b", (-2.0, 0.0, 0.0), (1.5, math.pi)),
    ]
    jp = JointPlanner(Planner(CFG))
    out = jp.plan(sets, cur, pred, robots, 1.0, rng_seed=3)
    first, second = (out.by_id(i) for i in out.order)
    step, _ = jp._shared(sets, pred.with_min_speed(None), _spec("mc"), np.random.default_rng(3))
    assert step.terms is not None
    expected = step.terms.marginal_scores(step.terms.seen[first.plan.best_index])
    got = np.array([c.score for c in second.plan.candidates])
    allowed = ~np.isnan(got)
    assert np.allclose(got[allowed], expected[allowed], rtol=1e-12)
    # the first robot scores as alone, and is first because its single best is higher
    alone = np.array([c.score for c in first.plan.candidates])
    assert np.allclose(alone[~np.isnan(alone)], step.plain[~np.isnan(alone)], rtol=1e-12)
    assert first.single_score >= second.single_score
    assert out.joint_score == pytest.approx(first.plan.expected_score + second.plan.expected_score)


def _spec(name: str):  # type: ignore[no-untyped-def]
    from planner.policies import policy_spec

    return policy_spec(name)


@pytest.mark.parametrize("refine", [0, 3])
@pytest.mark.parametrize("seed", range(6))
def test_robots_never_choose_views_closer_than_the_separation(seed: int, refine: int) -> None:
    rng = np.random.default_rng(seed)
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    sep = 1.2
    jp = JointPlanner(Planner(CFG), JointConfig(separation_m=sep, refine_passes=refine))
    az = rng.uniform(-0.3, 0.3) + np.array([0.0, 0.25, -0.25])  # robots start close: the rule must bite
    robots = [
        RobotState(f"r{i}", (2.3 * math.cos(a), 2.3 * math.sin(a), a + math.pi), (2.5, math.pi))
        for i, a in enumerate(az)
    ]
    out = jp.plan(sets, cur, pred, robots, 1.0, rng_seed=seed)
    goals = {p.robot_id: np.array(p.plan.best.base_pose[:2]) for p in out.robots}
    starts = {r.robot_id: np.array(r.pose[:2]) for r in robots}
    for i, a in enumerate(out.order):
        for b in out.order[i + 1 :]:
            if not out.by_id(b).plan.degraded:
                assert np.hypot(*(goals[a] - goals[b])) >= sep
                assert segment_distance(goals[b][None], starts[a], goals[a])[0] >= sep
    # without the rule, the robots would have chosen views within the separation
    free = JointPlanner(Planner(CFG), JointConfig(separation_m=0.0)).plan(
        sets, cur, pred, robots, 1.0, rng_seed=seed
    )
    close = [np.array(p.plan.best.base_pose[:2]) for p in free.robots]
    assert min(np.hypot(*(close[i] - close[j])) for i in range(3) for j in range(i + 1, 3)) < sep


def test_a_blocked_robot_gets_the_fallback_with_a_reason() -> None:
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    robots = [
        RobotState("fast", (2.0, 0.0, math.pi), (1.5, math.pi)),
        RobotState("stuck", (-2.0, 0.0, 0.0), (0.01, 0.01)),
        RobotState("boxed", (1.9, 0.3, math.pi), (1.5, math.pi)),
    ]
    out = JointPlanner(Planner(CFG), JointConfig(separation_m=5.0)).plan(
        sets, cur, pred, robots, 1.0, rng_seed=1
    )
    first, second = out.order[:2]
    assert {first, second} == {"fast", "boxed"} and out.order[2] == "stuck"  # nothing reachable: last
    assert not out.by_id(first).plan.degraded
    assert "stuck: no candidate reachable" in out.degraded_reason
    assert f"{second}: every reachable candidate is within the separation" in out.degraded_reason
    stuck = out.by_id("stuck").plan.best.base_pose
    assert math.hypot(stuck[0] + 2.0, stuck[1]) <= 0.01 + 1e-9  # the fallback keeps its reach limits
    assert out.degraded and "\n" not in out.degraded_reason


def test_a_robot_with_nothing_reachable_falls_back_even_with_clear_candidates() -> None:
    # no separation, so every candidate is clear: the unreachable robot must still not be given one
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    robots = [
        RobotState("a", (2.0, 0.4, math.pi), (1.5, math.pi)),
        RobotState("b", (-3.0, 0.0, 0.0), (0.01, 0.01)),
    ]
    out = JointPlanner(Planner(CFG), JointConfig(separation_m=0.0)).plan(
        sets, cur, pred, robots, 1.0, rng_seed=3
    )
    stuck = out.by_id("b").plan
    assert stuck.degraded and "no candidate reachable" in stuck.degraded_reason
    assert math.hypot(stuck.best.base_pose[0] + 3.0, stuck.best.base_pose[1]) <= 0.01 + 1e-9
    assert not any(c.feasible for c in stuck.candidates) and not out.by_id("a").plan.degraded


def test_the_same_samples_serve_every_robot() -> None:
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    robots = [
        RobotState("a", (2.0, 0.5, math.pi), (1.5, math.pi)),
        RobotState("b", (-2.0, 0.0, 0.0), (1.5, math.pi)),
    ]
    a = JointPlanner(Planner(CFG)).plan(sets, cur, pred, robots, 1.0, rng_seed=9)
    b = JointPlanner(Planner(CFG)).plan(sets, cur, pred, robots, 1.0, rng_seed=9)
    for x, y in zip(a.robots, b.robots, strict=True):
        _same_plan(x.plan, y.plan)  # reproducible from the seed
    assert {p.plan.n_samples for p in a.robots} == {CFG.n_samples}


GOOD = RobotState("a", (2.0, 0.0, math.pi), (1.0, 1.0))


@pytest.mark.parametrize(
    ("robots", "match"),
    [
        ([], "non-empty"),
        (GOOD, "non-empty"),
        ([GOOD, replace(GOOD, pose=(1.0, 0.0, 0.0))], "duplicate robot_id 'a'"),
        ([replace(GOOD, pose=(math.nan, 0.0, 0.0))], "finite"),
        ([replace(GOOD, limits=(-1.0, 1.0))], "limits"),
        ([replace(GOOD, robot_id="")], "robot_id"),
        ([(2.0, 0.0, 0.0)], "RobotState"),
    ],
)
def test_bad_robots_are_one_line_errors(robots: object, match: str) -> None:
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    jp = JointPlanner(Planner(CFG))
    with pytest.raises(PlannerError, match=match) as info:
        jp.plan(sets, cur, pred, robots, 1.0)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("field", ["separation_m", "seen_min_area_px", "seen_min_weight"])
@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf, "1"])
def test_bad_joint_config_names_the_field(field: str, value: object) -> None:
    with pytest.raises(PlannerError, match=field):
        JointConfig(**{field: value})  # type: ignore[arg-type]


def test_object_pose_samples_match_the_single_planner() -> None:
    # the joint step draws its samples exactly as Planner does, so a robot alone in the joint scoring
    # sees the single planner's scores (up to summation order)
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    pose = (2.0, 0.4, math.pi)
    single = Planner(CFG).plan(sets, cur, pred, pose, (9.0, 9.0), 1.0, rng_seed=2)
    jp = JointPlanner(Planner(CFG))
    step, _ = jp._shared(sets, pred.with_min_speed(None), _spec("mc"), np.random.default_rng(2))
    assert np.allclose(step.plain, [c.score for c in single.candidates], rtol=1e-10)


@pytest.mark.parametrize("seed", range(3))
def test_the_planner_runs_the_measured_greedy(seed: int) -> None:
    # with the search after the greedy off, JointPlanner's choices are joint_search.greedy's on the same
    # step, so the brute-force comparison measures the planner itself
    from planner.joint import _allowed
    from planner.joint_score import JointProblem
    from planner.joint_search import greedy
    from planner.reachability import feasible_mask, travel_cost

    sets, (cur, pred) = shell_sets(), moving_beliefs()
    rng = np.random.default_rng(seed)
    robots = [
        RobotState(f"r{i}", (2.2 * math.cos(a), 2.2 * math.sin(a), a + math.pi), (2.0, math.pi))
        for i, a in enumerate(rng.uniform(-math.pi, math.pi, 3))
    ]
    jp = JointPlanner(Planner(CFG), JointConfig(refine_passes=0))
    out = jp.plan(sets, cur, pred, robots, 1.0, rng_seed=seed)
    step, _ = jp._shared(sets, pred.with_min_speed(None), _spec("mc"), np.random.default_rng(seed))
    assert step.terms is not None
    feasible = [feasible_mask(step.xy, step.yaw, r.pose, *r.limits, 1.0) for r in robots]
    problem = JointProblem(
        step.terms,
        step.xy,
        np.stack([_allowed(f, step) for f in feasible]),
        np.array([r.pose[:2] for r in robots]),
        1.0,
        np.stack([travel_cost(step.xy, step.yaw, r.pose) for r in robots]),
    )
    order, choice, score = greedy(problem)
    assert tuple(f"r{i}" for i in order) == out.order
    assert choice == tuple(out.by_id(f"r{i}").plan.best_index for i in order)
    assert score == pytest.approx(out.joint_score, rel=1e-12)


def test_refining_never_lowers_the_joint_score() -> None:
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    raised = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        robots = [
            RobotState(f"r{i}", (2.2 * math.cos(a), 2.2 * math.sin(a), a + math.pi), (2.0, math.pi))
            for i, a in enumerate(rng.uniform(-math.pi, math.pi, 3))
        ]
        plain = JointPlanner(Planner(CFG), JointConfig(refine_passes=0)).plan(
            sets, cur, pred, robots, 1.0, rng_seed=seed
        )
        ascent = JointPlanner(Planner(CFG), JointConfig(refine_passes=3, restarts=0)).plan(
            sets, cur, pred, robots, 1.0, rng_seed=seed
        )
        refined = JointPlanner(Planner(CFG)).plan(sets, cur, pred, robots, 1.0, rng_seed=seed)  # the default
        assert plain.order == refined.order == ascent.order
        tol = 1e-9 * abs(plain.joint_score)
        assert (
            refined.joint_score >= ascent.joint_score - tol and ascent.joint_score >= plain.joint_score - tol
        )
        raised += refined.joint_score > plain.joint_score + tol
    assert raised >= 1  # on this scene the search finds something the greedy missed


def test_restarts_close_the_gap_to_brute_force_on_small_instances() -> None:
    from mua_bench.joint import random_problem
    from planner.joint_search import BLOCKED, brute_force, greedy, improve, refine

    exact = {"ascent": 0, "restarts": 0}
    compared = 0
    for seed in range(40):
        problem = random_problem(seed, 2, 12)
        order, choice, _ = greedy(problem)
        best, top = brute_force(problem, order)
        if best is None or BLOCKED in choice:
            continue
        compared += 1
        ascent = improve(problem, order, choice, 3)[1]
        restarted = refine(problem, order, choice, 3, 3)[1]
        assert ascent - 1e-9 <= restarted <= top + 1e-9  # never below the ascent, never above the optimum
        exact["ascent"] += ascent >= top - 1e-9
        exact["restarts"] += restarted >= top - 1e-9
    assert compared >= 30 and exact["restarts"] > exact["ascent"]


def test_bad_refine_passes_is_a_config_error() -> None:
    for bad in (-1, 1.5, True):
        for name in ("refine_passes", "restarts"):
            with pytest.raises(PlannerError, match=name):
                JointConfig(**{name: bad})  # type: ignore[arg-type]


def test_every_robot_sees_the_single_planners_candidates_and_reach() -> None:
    # a tripwire for changes to Planner's candidates or reachability: the joint step must follow them
    sets, (cur, pred) = shell_sets(), moving_beliefs()
    robots = [RobotState("a", (2.0, 0.5, math.pi), (1.2, 1.0)), RobotState("b", (-2.0, 0.0, 0.0), (0.8, 2.0))]
    out = JointPlanner(Planner(CFG), JointConfig(separation_m=0.0)).plan(
        sets, cur, pred, robots, 1.0, rng_seed=4
    )
    for r in robots:
        single = Planner(CFG).plan(sets, cur, pred, r.pose, r.limits, 1.0, rng_seed=4)
        mine = out.by_id(r.robot_id).plan
        assert [c.base_pose for c in mine.candidates] == [c.base_pose for c in single.candidates]
        assert [c.feasible for c in mine.candidates] == [c.feasible for c in single.candidates]
        assert out.by_id(r.robot_id).single_score == pytest.approx(
            max(c.score for c in single.candidates if c.feasible), rel=1e-10
        )
