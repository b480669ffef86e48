"""Several targets in process (real pybullet, GTSAM and planner): one target is the team episode bit for
bit; the assignment made inside the episode is the brute-force optimum of that step's gain matrix; a
target whose map is complete releases its robot to the other; bad team tables are one-line errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.assignment import assign_brute_force
from sim.episode import make_scene
from sim.errors import SimConfigError
from sim.local import LocalEstimator
from sim.report import strip_timing
from sim.settings import SystemConfig, system_config_from_mapping
from sim.team_episode import TeamConfig, run_team_episode, team_from_table
from sim.team_local import LocalTeam
from sim.team_targets import run_targets

ONLY_HERE = ("targets", "assignment")  # record keys only a several-target run has


def _cfg(cache: Path) -> SystemConfig:
    return system_config_from_mapping(
        {"sim": {"cache_dir": str(cache)}, "episode": {"iterations": 3}, "planner": {"n_samples": 10}}
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory: Any) -> Any:
    cfg = _cfg(tmp_path_factory.mktemp("gt"))
    sc = make_scene(cfg)
    yield cfg, sc
    sc.close()


def _common(record: dict[str, Any]) -> dict[str, Any]:
    out = {
        k: v
        for k, v in strip_timing(record).items()
        if k not in ("robots", "coordinated", "targets", "labels")
    }
    out["iterations"] = [{k: v for k, v in it.items() if k not in ONLY_HERE} for it in out["iterations"]]
    return out


def test_one_target_is_the_team_episode_bit_for_bit(scene: Any) -> None:
    cfg, sc = scene
    est = LocalEstimator(cfg.estimator)
    team = LocalTeam(cfg.map, cfg.planner, est.belief_at)
    today = run_team_episode(cfg, TeamConfig(robots=2), est, team, seed=3, episode_id="e", scene=sc)
    mine = run_targets(cfg, TeamConfig(robots=2, targets=1), sc, 3, "e")
    assert _common(mine.to_record()) == _common(today.to_record())
    np.testing.assert_array_equal(mine.revealed_centers, today.revealed_centers)


def test_the_assignment_is_the_brute_force_optimum_of_the_steps_gains(scene: Any) -> None:
    cfg, sc = scene
    out = run_targets(cfg, TeamConfig(robots=3, targets=2), sc, 5, "e")
    made = [it["assignment"] for it in out.iterations[1:] if it["assignment"]["gain"] is not None]
    assert made, "the first planning step assigns"
    for a in made:
        best = assign_brute_force(np.array(a["gain"]))
        assert a["value"] == pytest.approx(best.value, abs=1e-12)
        assert sorted(set(a["target_of"])) == [0, 1]  # R >= K: every target served
    for it in out.iterations[1:]:
        for j, target in enumerate(it["targets"]):
            served = [r for r, t in enumerate(it["assignment"]["target_of"]) if t == j]
            assert [r["robot_id"] for r in target["robots"] if r["present"]] == [f"e-r{r}" for r in served]


def test_a_target_whose_map_is_complete_releases_its_robot(scene: Any) -> None:
    cfg, sc = scene
    base = run_targets(cfg, TeamConfig(robots=2, targets=2), sc, 1, "e")
    f1, f2 = (np.array(it["assignment"]["frontier_voxels"]) for it in base.iterations[1:3])
    j = int(np.argmin(f2))
    threshold = int(f2[j])
    assert threshold < int(f1.min()), (f1, f2)  # complete at step 2, not at step 1
    other = 1 - j
    out = run_targets(cfg, TeamConfig(robots=2, targets=2, complete_frontier_voxels=threshold), sc, 1, "e")
    step1, step2 = (it["assignment"] for it in out.iterations[1:3])
    assert step1["target_of"] == base.iterations[1]["assignment"]["target_of"]
    assert step2["states"][j] == "complete" and step2["states"][other] == "active"
    assert step2["target_of"] == [other, other] and f"target {j} complete" in step2["reason"]
    idle = out.iterations[2]["targets"][j]
    assert idle["n_depth_points"] == 0 and "chosen_pose" not in idle  # nobody looks at it any more
    assert idle["completeness"] == out.iterations[1]["targets"][j]["completeness"]


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ({"targets": 0}, "team.targets"),
        ({"robots": 2, "targets": 3}, "at most team.robots"),
        ({"targets": 2, "assignment": "auction"}, "team.assignment"),
        ({"targets": 2, "target_spacing_m": -1.0}, "team.target_spacing_m"),
        ({"targets": 2, "lost_cov_trace_m2": 0}, "lost_cov_trace_m2"),
        ({"targets": 2, "complete_frontier_voxels": -3}, "complete_frontier_voxels"),
        ({"targets": "2"}, "team.targets"),
        ({"targets": 2, "target": 1}, "team.target: unknown key"),
        ({"targets": 2, "leave": [[1, 2]]}, "team.leave"),
    ],
)
def test_bad_team_tables_are_one_line_errors(table: dict[str, Any], words: str) -> None:
    with pytest.raises(SimConfigError) as err:
        team_from_table(table)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_team_episode_refuses_several_targets(scene: Any) -> None:
    cfg, _ = scene
    est = LocalEstimator(cfg.estimator)
    with pytest.raises(SimConfigError, match="a port per target"):
        run_team_episode(
            cfg, TeamConfig(targets=2), est, LocalTeam(cfg.map, cfg.planner, est.belief_at), seed=0
        )


def test_fixed_pairing_never_moves(scene: Any) -> None:
    cfg, sc = scene
    out = run_targets(
        cfg, dataclasses.replace(TeamConfig(robots=2, targets=2), assignment="fixed"), sc, 1, "e"
    )
    assert all(it["assignment"]["target_of"] == [0, 1] for it in out.iterations[1:])


def test_the_multi_target_preset_pairs_assignment_with_fixed_pairing() -> None:
    from sim.experiments import base_config, plan_runs
    from sim.presets import PRESETS

    exp = PRESETS["multi-target"]
    runs = plan_runs(exp, base_config(exp), seeds=2)
    teams = {(r.setting, r.method): team_from_table(r.team) for r in runs}
    assert set(teams) == {(s, m) for s in ("K2-assignment", "K2-fixed") for m in ("mc40", "nonpredictive")}
    assert all(t.robots == 2 and t.targets == 2 for t in teams.values())
    assert {t.assignment for (s, _), t in teams.items() if s == "K2-fixed"} == {"fixed"}
    assert {t.assignment for (s, _), t in teams.items() if s == "K2-assignment"} == {"hungarian"}
