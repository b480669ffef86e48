"""Several robots on one target through the planner service (real sessions on Unix-socket loopback, a
real estimator node, the planner node in a thread): with ``maps = "target"`` every robot's frames of a
target are fused into one map, in whatever order they come; a plan request naming a team is answered
from one joint plan, equal to ``JointPlanner`` in process; a teammate that never asks leaves the
others planned, degraded with the reason."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.planner import PlannerNode
from bridge.nodes.planner_state import PlannerNodeConfig
from mapping import DepthFrame
from mapping.camera import Camera
from mapping.geometry import planar_T
from planner import JointConfig, JointPlanner, Planner, PlannerConfig, PlanRequest, RobotState

pytestmark = [pytest.mark.bridge, pytest.mark.timeout(240)]
KEYS = ZenohSettings().keys
PLANNER = PlannerConfig(n_candidates=24, n_samples=10)
JOINT_WAIT_S = 0.5


def _until(cond: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture
def planner_node(endpoint: str, estimator: Any) -> Iterator[tuple[PlannerNode, str]]:
    own = endpoint.replace("zenoh.sock", "planner.sock")
    cfg = PlannerNodeConfig(startup_wait_s=5.0, maps="target", joint_wait_s=JOINT_WAIT_S)
    node = PlannerNode(
        ZenohSettings(listen=(own,), connect=(endpoint,)), planner_config=PLANNER, node_config=cfg
    )
    stop = threading.Event()
    thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
    thread.start()
    try:
        _until(lambda: node.estimator_alive and node.link.session is not None, 15.0, "the planner")
        yield node, own
    finally:
        stop.set()
        thread.join(10.0)
        assert not thread.is_alive()


def _frames() -> tuple[list[tuple[float, np.ndarray]], list[DepthFrame]]:
    """Six fixes of a bunny moving along +x and a depth frame at each fix's time, from six azimuths."""
    from mua_bench.scenes import bunny_scene, render_depth

    scene, cam, rng = bunny_scene(), Camera(), np.random.default_rng(3)
    fixes, frames = [], []
    for k in range(6):
        t = float(k)
        T_world_obj = planar_T(0.3 * t, 0.0, 0.0)
        az = 1.05 * k
        T_obj_cam = planar_T(1.7 * np.cos(az), 1.7 * np.sin(az), az + np.pi) @ cam.T_base_cam
        fixes.append((t, T_world_obj[:2, 3] + rng.normal(0.0, 0.02, 2)))
        depth = render_depth(scene, cam, T_obj_cam)
        frames.append(DepthFrame(t_s=t, depth_m=depth, K=cam.K, T_world_cam=T_world_obj @ T_obj_cam, seq=k))
    return fixes, frames


def _map_arrays(node: PlannerNode, target_id: str) -> tuple[np.ndarray, np.ndarray, int]:
    vmap = node.frames.shared_maps[target_id].voxel_map
    return vmap.log_odds.copy(), vmap.labels.copy(), vmap.n_frames


def _feed(session: Any, node: PlannerNode, target_id: str, order: list[tuple[str, DepthFrame]]) -> None:
    """Send ``(robot, frame)`` in this order, each robot its own port, each frame fused before the next."""
    ports = {
        r: ZenohPlannerPort(session, KEYS, r, timeout_s=20.0, outcome_timeout_s=20.0, target_id=target_id)
        for r in dict.fromkeys(r for r, _ in order)
    }
    try:
        for robot_id, frame in order:
            assert ports[robot_id].integrate(frame) is not None, ports[robot_id].fusion
    finally:
        for port in ports.values():
            port.close()


def _fixes(
    session: Any, node: PlannerNode, targets: list[str], fixes: list[tuple[float, np.ndarray]]
) -> None:
    for target_id in targets:
        est = ZenohEstimatorPort(session, KEYS, target_id, timeout_s=10.0)
        try:
            for t, xy in fixes:
                est.update(t, xy)
        finally:
            est.close()
        # the frames are fused at the stream's beliefs, the same whatever order the frames come in
        _until(lambda: all(node.beliefs.exact(target_id, t) for t, _ in fixes), 10.0, "the belief stream")  # noqa: B023


def test_frames_of_two_robots_fused_in_either_order_give_the_same_map(
    endpoint: str, planner_node: tuple[PlannerNode, str]
) -> None:
    node, own = planner_node
    fixes, frames = _frames()
    a = [("ra", f) for f in frames[0::2]]
    b = [("rb", f) for f in frames[1::2]]
    interleaved = [x for pair in zip(a, b, strict=True) for x in pair]
    # the other target: every frame of robot b (t = 1, 3, 5) before robot a's (t = 0, 2, 4), so the
    # frames come out of time order (a robot's own frames keep their order: a seq below its highest
    # accepted one is a duplicate)
    reversed_b_first = [(r.replace("r", "s"), f) for r, f in b + a]
    with open_session(ZenohSettings(connect=(endpoint, own))) as session:
        _fixes(session, node, ["t1", "t2", "t3"], fixes)
        _feed(session, node, "t1", interleaved)
        _feed(session, node, "t2", reversed_b_first)
        _feed(session, node, "t3", [(r.replace("r", "u"), f) for r, f in a])  # robot a alone
    one, other, alone = _map_arrays(node, "t1"), _map_arrays(node, "t2"), _map_arrays(node, "t3")
    assert one[2] == other[2] == 6 and alone[2] == 3
    # The same labels everywhere; the float32 log-odds sums differ by rounding only (a + b + c in
    # another order), and a voxel whose evidence reaches a clamp could differ more (docs/multi-robot.md).
    assert np.array_equal(one[1], other[1])
    np.testing.assert_allclose(one[0], other[0], rtol=0, atol=1e-6)
    assert np.count_nonzero(one[1]) > np.count_nonzero(alone[1]), "robot b's frames must add to the map"
    assert node.counters["depth.fused"] == 15 and node.counters["maps_created"] >= 3
    assert set(node.robots) == {"ra", "rb", "sa", "sb", "ua"}
    assert node.robots["ra"].session is node.robots["rb"].session  # one map for the target


def _plan_in_threads(ports: dict[str, ZenohPlannerPort], requests: dict[str, PlanRequest]) -> dict[str, Any]:
    out: dict[str, Any] = {}

    def one(robot_id: str) -> None:
        out[robot_id] = (ports[robot_id].plan(requests[robot_id]), ports[robot_id].last_joint)

    threads = [threading.Thread(target=one, args=(r,)) for r in requests]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60.0)
    return out


def test_a_team_request_is_answered_from_one_joint_plan_and_a_missing_teammate_degrades_it(
    endpoint: str, planner_node: tuple[PlannerNode, str]
) -> None:
    node, own = planner_node
    fixes, frames = _frames()
    team = ("ra", "rb")
    poses = {"ra": (3.2, 0.3, np.pi), "rb": (1.8, 1.9, -np.pi / 2)}  # by the ring around the object
    requests = {
        r: PlanRequest(t_s=5.0, dt_s=1.0, robot_pose=poses[r], limits=(1.5, 1.6), rng_seed=11 + i, team=team,
                       target_id="t1")
        for i, r in enumerate(team)
    }  # fmt: skip
    with open_session(ZenohSettings(connect=(endpoint, own))) as session:
        _fixes(session, node, ["t1"], fixes)
        _feed(session, node, "t1", [("ra", f) for f in frames[0::2]] + [("rb", f) for f in frames[1::2]])
        reference_map = node.frames.shared_maps["t1"].voxel_map.copy()
        est = ZenohEstimatorPort(session, KEYS, "t1", timeout_s=10.0)
        current, predicted = est.belief_at(5.0), est.belief_at(6.0)
        est.close()
        ports = {r: ZenohPlannerPort(session, KEYS, r, timeout_s=20.0, target_id="t1") for r in (*team, "rc")}
        try:
            got = _plan_in_threads(ports, requests)
            # rc names a teammate (rd) that never asks: planned alone after the wait, degraded
            lone = PlanRequest(t_s=5.0, dt_s=1.0, robot_pose=poses["ra"], limits=(1.5, 1.6), rng_seed=11,
                               team=("rc", "rd"), target_id="t1")  # fmt: skip
            t0 = time.monotonic()
            alone, alone_joint = ports["rc"].plan(lone), ports["rc"].last_joint
            waited = time.monotonic() - t0
        finally:
            for port in ports.values():
                port.close()
    ref = JointPlanner(Planner(PLANNER), JointConfig(separation_m=1.0)).plan(
        reference_map,
        current,
        predicted,
        [RobotState(r, poses[r], (1.5, 1.6)) for r in team],
        1.0,
        rng_seed=11,
    )
    for r in team:
        result, joint = got[r]
        want = ref.by_id(r)
        assert result.best.base_pose == want.plan.best.base_pose and result.best_index == want.plan.best_index
        assert result.expected_score == want.plan.expected_score
        np.testing.assert_array_equal(
            [c.score for c in result.candidates], [c.score for c in want.plan.candidates]
        )
        assert (
            joint is not None and joint.team == team and joint.order == ref.order and joint.rank == want.rank
        )
        assert joint.joint_score == ref.joint_score and joint.missing == ()
        assert result.degraded == want.plan.degraded and not result.degraded
    a, b = (np.array(got[r][0].best.base_pose[:2]) for r in team)
    assert np.linalg.norm(a - b) >= 1.0, "teammates keep the separation"
    single = Planner(PLANNER).plan(
        reference_map, current, predicted, poses["ra"], (1.5, 1.6), 1.0, rng_seed=11
    )
    assert alone.degraded and "rd" in alone.degraded_reason and "no plan request" in alone.degraded_reason
    assert alone.best.base_pose == single.best.base_pose and alone.expected_score == single.expected_score
    assert alone_joint is not None and alone_joint.missing == ("rd",) and alone_joint.team == ("rc",)
    assert waited >= JOINT_WAIT_S  # it did wait for its teammate
    assert node.counters["plan.joint"] == 2 and node.counters["plan.joint_missing"] == 1
