"""Mapping benchmark: fuse 320x240, 640x480 and 1280x720 depth frames into the default grid, next to
what a user would pick instead, timed in the same run; extract the frontier.

Frames are ray cast with open3d (a 0.25 m sphere seen from 1.7 m, eight viewpoints around it; the
default field of view at every resolution), so the timed code sees real depth images; rendering is not
timed. Each fusion row also times the exact per-pixel rule (``pool=1``), octomap's ``insertPointCloud``
(``octomap-python``, the map of the paper's authors; only the insert is timed, back-projection is not)
and open3d's TSDF ``VoxelBlockGrid`` (block coordinates + integrate; a surface band only, no free
space), each when installed (``pip install 'mua-nbv[bench]'``), and how many labels the pooled and the exact
rule disagree on after the eight views. Targets: fusion <= 10 ms, frontier <= 5 ms per call (p50).
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mapping.camera import Camera
from mapping.fusion import depth_to_points, pool_size
from mapping.geometry import invert_T
from mapping.metrics import completeness
from mapping.voxel_map import Label, VoxelMap
from mua_config.extras import install_hint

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
    """Wall p50/p99 and CPU (process) p50 of n calls, in ms. CPU time too because the 2-core machine is
    shared: under load the wall clock also counts waiting for a core (open3d may use both cores, so its
    CPU time can exceed its wall time)."""
    fn(0)  # untimed first call: allocator and cache warm-up
    wall, cpu = [], []
    for i in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn(i)
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return {
        "p50_ms": float(np.percentile(wall, 50)),
        "p99_ms": float(np.percentile(wall, 99)),
        "n": n,
        "cpu_p50_ms": float(np.percentile(cpu, 50)),
    }


RESOLUTIONS = ((320, 240), (640, 480), (1280, 720))


def scaled_camera(width: int, height: int) -> Camera:
    """The default camera's field of view at another resolution (TinyRenderer principal point)."""
    s = width / Camera().width
    f = Camera().fx * s
    return Camera(width=width, height=height, fx=f, fy=f, cx=width / 2, cy=height / 2 - 1)


def _octomap_insert(views: list[tuple[np.ndarray, np.ndarray]], cam: Camera, n: int) -> dict[str, float]:
    import octomap  # type: ignore[import-not-found]  # lazy, optional (bench extra)

    tree = octomap.OcTree(0.03)
    clouds = [(depth_to_points(d, cam.K, T, cam.max_depth_m), T[:3, 3].copy()) for d, T in views]

    def insert(i: int) -> None:
        pts, origin = clouds[i % len(clouds)]
        tree.insertPointCloud(pts, origin, maxrange=cam.max_depth_m)

    return _time(insert, n)


def _open3d_tsdf(views: list[tuple[np.ndarray, np.ndarray]], cam: Camera, n: int) -> dict[str, float]:
    o3d: Any = importlib.import_module("open3d")  # lazy, and untyped on purpose (its stubs are partial)
    o3c = o3d.core
    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"),
        attr_dtypes=(o3c.float32, o3c.float32),
        attr_channels=((1), (1)),
        voxel_size=0.03,
        block_resolution=8,
        block_count=20000,
        device=o3c.Device("CPU:0"),
    )
    K = o3c.Tensor(cam.K, dtype=o3c.float64)
    frames = [
        (np.ascontiguousarray(d, dtype=np.float32), o3c.Tensor(invert_T(T), dtype=o3c.float64))
        for d, T in views
    ]

    def integrate(i: int) -> None:
        depth, extrinsic = frames[i % len(frames)]
        image = o3d.t.geometry.Image(o3c.Tensor(depth))
        blocks = grid.compute_unique_block_coordinates(image, K, extrinsic, 1.0, cam.max_depth_m)
        grid.integrate(blocks, image, K, extrinsic, 1.0, cam.max_depth_m)

    return _time(integrate, n)


def _fusion_row(width: int, height: int, quick: bool, notes: list[str]) -> dict[str, Any]:
    """Ours (default rule), the exact rule, octomap and open3d TSDF on the same 8 frames."""
    n = 5 if quick else 200
    cam = scaled_camera(width, height)
    views = render_sphere_views(8, cam)
    pools = {"pooled": None, "exact": 1}
    timed: dict[str, dict[str, float]] = {}
    labels: dict[str, np.ndarray] = {}
    for name, pool in pools.items():
        m = VoxelMap()
        for depth, T in views:
            m.integrate(depth, cam.K, T, pool=pool)
        labels[name] = m.labels.copy()
        timed[name] = _time(
            lambda i, m=m, pool=pool: m.integrate(views[i % 8][0], cam.K, views[i % 8][1], pool=pool),  # type: ignore[misc]
            n,
        )
    a, b = labels["exact"], labels["pooled"]
    observed = (a != Label.UNKNOWN) | (b != Label.UNKNOWN)
    row: dict[str, Any] = {
        "stage": f"integrate {width}x{height}",
        **timed["pooled"],
        "pool": pool_size(cam.K, 0.03, VoxelMap().config.max_range_m),
        "exact_p50_ms": timed["exact"]["p50_ms"],
        "exact_cpu_p50_ms": timed["exact"]["cpu_p50_ms"],
        "labels_differ_pct": 100.0 * float(((a != b) & observed).sum()) / max(int(observed.sum()), 1),
    }
    competitors = (("open3d_tsdf", _open3d_tsdf, n), ("octomap", _octomap_insert, 1 if quick else 5))
    for name, fn, reps in competitors:
        try:
            other = fn(views, cam, reps)
            row[f"{name}_p50_ms"], row[f"{name}_cpu_p50_ms"] = other["p50_ms"], other["cpu_p50_ms"]
        except ImportError as exc:
            notes.append(f"{name} skipped at {width}x{height}: {exc} ({install_hint('bench')})")
    return row


def run(quick: bool = False) -> dict[str, Any]:
    """Time fusion, frontier extraction (both rules), label queries and completeness on the default grid."""
    n = 5 if quick else 200
    notes: list[str] = []
    rows = [_fusion_row(w, h, quick, notes) for w, h in RESOLUTIONS]
    cam = Camera()
    views = render_sphere_views(8, cam)
    m = VoxelMap()
    for depth, T in views[:2]:  # warm up and start from a partly observed map, as in an episode
        m.integrate(depth, cam.K, T)
    m_fo = m.with_frontier_rule("free_occupied")

    rows += [
        {"stage": "frontier (boundary)", **_time(lambda i: m.frontier(), n)},
        {"stage": "frontier (free_occupied)", **_time(lambda i: m_fo.frontier(), n)},
        {"stage": "centers(OCCUPIED)", **_time(lambda i: m.centers(Label.OCCUPIED), n)},
    ]
    gt = np.vstack([depth_to_points(d, cam.K, T) for d, T in views])
    rec = gt[: len(gt) // 2]
    rows.append(
        {"stage": f"completeness ({len(gt)} gt points)", **_time(lambda i: completeness(rec, gt, 0.03), n)}
    )
    by_res = {r["stage"].split()[-1]: r for r in rows[: len(RESOLUTIONS)]}
    ratio = by_res["1280x720"]["p50_ms"] / by_res["320x240"]["p50_ms"]
    notes = [
        f"grid {m.shape} = {int(np.prod(m.shape))} voxels at {m.resolution} m; frames: open3d ray cast "
        f"of a {_SPHERE_RADIUS} m sphere from {_STANDOFF_M} m, 8 viewpoints cycled",
        "targets: integrate <= 10 ms, frontier <= 5 ms (p50); <= 5 ms at 640x480 and 1280x720, "
        "1280x720 <= 1.5x 320x240, <= 2x open3d TSDF",
        f"integrate 1280x720 / 320x240 = {ratio:.2f}; pool = pixel block of the pooled rule (1 = exact); "
        "labels_differ_pct: pooled vs exact rule after 8 views, % of observed voxels",
        *notes,
        f"after the run: occupied {m.count(Label.OCCUPIED)}, free {m.count(Label.FREE)}, "
        f"frontier {len(m.frontier())}",
    ]
    return {"name": "mapping", "rows": rows, "notes": notes}
