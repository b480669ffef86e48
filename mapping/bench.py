"""Mapping benchmark: fuse a 320x240 depth frame into the default grid, extract the frontier.

Frames are ray cast with open3d (a 0.25 m sphere seen from 1.7 m, eight viewpoints around it), so the
timed code sees real depth images; rendering itself is not part of the timed stages. Targets: fusion
<= 10 ms, frontier <= 5 ms per call (p50).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mapping.camera import Camera
from mapping.fusion import depth_to_points
from mapping.metrics import completeness
from mapping.voxel_map import Label, VoxelMap

_SPHERE_CENTER = np.array([0.0, 0.0, 0.4])
_SPHERE_RADIUS = 0.25
_STANDOFF_M = 1.7


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack((x, np.cross(z, x), z))
    T[:3, 3] = eye
    return T


def render_sphere_views(n_views: int, camera: Camera) -> list[tuple[np.ndarray, np.ndarray]]:
    """(depth (H, W), T_obj_cam (4, 4)) for ``n_views`` cameras on a ring at the stand-off distance."""
    import open3d as o3d  # lazy: only the benchmark renders

    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=_SPHERE_RADIUS, resolution=60)
    mesh.translate(_SPHERE_CENTER)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    d_cam = np.stack(((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(u.shape)), axis=-1)
    views = []
    for a in np.linspace(0.0, 2.0 * np.pi, n_views, endpoint=False):
        eye = _SPHERE_CENTER + np.array([_STANDOFF_M * np.cos(a), _STANDOFF_M * np.sin(a), -0.1])
        T = _look_at(eye, _SPHERE_CENTER)
        d_obj = d_cam.reshape(-1, 3) @ T[:3, :3].T
        rays = np.hstack((np.broadcast_to(eye, d_obj.shape), d_obj)).astype(np.float32)
        t_hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))["t_hit"].numpy()
        views.append((t_hit.reshape(camera.height, camera.width).astype(float), T))
    return views


def _time(fn: Callable[[int], Any], n: int) -> dict[str, float]:
    fn(0)  # untimed first call: allocator and cache warm-up
    samples = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        samples.append((time.perf_counter() - t0) * 1e3)
    return {"p50_ms": float(np.percentile(samples, 50)), "p99_ms": float(np.percentile(samples, 99)), "n": n}


def run(quick: bool = False) -> dict[str, Any]:
    """Time fusion, frontier extraction (both rules), label queries and completeness on the default grid."""
    n = 5 if quick else 200
    cam = Camera()
    views = render_sphere_views(8, cam)
    m = VoxelMap()
    for depth, T in views[:2]:  # warm up and start from a partly observed map, as in an episode
        m.integrate(depth, cam.K, T)
    m_fo = m.with_frontier_rule("free_occupied")

    rows = [
        {
            "stage": "integrate 320x240",
            **_time(lambda i: m.integrate(views[i % 8][0], cam.K, views[i % 8][1]), n),
        },
        {"stage": "frontier (boundary)", **_time(lambda i: m.frontier(), n)},
        {"stage": "frontier (free_occupied)", **_time(lambda i: m_fo.frontier(), n)},
        {"stage": "centers(OCCUPIED)", **_time(lambda i: m.centers(Label.OCCUPIED), n)},
    ]
    gt = np.vstack([depth_to_points(d, cam.K, T) for d, T in views])
    rec = gt[: len(gt) // 2]
    rows.append(
        {"stage": f"completeness ({len(gt)} gt points)", **_time(lambda i: completeness(rec, gt, 0.03), n)}
    )
    notes = [
        f"grid {m.shape} = {int(np.prod(m.shape))} voxels at {m.resolution} m; frames: open3d ray cast "
        f"of a {_SPHERE_RADIUS} m sphere from {_STANDOFF_M} m, 8 viewpoints cycled",
        "targets: integrate <= 10 ms, frontier <= 5 ms (p50)",
        f"after the run: occupied {m.count(Label.OCCUPIED)}, free {m.count(Label.FREE)}, "
        f"frontier {len(m.frontier())}",
    ]
    return {"name": "mapping", "rows": rows, "notes": notes}
