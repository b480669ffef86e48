"""Benchmark scenes: the pybullet_data bunny as an open3d ray-casting scene and views around it.

Shared by the planner and registration benchmarks and by tests that need a realistic rendered map
without the simulator (open3d is imported lazily: only these users need it).
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

from mapping.camera import Camera
from mapping.geometry import invert_T, planar_T
from planner.proxy import VoxelSets

BUNNY_SIZE_M = 0.9


def open3d_module() -> Any:
    """open3d, imported lazily (heavy; only the benchmark and tests need it) and untyped on purpose."""
    return importlib.import_module("open3d")


def bunny_path() -> Path:
    """``bunny.obj`` of the pybullet_data package, located without importing pybullet."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("pybullet_data is not installed")
    return Path(next(iter(spec.submodule_search_locations))) / "bunny.obj"


def bunny_scene() -> Any:
    """open3d RaycastingScene of the bunny scaled to 0.9 m, standing on the ground at the object origin."""
    o3d = open3d_module()
    mesh = o3d.io.read_triangle_mesh(str(bunny_path()))  # z-up mesh
    v = np.asarray(mesh.vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    scale = BUNNY_SIZE_M / float((hi - lo).max())
    centred = (v - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])) * scale
    mesh.vertices = o3d.utility.Vector3dVector(centred + np.array([0.0, 0.0, 0.03]))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


def render_depth(scene: Any, cam: Camera, T_world_cam: np.ndarray) -> np.ndarray:
    """z-depth image (H, W) float32 of the open3d scene from an optical-frame pose; 0 = no return."""
    o3d = open3d_module()

    rays = scene.create_rays_pinhole(
        o3d.core.Tensor(cam.K), o3d.core.Tensor(invert_T(T_world_cam)), cam.width, cam.height
    )
    t_hit = scene.cast_rays(rays)["t_hit"].numpy()
    # the pinhole directions have unit z in the camera frame, so t_hit is the z-depth
    depth = np.where(np.isfinite(t_hit) & (t_hit <= cam.max_depth_m), t_hit, 0.0)
    return depth.astype(np.float32)


def view_on_circle(azimuth_rad: float, radius_m: float, cam: Camera) -> np.ndarray:
    x, y = radius_m * np.cos(azimuth_rad), radius_m * np.sin(azimuth_rad)
    return planar_T(x, y, azimuth_rad + np.pi) @ cam.T_base_cam


def perturbed_sets(sets: VoxelSets, n: int) -> list[VoxelSets]:
    """``n`` copies of ``sets``, each with a different 1 % of its frontier and occupied voxels dropped
    (seed 0): slightly changed maps, so a warm re-fit cannot just return its cached result."""
    rng = np.random.default_rng(0)
    return [
        VoxelSets(
            sets.frontier[rng.random(sets.frontier.shape[0]) > 0.01],
            sets.occupied[rng.random(sets.occupied.shape[0]) > 0.01],
            sets.resolution_m,
        )
        for _ in range(n)
    ]
