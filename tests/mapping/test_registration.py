"""Scan-to-map registration on ray-cast views of known meshes under known planar offsets."""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d
import pytest
from mapping_render import box_mesh, render_depth, ring_pose, sphere_mesh

from mapping import VoxelMap
from mapping.camera import Camera
from mapping.fusion import depth_to_points
from mapping.geometry import planar_T
from mapping.registration import (
    Refusal,
    RegistrationConfig,
    RegistrationInputError,
    register_frame,
    register_points,
)
from mapping.surface import MapSurface
from sim.meshes import load_target

CAM = Camera()
TRUTH = np.array([2.0, -1.0, 0.7])  # T_world_map of the new frame (the map frame moved with the object)
WIDE = np.diag([0.1**2, 0.1**2, math.radians(15.0) ** 2])


def _mesh_of(name: str) -> o3d.geometry.TriangleMesh:
    t = load_target(name, 0.9, None)
    return o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(t.vertices.copy()),
        o3d.utility.Vector3iVector(t.triangles.astype(np.int32).copy()),
    )


def _cylinder(radius: float, height: float) -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=height, resolution=90)
    mesh.translate((0.0, 0.0, height / 2.0 + 0.05))
    return mesh


def _mapped(meshes: list[o3d.geometry.TriangleMesh], angles: tuple[float, ...]) -> MapSurface:
    """A map (and its surface) fused from views at ``angles`` with the exact object-frame poses."""
    surface = MapSurface(VoxelMap())
    for a in angles:
        T = ring_pose(a)
        depth = render_depth(meshes, T, CAM)
        surface.voxel_map.integrate(depth, CAM.K, T)
        surface.add(depth_to_points(depth, CAM.K, T))
    return surface


def _frame(meshes: list[o3d.geometry.TriangleMesh], angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a new view at ``angle`` (object frame) and its world camera pose with the map at TRUTH."""
    T_obj_cam = ring_pose(angle)
    return render_depth(meshes, T_obj_cam, CAM), planar_T(*TRUTH) @ T_obj_cam


@pytest.fixture(scope="module", params=["bunny", "duck"])
def target(request: pytest.FixtureRequest) -> tuple[list[o3d.geometry.TriangleMesh], MapSurface]:
    meshes = [_mesh_of(request.param)]
    return meshes, _mapped(meshes, (0.0, 0.6, 1.2))


@pytest.mark.parametrize(
    ("angle", "offset"),
    [
        (1.5, (0.05, -0.04, 6.0)),
        (1.8, (-0.07, 0.03, -9.0)),
        (0.9, (0.0, 0.08, 4.0)),
        (2.0, (0.06, 0.06, 10.0)),
    ],
)
def test_recovers_known_planar_offsets(target: tuple, angle: float, offset: tuple) -> None:
    meshes, surface = target
    depth, T_world_cam = _frame(meshes, angle)
    start = TRUTH + np.array([offset[0], offset[1], math.radians(offset[2])])
    res = register_frame(depth, CAM.K, T_world_cam, surface, start, WIDE)
    assert res.accepted, res.reason
    assert math.hypot(*(res.pose[:2] - TRUTH[:2])) < 0.01
    assert abs(math.degrees(res.pose[2] - TRUTH[2])) < 0.5
    assert res.fitness > 0.3 and res.inlier_rmse_m < 0.01 and res.iterations >= 1
    assert np.all(np.linalg.eigvalsh(res.cov) > 0) and res.time_ms > 0
    # The start was several sigma of the registration away: the result moved, not stayed.
    assert math.hypot(*(res.pose[:2] - start[:2])) > 0.02 or abs(res.pose[2] - start[2]) > 0.05


def test_depth_noise_still_within_a_centimetre(target: tuple) -> None:
    meshes, surface = target
    depth, T_world_cam = _frame(meshes, 1.6)
    noisy = depth + np.random.default_rng(3).normal(0.0, 0.002, depth.shape)
    res = register_frame(noisy, CAM.K, T_world_cam, surface, TRUTH + np.array([0.04, -0.03, 0.1]), WIDE)
    assert res.accepted, res.reason
    assert math.hypot(*(res.pose[:2] - TRUTH[:2])) < 0.01
    assert abs(math.degrees(res.pose[2] - TRUTH[2])) < 1.0


def test_no_surface_before_the_map_has_one() -> None:
    meshes = [_mesh_of("bunny")]
    depth, T_world_cam = _frame(meshes, 1.5)
    res = register_frame(depth, CAM.K, T_world_cam, MapSurface(VoxelMap()), TRUTH, WIDE)
    assert res.reason == Refusal.NO_SURFACE and not res.accepted


def test_too_few_points_when_the_frame_misses_the_object(target: tuple) -> None:
    _, surface = target
    depth = np.full((CAM.height, CAM.width), np.inf)
    res = register_frame(depth, CAM.K, planar_T(*TRUTH) @ ring_pose(1.5), surface, TRUTH, WIDE)
    assert res.reason == Refusal.TOO_FEW_POINTS


def test_low_overlap_with_an_unrelated_object(target: tuple) -> None:
    _, surface = target
    other = [sphere_mesh(0.15, (0.55, 0.55, 0.3))]
    depth, T_world_cam = _frame(other, 0.8)
    res = register_frame(depth, CAM.K, T_world_cam, surface, TRUTH, WIDE)
    assert res.reason == Refusal.LOW_OVERLAP


def test_jump_beyond_the_predicted_three_sigma(target: tuple) -> None:
    meshes, surface = target
    depth, T_world_cam = _frame(meshes, 1.5)
    start = TRUTH + np.array([0.06, 0.0, 0.0])
    tight = np.diag([0.005**2, 0.005**2, math.radians(0.5) ** 2])
    res = register_frame(depth, CAM.K, T_world_cam, surface, start, tight)
    assert res.reason == Refusal.JUMP and res.mahalanobis > 3.0
    assert math.hypot(*(res.pose[:2] - TRUTH[:2])) < 0.01  # the solver found the truth; the gate refused
    assert register_frame(depth, CAM.K, T_world_cam, surface, start, WIDE).accepted


def test_sphere_yaw_is_unconstrained() -> None:
    meshes = [sphere_mesh(0.3, (0.0, 0.0, 0.35))]
    surface = _mapped(meshes, (0.0, 0.5, 1.0))
    depth, T_world_cam = _frame(meshes, 1.3)
    res = register_frame(depth, CAM.K, T_world_cam, surface, TRUTH + np.array([0.03, -0.02, 0.1]), WIDE)
    assert res.reason == Refusal.DEGENERATE and res.conditioning < 0.02
    assert math.hypot(*(res.pose[:2] - TRUTH[:2])) < 0.01  # position is still observed


def test_featureless_plane_is_refused() -> None:
    wall = [box_mesh((0.05, 1.4, 1.0), (0.0, 0.0, 0.55))]  # a wall facing +x: its slide along y is free
    surface = _mapped(wall, (-0.3, 0.0, 0.3))
    depth, T_world_cam = _frame(wall, 0.15)
    res = register_frame(depth, CAM.K, T_world_cam, surface, TRUTH + np.array([0.02, 0.03, 0.02]), WIDE)
    assert res.reason == Refusal.DEGENERATE
    # World-frame slide direction of the wall: its y axis turned by the map yaw.
    along = np.array([-math.sin(TRUTH[2]), math.cos(TRUTH[2])])
    across = np.array([math.cos(TRUTH[2]), math.sin(TRUTH[2])])
    c = res.cov[:2, :2]
    assert along @ c @ along > 100.0 * (across @ c @ across)


def test_cylinder_covariance_larger_along_yaw_than_across() -> None:
    radius = 0.25
    meshes = [_cylinder(radius, 0.8)]
    surface = _mapped(meshes, (0.0, 0.5, 1.0))
    depth, T_world_cam = _frame(meshes, 1.3)
    no_floor = RegistrationConfig(min_sigma_xy_m=1e-6, min_sigma_yaw_rad=1e-6)  # the Hessian's own shape
    start = TRUTH + np.array([0.03, 0.02, 0.05])
    res = register_frame(depth, CAM.K, T_world_cam, surface, start, WIDE, no_floor)
    sig_yaw_arc = math.sqrt(res.cov[2, 2]) * radius  # yaw as arc length on the surface
    sig_across = math.sqrt(max(res.cov[0, 0], res.cov[1, 1]))
    assert sig_yaw_arc > 2.0 * sig_across
    assert res.conditioning < 0.1  # weakly pinned (facets, the seen patch's border), not like the bunny
    assert math.hypot(*(res.pose[:2] - TRUTH[:2])) < 0.01


def test_same_input_same_result(target: tuple) -> None:
    meshes, surface = target
    depth, T_world_cam = _frame(meshes, 1.5)
    a = register_frame(depth, CAM.K, T_world_cam, surface, TRUTH + np.array([0.02, 0.0, 0.05]), WIDE)
    b = register_frame(depth, CAM.K, T_world_cam, surface, TRUTH + np.array([0.02, 0.0, 0.05]), WIDE)
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.cov, b.cov)


@pytest.mark.parametrize(
    ("pose", "cov"),
    [
        (np.zeros(2), WIDE),
        (np.array([0.0, np.nan, 0.0]), WIDE),
        (TRUTH, np.eye(2)),
        (TRUTH, np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])),
        (TRUTH, -np.eye(3)),
        (TRUTH, np.full((3, 3), np.inf)),
    ],
)
def test_bad_pose_or_covariance_raises(target: tuple, pose: np.ndarray, cov: np.ndarray) -> None:
    _, surface = target
    with pytest.raises(RegistrationInputError):
        register_points(np.zeros((10, 3)), surface, pose, cov)


def test_bad_points_and_frames_raise(target: tuple) -> None:
    _, surface = target
    with pytest.raises(RegistrationInputError):
        register_points(np.zeros((10, 2)), surface, TRUTH, WIDE)
    with pytest.raises(RegistrationInputError):
        register_frame(np.zeros((4, 4), dtype=np.int32), CAM.K, np.eye(4), surface, TRUTH, WIDE)
    with pytest.raises(RegistrationInputError):
        register_frame(np.ones((4, 4)), CAM.K, np.full((4, 4), np.nan), surface, TRUTH, WIDE)
    # Non-finite points are dropped, not propagated.
    pts = np.full((500, 3), np.nan)
    assert register_points(pts, surface, TRUTH, WIDE).reason == Refusal.TOO_FEW_POINTS


@pytest.mark.parametrize(
    "kwargs",
    [
        {"source_voxel_m": 0.0},
        {"cov_inflation": float("nan")},
        {"max_correspondence_m": ()},
        {"max_correspondence_m": (0.1, -0.05)},
        {"max_iterations": 0},
        {"min_fitness": 1.5},
        {"normals": "magic"},
        {"gate_sigma": True},
    ],
)
def test_bad_config_is_one_line_error(kwargs: dict) -> None:
    with pytest.raises(ValueError, match="registration\\."):
        RegistrationConfig(**kwargs)


def test_surface_points_lie_on_the_mesh_not_at_voxel_centres() -> None:
    meshes = [box_mesh((0.4, 0.4, 0.4), (0.0, 0.0, 0.3))]  # faces at x = ±0.2: mid-voxel at 3 cm
    surface = _mapped(meshes, (0.0,))
    pts, normals = surface.points_and_normals()
    front = pts[(pts[:, 0] > 0.15) & (np.abs(normals[:, 0]) > 0.9)]
    assert len(front) > 20
    assert np.max(np.abs(front[:, 0] - 0.2)) < 1e-6
    centres = surface.voxel_map.centers(2)
    assert np.min(np.abs(centres[centres[:, 0] > 0.15, 0] - 0.2)) > 0.004  # centres are off the face


VERY_WIDE = np.diag([0.1**2, 0.1**2, math.radians(60.0) ** 2])  # the yaw of a wiggling object at 1 Hz


def test_a_wrong_minimum_with_high_overlap_is_refused_as_poor_fit() -> None:
    meshes = [_mesh_of("bunny")]
    surface = _mapped(meshes, (0.0, 0.6, 1.2))
    depth, T_world_cam = _frame(meshes, 1.5)
    start = TRUTH + np.array([0.03, -0.02, math.radians(90.0)])
    one_start = RegistrationConfig(yaw_starts_deg=(0.0,))
    res = register_frame(depth, CAM.K, T_world_cam, surface, start, VERY_WIDE, one_start)
    # It converged 35 deg off with 93 % of the points near the surface and inside the jump gate:
    # only the width of the residuals says it is wrong.
    assert abs(math.degrees(res.pose[2] - TRUTH[2])) > 10.0
    assert res.fitness > 0.8 and res.mahalanobis < one_start.gate_sigma
    assert res.reason == Refusal.POOR_FIT and not res.accepted
    assert res.inlier_rmse_m > one_start.max_inlier_rmse_m


@pytest.mark.parametrize("offset_deg", [90.0, -90.0, 150.0])
def test_hypothesize_and_verify_recovers_a_large_yaw_error(target: tuple, offset_deg: float) -> None:
    meshes, surface = target
    depth, T_world_cam = _frame(meshes, 1.5)
    start = TRUTH + np.array([0.03, -0.02, math.radians(offset_deg)])
    res = register_frame(depth, CAM.K, T_world_cam, surface, start, VERY_WIDE)
    assert res.accepted, res.reason
    assert math.hypot(*(res.pose[:2] - TRUTH[:2])) < 0.01
    assert abs(math.degrees(res.pose[2] - TRUTH[2])) < 0.5


def test_a_certain_yaw_tries_only_the_prediction(target: tuple) -> None:
    meshes, surface = target
    depth, T_world_cam = _frame(meshes, 1.5)
    start = TRUTH + np.array([0.0, 0.0, math.radians(90.0)])
    tight = np.diag([0.1**2, 0.1**2, math.radians(5.0) ** 2])  # 3 sigma = 15 deg: no 30 deg start
    res = register_frame(depth, CAM.K, T_world_cam, surface, start, tight)
    assert not res.accepted  # the search never leaves the prediction's neighbourhood
