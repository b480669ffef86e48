"""Test oracle: z-depth images of open3d meshes by real ray casting (open3d RaycastingScene).

Rays are built here in the Camera pixel convention (pixel (u, v) looks along ((u - cx)/fx, (v - cy)/fy, 1)
in the optical frame) rather than with ``create_rays_pinhole``, which shoots through (u + 0.5, v + 0.5).
A ray direction with optical z-component 1 makes open3d's parametric ``t_hit`` equal to z-depth.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from mapping.camera import Camera


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_obj_cam (4, 4): optical frame at ``eye`` with z towards ``target``, x right, y down (z up world)."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack((x, y, z))
    T[:3, 3] = eye
    return T


def ring_pose(
    angle_rad: float, radius_m: float = 1.7, height_m: float = 0.3, target_z_m: float = 0.3
) -> np.ndarray:
    """Camera on a circle around the object origin, looking at (0, 0, target_z_m)."""
    eye = np.array([radius_m * np.cos(angle_rad), radius_m * np.sin(angle_rad), height_m])
    return look_at(eye, np.array([0.0, 0.0, target_z_m]))


Vec3 = tuple[float, float, float]


def box_mesh(size: Vec3, center: Vec3) -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_box(*size)
    mesh.translate(np.asarray(center) - np.asarray(size) / 2.0)
    return mesh


def sphere_mesh(radius: float, center: Vec3) -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=radius, resolution=60)
    mesh.translate(center)
    return mesh


def render_depth(
    meshes: list[o3d.geometry.TriangleMesh], T_obj_cam: np.ndarray, camera: Camera | None = None
) -> np.ndarray:
    """z-depth (H, W) in metres of ``meshes`` seen from ``T_obj_cam``; inf where nothing is hit."""
    cam = camera or Camera()
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    d_cam = np.stack(((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, dtype=float)), axis=-1)
    d_obj = d_cam.reshape(-1, 3) @ T_obj_cam[:3, :3].T
    o_obj = np.broadcast_to(T_obj_cam[:3, 3], d_obj.shape)
    rays = np.hstack((o_obj, d_obj)).astype(np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))["t_hit"].numpy().astype(float)
    return t_hit.reshape(cam.height, cam.width)
