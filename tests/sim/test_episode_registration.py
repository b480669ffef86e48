"""The episode loop with scan-to-map registration (real pybullet, real smoother, real planner)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from estimator.errors import TooOldError
from mapping.registration import RegistrationConfig
from sim.episode import EpisodeResult, run_episode
from sim.local import LocalPlanner, local_ports
from sim.ports import DepthFrame
from sim.report import strip_timing
from sim.settings import SystemConfig, system_config_from_mapping

REFERENCE = Path(__file__).parent / "data" / "episode_reference_pre_registration.json"


def _cfg(mode: str, trajectory: str = "cv_random", iterations: int = 3, **planner: Any) -> SystemConfig:
    return system_config_from_mapping(
        {
            "episode": {"iterations": iterations},
            "trajectory": {"kind": trajectory},
            "planner": {"n_samples": 10, **planner},
            "registration": {"mode": mode},
        }
    )


def _run(cfg: SystemConfig, seed: int = 1) -> EpisodeResult:
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner, cfg.registration)
    return run_episode(cfg, est, plan, seed=seed)


@pytest.mark.parametrize("trajectory", ["cv_random", "wiggle"])
def test_registration_off_reproduces_the_episode_recorded_before_registration(trajectory: str) -> None:
    ref = json.loads(REFERENCE.read_text())[trajectory]
    r = _run(_cfg("off", trajectory, range_rule="paper"))  # recorded with the paper's candidate rule
    assert r.completeness == ref["completeness"]
    assert r.completeness_estimated == ref["completeness_estimated"]
    assert [it.get("chosen_pose") for it in r.iterations] == ref["chosen_pose"]
    assert [it["belief_mean"] for it in r.iterations] == ref["belief_mean"]
    assert [it["estimated_object_pose"] for it in r.iterations] == ref["estimated_object_pose"]
    assert all("registration" not in it for it in r.iterations)


@pytest.fixture(scope="module")
def on_off() -> tuple[EpisodeResult, EpisodeResult]:
    return _run(_cfg("on", iterations=5), seed=0), _run(_cfg("off", iterations=5), seed=0)


def test_registration_on_tracks_heading_and_keeps_the_map_consistent(on_off: tuple) -> None:
    on, off = on_off
    regs = [it["registration"] for it in on.iterations]
    assert regs[0]["reason"] == "no_surface"  # nothing to register against before the first fusion
    accepted = [r for r in regs[1:] if r["accepted"]]
    assert len(accepted) >= 3
    head_on = np.median([it["pose_error"]["heading_deg"] for it in on.iterations[2:]])
    head_off = np.median([it["pose_error"]["heading_deg"] for it in off.iterations[2:]])
    assert head_on < 3.0 and head_on < head_off
    # The map is sharp: its aligned F-score at 2 cm close to the true-frame value, and above off's (the
    # recall-only completeness rewards off's smear, so it cannot show this).
    f_on, f_off = on.to_record(), off.to_record()
    assert f_on["fscore_aligned"][-1] > f_off["fscore_aligned"][-1]
    assert f_on["fscore_aligned"][-1] > f_on["fscore"][-1] - 5.0
    # Against the simulator's true map pose, every accepted registration is right.
    counts = on.to_record()["registration_outcomes"]
    assert counts["accepted_correct"] == len(accepted) and counts["accepted_wrong"] == 0
    scored = [it["registration_truth"] for it in on.iterations[1:] if "registration_truth" in it]
    assert len(scored) == sum(counts.values()) and all(s["position_m"] < 0.02 for s in scored if s["correct"])


def test_records_carry_the_three_completeness_values_and_pose_error(on_off: tuple) -> None:
    on, _ = on_off
    rec = on.to_record()
    for key in ("completeness", "completeness_estimated", "completeness_aligned"):
        assert len(rec[key]) == 6
    assert rec["final_completeness_aligned"] == rec["completeness_aligned"][-1]
    pairs = zip(rec["completeness_aligned"], rec["completeness_estimated"], strict=True)
    assert all(a >= e - 1e-9 for a, e in pairs)
    assert len(rec["position_error_m"]) == len(rec["heading_error_deg"]) == 6
    assert all(v is not None and v > 0 for v in rec["registration_ms"])
    json.dumps(rec)  # JSON-ready (no NaN from refused registrations)
    truth = on.iterations[3]["object_state"]
    est = on.iterations[3]["estimated_object_pose"]
    assert on.iterations[3]["pose_error"]["position_m"] == pytest.approx(
        math.hypot(est[0] - truth[0], est[1] - truth[1])
    )


def test_registration_on_is_reproducible() -> None:
    cfg = _cfg("on", "cv_random", iterations=2)
    a, b = _run(cfg, seed=4).to_record(), _run(cfg, seed=4).to_record()
    assert strip_timing(a) == strip_timing(b)


def test_registration_aware_keeps_overlap_and_differs_from_plain() -> None:
    plain = _run(_cfg("on", "cv_random", iterations=4), seed=2)
    aware = _run(_cfg("on", "cv_random", iterations=4, min_overlap=0.5), seed=2)
    chosen = [[it.get("chosen_pose") for it in r.iterations] for r in (plain, aware)]
    assert chosen[0] != chosen[1]


class _RefusingSink:
    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, t_s: float, pose: np.ndarray, cov: np.ndarray) -> None:
        self.calls += 1
        raise TooOldError("pose at t=0.0 is older than the window")


def test_a_pose_the_estimator_refuses_is_counted_and_the_frame_still_fused() -> None:
    cfg = _cfg("on", iterations=1)
    est, _ = local_ports(cfg.estimator, cfg.map, cfg.planner, cfg.registration)
    sink = _RefusingSink()
    planner = LocalPlanner(cfg.map, cfg.planner, est.belief_at, RegistrationConfig(mode="on"), sink)
    est.start_episode("e")
    planner.start_episode("e")
    for t in (-2.0, -1.0, 0.0):
        est.update(t, np.array([0.5 * t, 0.0]))
    from sim.episode import make_scene

    scene = make_scene(cfg)
    try:
        scene.world.set_object_pose(0.0, 0.0, 0.0)
        for k, (x, y) in enumerate(((1.7, 0.0), (1.2, 1.2))):
            scene.world.set_robot_pose(x, y, math.atan2(-y, -x))
            T = scene.world.T_world_cam()
            depth = scene.world.render_depth(T)
            out = planner.integrate(DepthFrame(t_s=0.0, depth_m=depth, K=cfg.camera.K, T_world_cam=T, seq=k))
            assert out is not None and out.stats.points_used > 0
    finally:
        scene.close()
    assert sink.calls == 1 and planner.pose_rejected == {"too_old": 1}
