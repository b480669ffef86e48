"""The poor_fit bound derived from the depth noise and the voxel size (``mapping.registration_gate``)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest
from mapping_render import render_depth, ring_pose

from mapping.camera import Camera
from mapping.errors import InvalidInputError
from mapping.fusion import depth_to_points
from mapping.geometry import planar_T
from mapping.registration import RegistrationConfig, register_points
from mapping.registration_gate import derived_max_inlier_rmse_m, voxel_model_rmse_m, wrong_fit_rmse_m
from mapping.surface import MapSurface
from mapping.voxel_map import VoxelMap
from sim.meshes import load_target

CAM = Camera()
#: depth noise (m) that leaves a correct bunny fit's inlier RMSE between 2.5 mm and the derived bound
SIGMA_BETWEEN_M = 0.0048


def test_bound_combines_noise_and_voxel_model_error() -> None:
    assert voxel_model_rmse_m(0.03) == pytest.approx(0.03 / (8 * math.sqrt(3)))
    b = derived_max_inlier_rmse_m(0.002, 0.03, 0.02, 0.5)
    assert b == pytest.approx(math.hypot(0.002, 0.03 / (8 * math.sqrt(3))))
    assert 0.0028 < b < 0.0030  # 2.95 mm: between correct (1.3-1.9 mm) and wrong (~5.8 mm) fits
    assert b < wrong_fit_rmse_m(0.02, 0.5)
    assert derived_max_inlier_rmse_m(0.0, 0.03, 0.02, 0.5) == pytest.approx(voxel_model_rmse_m(0.03))


def test_bound_at_the_wrong_fit_level_warns(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level("WARNING", logger="mapping.registration_gate"):
        derived_max_inlier_rmse_m(0.0071, 0.03, 0.02, 0.5)
    assert "wrong-fit level" in caplog.text


@pytest.mark.parametrize("bad", [-0.001, math.nan, math.inf, True, "2mm"])
def test_bad_depth_sigma_is_a_one_line_error(bad: object) -> None:
    with pytest.raises(InvalidInputError, match="depth_sigma_m"):
        RegistrationConfig(depth_sigma_m=bad)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="depth_sigma_m"):
        derived_max_inlier_rmse_m(bad, 0.03, 0.02, 0.5)  # type: ignore[arg-type]


def test_derived_bound_replaces_the_fixed_one() -> None:
    """A correct fit of a noisy bunny view whose RMSE sits between the fixed 2.5 mm and the derived
    bound: refused as ``poor_fit`` with the fixed bound, accepted with the derived one."""
    rng = np.random.default_rng(3)
    bunny = load_target("bunny", 0.9, None)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(bunny.vertices.copy()),
        o3d.utility.Vector3iVector(bunny.triangles.astype(np.int32).copy()),
    )
    surface = MapSurface(VoxelMap())
    for a in (0.0, 0.6, 1.2):
        T = ring_pose(a)
        depth = render_depth([mesh], T, CAM)
        surface.voxel_map.integrate(depth, CAM.K, T)
        surface.add(depth_to_points(depth, CAM.K, T))
    truth = np.array([2.0, -1.0, 0.7])
    T_world_cam = planar_T(*truth) @ ring_pose(1.5)
    depth = render_depth([mesh], ring_pose(1.5), CAM)
    depth = np.where(depth > 0, depth + rng.normal(0.0, SIGMA_BETWEEN_M, depth.shape), depth)
    pts = depth_to_points(depth, CAM.K, T_world_cam, CAM.max_depth_m)
    start, cov = truth + np.array([0.01, -0.01, 0.01]), np.diag([1e-4, 1e-4, 1e-4])
    plain = RegistrationConfig(yaw_starts_deg=(0.0,))
    fixed = register_points(pts, surface, start, cov, plain)
    derived = register_points(pts, surface, start, cov, replace(plain, depth_sigma_m=0.002))
    assert 0.0025 < fixed.inlier_rmse_m < derived_max_inlier_rmse_m(0.002, 0.03, 0.02, 0.5)
    assert fixed.reason == "poor_fit"
    assert derived.accepted, derived.to_record()
    assert np.hypot(*(derived.pose[:2] - truth[:2])) < 0.005
