"""Rendering against the mesh itself: back-projected depth lies on the scaled mesh (open3d distance)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import open3d as o3d
import pytest

from mapping.camera import Camera
from mapping.geometry import invert_T, planar_T, transform_points
from sim.errors import SimError, TargetError
from sim.ground_truth import backproject_depth
from sim.meshes import TargetMesh, load_target
from sim.world import World


def _distance_to_mesh(target: TargetMesh, points_obj: np.ndarray) -> np.ndarray:
    tensor: Any = o3d.core.Tensor  # open3d's stubs reject numpy arrays that it accepts at run time
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        tensor(target.vertices.astype(np.float32)), tensor(target.triangles.astype(np.uint32))
    )
    return scene.compute_distance(tensor(points_obj.astype(np.float32))).numpy()


@pytest.mark.parametrize(
    ("name", "camera"),
    [("bunny", Camera()), ("duck", Camera()), ("bunny", dataclasses.replace(Camera(), cx=150.0, cy=126.0))],
)
def test_backprojected_depth_lies_on_the_mesh(name: str, camera: Camera) -> None:
    target = load_target(name, 0.9)
    obj_pose = (1.2, -0.4, 0.9)
    with World(target, camera) as world:
        world.set_object_pose(*obj_pose)
        a = 0.4
        world.set_robot_pose(obj_pose[0] - 1.7 * math.cos(a), obj_pose[1] - 1.7 * math.sin(a), a)
        depth = world.render_depth()
        points_cam = backproject_depth(depth, camera)
        points_obj = transform_points(invert_T(planar_T(*obj_pose)) @ world.T_world_cam(), points_cam)
    assert len(points_cam) > 3000
    assert float(np.max(_distance_to_mesh(target, points_obj))) < 1e-3


def test_camera_optical_frame_follows_the_robot_pose() -> None:
    camera = Camera()
    with World(load_target("bunny", 0.9), camera) as world:
        world.set_robot_pose(0.5, -1.0, math.pi / 2)
        T = world.T_world_cam()
        np.testing.assert_allclose(T[:3, 3], [0.5, -1.0, 0.3], atol=1e-12)
        np.testing.assert_allclose(T[:3, 2], [0.0, 1.0, 0.0], atol=1e-12)  # optical z = robot forward
        np.testing.assert_allclose(T[:3, 0], [1.0, 0.0, 0.0], atol=1e-12)  # optical x = robot right
        np.testing.assert_allclose(T[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)  # optical y = down
        # Object ahead and to the robot's left (world -x when facing +y) appears left of the centre.
        world.set_object_pose(0.1, 0.7, 0.0)
        depth = world.render_depth()
        cols = np.nonzero(depth > 0)[1]
        assert cols.size > 500 and np.median(cols) < camera.cx
        # Object behind the robot: nothing in view.
        world.set_object_pose(0.5, -2.7, 0.0)
        assert not np.any(world.render_depth() > 0)


def test_depth_noise_is_seeded_and_needs_a_generator() -> None:
    with World(load_target("bunny", 0.9)) as world:
        world.set_robot_pose(-1.7, 0.0, 0.0)
        clean = world.render_depth()
        a = world.render_depth(noise_sigma_m=0.01, rng=np.random.default_rng(3))
        b = world.render_depth(noise_sigma_m=0.01, rng=np.random.default_rng(3))
        np.testing.assert_array_equal(a, b)
        valid = clean > 0
        assert np.array_equal(valid, a > 0)
        assert 0.005 < float(np.std(a[valid] - clean[valid])) < 0.02
        with pytest.raises(SimError, match="Generator"):
            world.render_depth(noise_sigma_m=0.01)


@pytest.mark.parametrize("name", ["bunny", "duck", "teddy", "random_urdfs/007"])
def test_targets_are_normalised_and_stand_on_the_ground(name: str) -> None:
    target = load_target(name, 0.75)
    lo, hi = target.vertices.min(axis=0), target.vertices.max(axis=0)
    assert float(np.max(hi - lo)) == pytest.approx(0.75, abs=1e-9)
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, [0.0, 0.0], atol=1e-9)


def test_y_up_meshes_are_stood_upright() -> None:
    """The duck stored y-up: its stored y extent becomes the height (z) after loading."""
    raw = load_target("duck", 0.9, up_axis="z")
    upright = load_target("duck", 0.9)
    assert upright.extent_m[2] == pytest.approx(raw.extent_m[1], rel=1e-9)


def test_bad_targets_raise_one_clear_error(tmp_path) -> None:
    with pytest.raises(TargetError, match="unknown target"):
        load_target("armadillo")
    with pytest.raises(TargetError, match="no such file"):
        load_target(str(tmp_path / "missing.obj"))
    with pytest.raises(TargetError, match="positive"):
        load_target("bunny", -1.0)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'/></robot>")
    with pytest.raises(TargetError, match="no <visual>"):
        load_target(str(bad))
