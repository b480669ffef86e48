"""A whole two-robot episode over Zenoh (a real estimator node, the planner node with one map per
target, each robot its own session and plan query) equals the in-process team episode; a robot that
disappears mid-episode leaves its teammate planning, degraded with the reason, on both sides."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from typing import Any

import pytest

from bridge.clients import ZenohEstimatorPort
from bridge.clients.team import ZenohTeamPort
from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.planner import PlannerNode
from bridge.nodes.planner_state import PlannerNodeConfig
from sim.episode import make_scene
from sim.local import LocalEstimator
from sim.report import strip_timing
from sim.settings import SystemConfig, system_config_from_mapping
from sim.team_episode import TeamConfig, run_team_episode
from sim.team_local import LocalTeam

pytestmark = [pytest.mark.bridge, pytest.mark.timeout(400)]
KEYS = ZenohSettings().keys


@pytest.fixture(scope="module")
def cfg(tmp_path_factory: Any) -> SystemConfig:
    cache = tmp_path_factory.mktemp("gt")
    return system_config_from_mapping(
        {"sim": {"cache_dir": str(cache)}, "episode": {"iterations": 3},
         "planner": {"n_samples": 10, "n_candidates": 36}}
    )  # fmt: skip


@pytest.fixture
def planner_node(endpoint: str, estimator: Any, cfg: SystemConfig) -> Iterator[str]:
    own = endpoint.replace("zenoh.sock", "planner.sock")
    node_cfg = PlannerNodeConfig(startup_wait_s=5.0, maps="target", joint_wait_s=0.5)
    node = PlannerNode(
        ZenohSettings(listen=(own,), connect=(endpoint,)), cfg.map, cfg.planner, node_config=node_cfg
    )
    stop = threading.Event()
    thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
    thread.start()
    deadline = time.monotonic() + 15.0
    while not (node.estimator_alive and node.link.session is not None):
        assert time.monotonic() < deadline, "the planner never came up"
        time.sleep(0.02)
    try:
        yield own
    finally:
        stop.set()
        thread.join(10.0)
        assert not thread.is_alive()


def _local(cfg: SystemConfig, team_cfg: TeamConfig, scene: Any) -> Any:
    est = LocalEstimator(cfg.estimator)
    return run_team_episode(
        cfg, team_cfg, est, LocalTeam(cfg.map, cfg.planner, est.belief_at), seed=2, scene=scene
    )


def _remote(cfg: SystemConfig, team_cfg: TeamConfig, scene: Any, endpoint: str, own: str) -> Any:
    settings = ZenohSettings(connect=(endpoint, own))
    with ExitStack() as stack:
        sessions = [stack.enter_context(open_session(settings)) for _ in range(team_cfg.robots + 1)]
        est = ZenohEstimatorPort(sessions[0], KEYS, "x", timeout_s=10.0)
        team = ZenohTeamPort(sessions[1:], KEYS, timeout_s=20.0, outcome_timeout_s=20.0)
        try:
            return run_team_episode(cfg, team_cfg, est, team, seed=2, scene=scene)
        finally:
            team.close()
            est.close()


def _plans(result: Any) -> list[Any]:
    return [
        [(r.get("chosen_pose"), r.get("degraded_reason")) for r in it["robots"]] for it in result.iterations
    ]


@pytest.mark.parametrize(
    "team_cfg", [TeamConfig(robots=2), TeamConfig(robots=2, leave=((1, 2),))], ids=["two", "one-leaves"]
)
def test_a_two_robot_episode_over_zenoh_equals_in_process(
    endpoint: str, planner_node: str, cfg: SystemConfig, team_cfg: TeamConfig
) -> None:
    scene = make_scene(cfg)
    try:
        local = _local(cfg, team_cfg, scene)
        remote = _remote(cfg, team_cfg, scene, endpoint, planner_node)
    finally:
        scene.close()
    assert _plans(remote) == _plans(local)
    assert remote.completeness == local.completeness
    assert strip_timing(remote.to_record()) == strip_timing(local.to_record())
    if team_cfg.leave:
        stay = remote.iterations[3]["robots"][0]
        assert stay["degraded"] and "ep-2-r1" in stay["degraded_reason"]
