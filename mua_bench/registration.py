"""Registration benchmark: scan-to-map registration of one 320x240 frame of the bunny.

The map is fused from three views 30° apart (exact poses); each timed call registers a fourth view
(open3d ray cast) taken 20-40° further round, from a start 5 cm / 6° off, through the same
``planner.map_frame`` path the planning session uses (registration only: the map is not changed).
Timed three ways: one start (a tracked yaw, the steady state), the default hypothesize-and-verify
search (starts every 30° within 3 sigma of a 15° prediction: three), the same under a 60° prediction
(all twelve starts, as on a fast-turning object before its yaw is tracked); and the surface
extraction alone. Target: registration <= 10 ms per 320x240 frame (p50).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from mapping.camera import Camera
from mapping.fusion import depth_to_points
from mapping.geometry import planar_T
from mapping.registration import RegistrationConfig, register_points
from mapping.surface import MapSurface
from mapping.voxel_map import VoxelMap
from mua_bench.scenes import bunny_scene, render_depth, view_on_circle

_TRUTH = np.array([1.5, -0.7, 0.6])  # T_world_map of the registered frames
_START = _TRUTH + np.array([0.05, -0.04, math.radians(6.0)])
_PRED_COV = np.diag([0.1**2, 0.1**2, math.radians(15.0) ** 2])
_WIDE_COV = np.diag([0.1**2, 0.1**2, math.radians(60.0) ** 2])


def _time(fn: Any, n: int) -> dict[str, Any]:
    fn(0)  # warm-up
    wall, cpu = [], []
    for i in range(n):
        w0, c0 = time.perf_counter(), time.process_time()
        fn(i)
        wall.append(1e3 * (time.perf_counter() - w0))
        cpu.append(1e3 * (time.process_time() - c0))
    return {
        "p50_ms": float(np.percentile(wall, 50)),
        "p99_ms": float(np.percentile(wall, 99)),
        "cpu_p50_ms": float(np.percentile(cpu, 50)),
        "n": n,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Time registration of 320x240 bunny frames against a three-view map."""
    n = 5 if quick else 100
    cam = Camera()
    scene = bunny_scene()
    surface = MapSurface(VoxelMap())
    for a in (0.0, 0.5, 1.0):
        T = view_on_circle(a, 1.7, cam)
        depth = render_depth(scene, cam, T)
        surface.voxel_map.integrate(depth, cam.K, T)
        surface.add(depth_to_points(depth, cam.K, T))
    frames = []
    for a in np.linspace(1.35, 1.7, 8):
        T_obj_cam = view_on_circle(float(a), 1.7, cam)
        depth = render_depth(scene, cam, T_obj_cam)
        frames.append(depth_to_points(depth, cam.K, planar_T(*_TRUTH) @ T_obj_cam, cam.max_depth_m))
    plain, search = RegistrationConfig(yaw_starts_deg=(0.0,)), RegistrationConfig()
    results = [register_points(f, surface, _START, _PRED_COV, plain) for f in frames]
    err_mm = [1e3 * math.hypot(*(r.pose[:2] - _TRUTH[:2])) for r in results]
    err_deg = [abs(math.degrees(r.pose[2] - _TRUTH[2])) for r in results]
    rows = [
        {
            "stage": "register 320x240 (bunny, 3-view map), one start",
            **_time(lambda i: register_points(frames[i % 8], surface, _START, _PRED_COV, plain), n),
        },
        {
            "stage": "register, default search (15 deg prediction: 3 starts)",
            **_time(lambda i: register_points(frames[i % 8], surface, _START, _PRED_COV, search), n),
        },
        {
            "stage": "register, default search (60 deg prediction: 12 starts)",
            **_time(lambda i: register_points(frames[i % 8], surface, _START, _WIDE_COV, search), n),
        },
        {"stage": "map surface points + normals", **_time(lambda i: surface.points_and_normals(), n)},
    ]
    notes = [
        f"source points {results[0].n_source}, map surface points {results[0].n_target}; "
        f"accepted {sum(r.accepted for r in results)}/8; error max {max(err_mm):.2f} mm, "
        f"{max(err_deg):.3f} deg; iterations {min(r.iterations for r in results)}-"
        f"{max(r.iterations for r in results)}",
        "target: register <= 10 ms per 320x240 frame (p50); cpu_p50 is the process CPU time (the "
        "2-core machine is shared: wall time also counts waiting for a core)",
    ]
    return {"name": "registration", "rows": rows, "notes": notes}
