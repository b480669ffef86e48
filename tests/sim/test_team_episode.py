"""The team episode in process (real pybullet, GTSAM and planner): one robot is ``run_episode`` bit for
bit; two coordinated robots keep the separation; a robot that leaves leaves its teammate planning,
degraded with the reason."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim.episode import make_scene, run_episode
from sim.local import LocalEstimator, local_ports
from sim.report import strip_timing
from sim.settings import SystemConfig, system_config_from_mapping
from sim.team_episode import TeamConfig, run_team_episode
from sim.team_local import LocalTeam

TEAM_KEYS = ("robots", "coordinated")  # labels and per-robot details only a team record has


def _cfg(cache: Path) -> SystemConfig:
    return system_config_from_mapping(
        {"sim": {"cache_dir": str(cache)}, "episode": {"iterations": 3}, "planner": {"n_samples": 10}}
    )


def team_ports(cfg: SystemConfig) -> tuple[LocalEstimator, LocalTeam]:
    est = LocalEstimator(cfg.estimator)
    return est, LocalTeam(cfg.map, cfg.planner, est.belief_at)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: Any) -> Any:
    cfg = _cfg(tmp_path_factory.mktemp("gt"))
    sc = make_scene(cfg)
    yield cfg, sc
    sc.close()


def _without_team(record: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in strip_timing(record).items() if k not in TEAM_KEYS and k != "episode_id"}
    out["iterations"] = [{k: v for k, v in it.items() if k != "robots"} for it in out["iterations"]]
    return out


def test_one_robot_is_the_single_robot_episode_bit_for_bit(scene: Any) -> None:
    cfg, sc = scene
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
    single = run_episode(cfg, est, plan, seed=4, scene=sc)
    e, team = team_ports(cfg)
    one = run_team_episode(cfg, TeamConfig(robots=1), e, team, seed=4, scene=sc)
    assert _without_team(one.to_record()) == _without_team(single.to_record())
    np.testing.assert_array_equal(one.revealed_centers, single.revealed_centers)


def test_two_coordinated_robots_keep_the_separation_and_see_more(scene: Any) -> None:
    cfg, sc = scene
    e, team = team_ports(cfg)
    two = run_team_episode(cfg, TeamConfig(robots=2), e, team, seed=4, scene=sc)
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
    single = run_episode(cfg, est, plan, seed=4, scene=sc)
    for it in two.iterations[1:]:
        a, b = (np.array(r["robot_pose"][:2]) for r in it["robots"])
        assert np.hypot(*(a - b)) >= 1.0  # the default separation
        assert all(not r["degraded"] for r in it["robots"]), [r["degraded_reason"] for r in it["robots"]]
    assert two.completeness[0] > single.completeness[0]  # two start views: more of the object at once
    assert two.final_completeness >= single.final_completeness
    assert two.to_record()["robots"] == 2 and two.to_record()["coordinated"] is True


def test_a_robot_that_leaves_leaves_its_teammate_planning_degraded(scene: Any) -> None:
    cfg, sc = scene
    e, team = team_ports(cfg)
    out = run_team_episode(cfg, TeamConfig(robots=2, leave=((1, 2),)), e, team, seed=4, scene=sc)
    it1, it2, it3 = out.iterations[1:]
    assert all(r["present"] for r in it1["robots"]) and not it1["robots"][0]["degraded"]
    for it in (it2, it3):
        stay, gone = it["robots"]
        assert stay["present"] and not gone["present"] and "chosen_pose" not in gone
        assert stay["degraded"] and "ep-4-r1" in stay["degraded_reason"]
        assert "no plan request" in stay["degraded_reason"]


def test_the_multi_robot_preset_plans_team_runs_and_refuses_a_bad_team_table() -> None:
    from mua_config import ConfigFileError
    from sim.errors import SimConfigError
    from sim.experiments import Setting, base_config, plan_runs
    from sim.presets import PRESETS

    exp = PRESETS["multi-robot"]
    runs = plan_runs(exp, base_config(exp), seeds=2)
    assert len(runs) == 7 * 3 * 2
    assert {(r.setting, r.team["robots"], r.team.get("coordinated", True)) for r in runs if r.team} == {
        ("R1", 1, True), ("R2-coordinated", 2, True), ("R2-independent", 2, False),
        ("R3-coordinated", 3, True), ("R3-independent", 3, False),
        ("R2-close-coordinated", 2, True), ("R2-close-independent", 2, False),
    }  # fmt: skip
    assert all("team" not in r.config for r in runs)  # not a system table: the config stays valid
    bad = dataclasses.replace(exp, settings=(Setting("x", {"team": {"robots": 2, "nope": 1}}),))
    with pytest.raises((SimConfigError, ConfigFileError), match=r"team\.nope"):
        plan_runs(bad, base_config(bad), seeds=1)
    with pytest.raises(SimConfigError, match="robots"):
        plan_runs(
            dataclasses.replace(exp, settings=(Setting("x", {"team": {"robots": 0}}),)), base_config(exp)
        )
