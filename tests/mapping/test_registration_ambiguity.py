"""The ambiguity test of the registration gate (``mapping.registration_gate.find_competitor``): a
second minimum along the weakest direction refuses a slide that every other gate accepts."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest
from mapping_render import box_mesh, render_depth, ring_pose
from scipy.spatial import cKDTree

from mapping.camera import Camera
from mapping.errors import InvalidInputError
from mapping.fusion import depth_to_points
from mapping.geometry import planar_T
from mapping.planar_icp import robust_cost
from mapping.registration import Refusal, RegistrationConfig, register_frame
from mapping.registration_gate import (
    AMBIGUITY_CHI2,
    ambiguity_margin_m2,
    find_competitor,
    probe_starts,
    separation_m,
)
from mapping.surface import MapSurface
from mapping.voxel_map import VoxelMap
from sim.meshes import load_target

CAM = Camera()
TRUTH = np.array([2.0, -1.0, 0.7])  # T_world_map of the new frame
WIDE = np.diag([0.1**2, 0.1**2, math.radians(15.0) ** 2])
ON = RegistrationConfig(ambiguity_test=True)


def _mapped(meshes: list[o3d.geometry.TriangleMesh], angles: tuple[float, ...]) -> MapSurface:
    surface = MapSurface(VoxelMap())
    for a in angles:
        T = ring_pose(a)
        depth = render_depth(meshes, T, CAM)
        surface.voxel_map.integrate(depth, CAM.K, T)
        surface.add(depth_to_points(depth, CAM.K, T))
    return surface


def _frame(meshes: list[o3d.geometry.TriangleMesh], angle: float) -> tuple[np.ndarray, np.ndarray]:
    T_obj_cam = ring_pose(angle)
    return render_depth(meshes, T_obj_cam, CAM), planar_T(*TRUTH) @ T_obj_cam


def _err_m(pose: np.ndarray) -> float:
    return math.hypot(*(pose[:2] - TRUTH[:2]))


@pytest.fixture(scope="module")
def long_box() -> tuple[list[o3d.geometry.TriangleMesh], MapSurface]:
    """A 1.4 m long box seen from one long side: only its far-off ends pin the slide along it."""
    meshes = [box_mesh((0.3, 1.4, 0.5), (0.0, 0.0, 0.3))]
    return meshes, _mapped(meshes, (-0.3, 0.0, 0.3))


@pytest.mark.parametrize(("angle", "offset"), [(0.0, (0.0, 0.08, 0.0)), (0.15, (0.0, 0.0, 0.0))])
def test_a_slide_along_a_long_box_is_refused_as_ambiguous(
    long_box: tuple, angle: float, offset: tuple
) -> None:
    meshes, surface = long_box
    depth, T_world_cam = _frame(meshes, angle)
    start = TRUTH + np.array(offset)
    before = register_frame(depth, CAM.K, T_world_cam, surface, start, WIDE)
    # Every other gate passes a fit centimetres off along the box: that is the failure being tested.
    assert before.accepted and _err_m(before.pose) > 0.015, before.to_record()
    res = register_frame(depth, CAM.K, T_world_cam, surface, start, WIDE, ON)
    assert res.reason == Refusal.AMBIGUOUS, res.to_record()


@pytest.fixture(scope="module", params=["bunny", "duck"])
def shape(request: pytest.FixtureRequest) -> tuple[list[o3d.geometry.TriangleMesh], MapSurface]:
    t = load_target(request.param, 0.9, None)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(t.vertices.copy()),
        o3d.utility.Vector3iVector(t.triangles.astype(np.int32).copy()),
    )
    return [mesh], _mapped([mesh], (0.0, 0.6, 1.2))


@pytest.mark.parametrize(("angle", "offset"), [(1.5, (0.05, -0.04, 6.0)), (1.8, (-0.07, 0.03, -9.0))])
def test_a_well_constrained_shape_passes(shape: tuple, angle: float, offset: tuple) -> None:
    meshes, surface = shape
    depth, T_world_cam = _frame(meshes, angle)
    noisy = depth + np.random.default_rng(5).normal(0.0, 0.002, depth.shape)
    start = TRUTH + np.array([offset[0], offset[1], math.radians(offset[2])])
    res = register_frame(noisy, CAM.K, T_world_cam, surface, start, WIDE, ON)
    assert res.accepted, res.to_record()
    assert _err_m(res.pose) < 0.01


def test_robust_cost_is_squared_residuals_near_the_surface_and_capped_beyond() -> None:
    target = np.array([[0.0, 0.0, 0.5], [0.3, 0.0, 0.5]])
    normals = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    tree = cKDTree(target)
    src = np.array([[0.001, 0.0, 0.5], [0.3 + 0.015, 0.0, 0.5], [5.0, 5.0, 0.5]])
    k = 0.01
    cost = robust_cost(src, target, normals, np.zeros(3), tree, 0.02, k)
    cap = k * k / 3.0
    # 1 mm: ~r^2; 15 mm beyond k: the cap; no correspondence at all: the cap.
    assert cost == pytest.approx(0.001**2 + 2 * cap, rel=1e-2)


def test_probes_follow_the_weakest_direction_and_the_flip_turns_about_the_view() -> None:
    hessian = np.diag([100.0, 1.0, 50.0])  # y is weakest
    pose = np.array([1.0, 2.0, 0.3])
    starts = probe_starts(pose, hessian, 0.2, np.array([1.5, 2.0]), (0.08, 0.04))
    assert len(starts) == 5
    for s, d in zip(starts[:4], (0.08, -0.08, 0.04, -0.04), strict=True):
        assert np.allclose(np.abs(s - pose), [0.0, abs(d), 0.0], atol=1e-9)
    assert np.allclose(starts[4], [2.0, 2.0, 0.3 + math.pi])
    assert separation_m(starts[4], pose, 0.2) == pytest.approx(math.hypot(1.0, 0.2 * math.pi))
    assert separation_m(pose + np.array([0.0, 0.0, 2 * math.pi]), pose, 0.2) == pytest.approx(0.0, abs=1e-12)


def test_margin_is_the_likelihood_ratio_quantile_of_the_shared_voxel_noise() -> None:
    assert AMBIGUITY_CHI2 == pytest.approx(10.8276, rel=1e-4)
    assert ambiguity_margin_m2(4e-6, 0.03, 0.02) == pytest.approx(AMBIGUITY_CHI2 * 4e-6 * 2.25)
    assert ambiguity_margin_m2(4e-6, 0.01, 0.02) == pytest.approx(AMBIGUITY_CHI2 * 4e-6)


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_bad_switch_is_a_one_line_error(bad: object) -> None:
    with pytest.raises(InvalidInputError, match="ambiguity_test") as exc:
        replace(ON, ambiguity_test=bad)
    assert "\n" not in str(exc.value)


def test_bad_probe_inputs_are_one_line_errors() -> None:
    pose = np.zeros(3)
    with pytest.raises(InvalidInputError, match="hessian"):
        probe_starts(pose, np.eye(2), 0.2, np.zeros(2), (0.04,))
    with pytest.raises(InvalidInputError, match="hessian"):
        probe_starts(pose, np.full((3, 3), np.nan), 0.2, np.zeros(2), (0.04,))
    with pytest.raises(InvalidInputError, match="probe distances"):
        probe_starts(pose, np.eye(3), 0.2, np.zeros(2), (-0.04,))
    with pytest.raises(InvalidInputError, match="probe distances"):
        probe_starts(pose, np.eye(3), 0.0, np.zeros(2), (0.04,))


def test_bad_competitor_inputs_are_one_line_errors(shape: tuple) -> None:
    _, surface = shape
    target, normals = surface.points_and_normals()
    from mapping.planar_icp import align_planar

    tree = cKDTree(target)
    fit = align_planar(target[:200] + 0.0, target, normals, np.zeros(3), tree=tree)
    kw = dict(tukey_ratio=0.5, max_iterations=5, voxel_m=0.03, source_voxel_m=0.02, sigma_floor_m=0.002)
    with pytest.raises(InvalidInputError, match="src"):
        find_competitor(np.zeros((0, 3)), target, normals, fit, stages_m=(0.04, 0.02), tree=tree, **kw)
    with pytest.raises(InvalidInputError, match="src"):
        find_competitor(np.full((5, 3), np.nan), target, normals, fit, stages_m=(0.04, 0.02), tree=tree, **kw)
    with pytest.raises(InvalidInputError, match="stages_m"):
        find_competitor(target[:200], target, normals, fit, stages_m=(), tree=tree, **kw)
    # The map itself registered to itself is unambiguous (a well-constrained shape).
    assert find_competitor(target, target, normals, fit, stages_m=(0.04, 0.02), tree=tree, **kw) is None
