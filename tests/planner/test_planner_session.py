"""PlanningSession on a real VoxelMap fused from ray-cast depth of the bunny, and the bench smoke run."""

from __future__ import annotations

import numpy as np
import pytest
from planner_helpers import CAM

from estimator.belief import Belief
from mapping import Label, MapConfig
from mapping.geometry import planar_T
from mua_bench.planner import run
from mua_bench.scenes import bunny_scene, open3d_module, render_depth
from planner import InvalidInputError, Planner, PlannerConfig, PlanningSession, PlanRequest, object_pose


@pytest.fixture(scope="module")
def scene() -> object:
    return bunny_scene()


def _belief(x: float, y: float, heading: float) -> Belief:
    v = 0.5 * np.array([np.cos(heading), np.sin(heading)])
    return Belief(3.0, np.array([x, y, *v]), np.diag([0.01, 0.01, 0.004, 0.004]), q_c=0.01)


def test_object_pose_is_the_mean_position_and_nominal_heading() -> None:
    b = _belief(1.0, 2.0, 0.7)
    np.testing.assert_allclose(object_pose(b), planar_T(1.0, 2.0, 0.7), atol=1e-12)
    slow = Belief(0.0, np.array([1.0, 2.0, 0.0, 0.0]), np.eye(4) * 0.01, prev_heading_rad=-1.2)
    np.testing.assert_allclose(object_pose(slow), planar_T(1.0, 2.0, -1.2), atol=1e-12)


def test_session_fuses_in_the_estimated_object_frame_and_plans(scene: object) -> None:
    belief = _belief(1.5, -0.5, 0.4)
    T_world_obj = object_pose(belief)
    session = PlanningSession(MapConfig(), PlannerConfig(n_samples=10))
    for az in (0.0, 2.1):
        T_obj_cam = planar_T(1.7 * np.cos(az), 1.7 * np.sin(az), az + np.pi) @ CAM.T_base_cam
        T_world_cam = T_world_obj @ T_obj_cam
        depth = render_depth(scene, CAM, T_obj_cam)  # the bunny sits exactly where the belief says
        session.integrate(depth, CAM.K, T_world_cam, belief)
    occupied = session.voxel_map.centers(Label.OCCUPIED)
    assert occupied.shape[0] > 100
    # occupied voxels lie on the bunny (object frame), so the frame composition is right
    o3d = open3d_module()
    dist = scene.compute_distance(o3d.core.Tensor(occupied.astype(np.float32))).numpy()  # type: ignore[attr-defined]
    assert np.percentile(dist, 95) <= 0.03
    predicted = belief.predict(4.0)
    request = PlanRequest(t_s=0.0, dt_s=1.0, robot_pose=(3.0, -0.5, np.pi), limits=(1.0, 1.0), rng_seed=0)
    result = session.plan(request, belief, predicted)
    assert result.best.feasible and np.isfinite(result.expected_score)
    # the request form is the planner's eight-argument call on the session's map, to the last digit
    fresh = Planner(session.config)  # no warm-start state yet, like the session before its first plan
    direct = fresh.plan(session.voxel_map, belief, predicted, (3.0, -0.5, np.pi), (1.0, 1.0), 1.0, rng_seed=0)
    assert result.best_index == direct.best_index and result.expected_score == direct.expected_score
    scores = [[c.score for c in r.candidates] for r in (result, direct)]
    assert np.array_equal(scores[0], scores[1], equal_nan=True)
    with pytest.raises(InvalidInputError, match="PlanRequest"):
        session.plan(belief, belief, predicted)  # type: ignore[arg-type]
    session.reset()
    assert session.voxel_map.centers(Label.OCCUPIED).shape[0] == 0


def test_session_rejects_a_non_rigid_camera_pose_without_touching_the_map() -> None:
    session = PlanningSession(MapConfig(), PlannerConfig())
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InvalidInputError, match="rigid"):
        session.integrate(np.ones((240, 320), np.float32), CAM.K, bad, _belief(0, 0, 0))
    with pytest.raises(InvalidInputError):  # the map's own rejection, as a planner error
        session.integrate(np.ones((10, 10, 3), np.float32), CAM.K, np.eye(4), _belief(0, 0, 0))
    with pytest.raises(InvalidInputError, match="Belief"):
        session.integrate(np.ones((240, 320), np.float32), CAM.K, np.eye(4), "belief")  # type: ignore[arg-type]
    assert session.voxel_map.n_frames == 0
    assert session.voxel_map.centers(Label.FREE).shape[0] == 0


def test_bench_quick_run_reports_every_stage() -> None:
    result = run(quick=True)
    stages = {row["stage"] for row in result["rows"]}
    assert {
        "proxy_cold",
        "proxy_warm",
        "ellipsoids",
        "scoring",
        "plan_cold",
        "plan_warm",
        "plan_warm_after_new_view",
    } <= stages
    for row in result["rows"]:
        assert row["p50_ms"] > 0 and row["p99_ms"] >= row["p50_ms"] and row["n"] >= 1
    sk = [r for r in result["rows"] if r["stage"].endswith("_vs_sklearn")]
    assert len(sk) == 2 and all(r["sklearn_ms"] > 0 and 1 <= r["k_sklearn"] <= 4 for r in sk)
    fast = next(r for r in result["rows"] if r["stage"] == "fast_projection")
    assert fast["area_rel_diff"] < 0.01
