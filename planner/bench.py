"""Planner benchmark on a realistic map: the pybullet_data bunny (scaled to 0.9 m) seen from 3 views,
rendered with open3d ray casting and fused into the default 3 cm ``VoxelMap``.

Stages timed (ms): cold clustering of both voxel sets, warm clustering, MVEE fitting, scoring of all
72 candidates x N=40 samples with exact clipping, the cold first plan (fresh planner), warm whole
plans; plus the speed ratio and area agreement of the fast scorer against the rasterizing reference,
measured in the same run. ``run`` returns rows; the ``mua-nbv bench`` CLI prints and stores them.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from estimator.belief import Belief
from mapping.camera import Camera
from mapping.geometry import invert_T, planar_T
from planner.config import PlannerConfig
from planner.ellipsoids import cluster_ellipsoids
from planner.planner import Planner
from planner.projection import project
from planner.proxy import EllipsoidProxy, VoxelSets
from planner.raster import raster_areas
from planner.score import _stack, expected_scores, relative_poses
from planner.threads import single_threaded_blas

NAME = "planner"
BUNNY_SIZE_M = 0.9


def _open3d() -> Any:
    """open3d, imported lazily (heavy; only the benchmark and tests need it) and untyped on purpose."""
    return importlib.import_module("open3d")


def bunny_path() -> Path:
    """``bunny.obj`` of the pybullet_data package, located without importing pybullet."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("pybullet_data is not installed")
    return Path(next(iter(spec.submodule_search_locations))) / "bunny.obj"


def _bunny_scene() -> Any:
    """open3d RaycastingScene of the bunny scaled to 0.9 m, standing on the ground at the object origin."""
    o3d = _open3d()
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
    o3d = _open3d()

    rays = scene.create_rays_pinhole(
        o3d.core.Tensor(cam.K), o3d.core.Tensor(invert_T(T_world_cam)), cam.width, cam.height
    )
    t_hit = scene.cast_rays(rays)["t_hit"].numpy()
    # the pinhole directions have unit z in the camera frame, so t_hit is the z-depth
    depth = np.where(np.isfinite(t_hit) & (t_hit <= cam.max_depth_m), t_hit, 0.0)
    return depth.astype(np.float32)


def _view(azimuth_rad: float, radius_m: float, cam: Camera) -> np.ndarray:
    x, y = radius_m * np.cos(azimuth_rad), radius_m * np.sin(azimuth_rad)
    return planar_T(x, y, azimuth_rad + np.pi) @ cam.T_base_cam


def _stats(samples_ms: list[float], stage: str, **extra: Any) -> dict[str, Any]:
    a = np.asarray(samples_ms)
    row = {
        "stage": stage,
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "n": a.size,
    }
    row.update(extra)
    return row


def _time(fn: Callable[[], Any], n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(1e3 * (time.perf_counter() - t0))
    return out


def run(quick: bool = False) -> dict[str, Any]:
    """Benchmark rows (see the module docstring); ``quick`` runs a few iterations only."""
    with single_threaded_blas():  # as inside Planner.plan, so the stage timings add up
        return _run(quick)


def _run(quick: bool) -> dict[str, Any]:
    from mapping import VoxelMap

    reps = 3 if quick else 30
    cfg = PlannerConfig()
    cam = cfg.camera
    scene = _bunny_scene()
    vmap = VoxelMap()
    for az in (0.0, 2.0, 4.0):  # three views at the stand-off distance
        T = _view(az, cfg.r_off_m, cam)
        vmap.integrate(render_depth(scene, cam, T), cam.K, T)
    sets = VoxelSets.from_map(vmap)
    notes = [f"map: {sets.frontier.shape[0]} frontier, {sets.occupied.shape[0]} occupied voxels at 3 cm"]

    # clustering: cold (no warm start) and warm (from the previous result on the same map)
    cold_proxy = EllipsoidProxy(PlannerConfig(warm_start=False))
    cold = _time(lambda: cold_proxy.fit(sets), max(2, reps // 3))
    proxy = EllipsoidProxy(cfg)
    fitted = proxy.fit(sets)
    warm_clust = []
    for _ in range(reps):
        fitted = proxy.fit(sets)
        warm_clust.append(fitted.clustering_ms)
    notes.append(f"mixtures: k_frontier={fitted.k_frontier}, k_occupied={fitted.k_occupied}")

    # MVEE fitting alone, on the cluster labels of the last fit
    lf, lo = fitted.labels_frontier, fitted.labels_occupied
    res = sets.resolution_m

    def fit_mvee() -> None:
        if lf is not None:
            cluster_ellipsoids(sets.frontier, lf, res, cfg.mvee_tol)
        if lo is not None:
            cluster_ellipsoids(sets.occupied, lo, res, cfg.mvee_tol)

    mvee = _time(fit_mvee, reps)

    # scoring 72 candidates x 40 samples (all candidates feasible)
    current = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.diag([0.01, 0.01, 0.004, 0.004]), q_c=0.01)
    predicted = current.predict(1.0)
    planner = Planner(cfg)
    wide = ((5.0, 0.0, np.pi), (100.0, 100.0), 1.0)
    plan0 = planner.plan(vmap, current, predicted, *wide, rng_seed=0)
    T_wc = np.stack([c.T_world_cam for c in plan0.candidates])
    states = predicted.sample(np.random.default_rng(0), cfg.n_samples)
    from mapping.geometry import planar_T_batch

    T_wo = planar_T_batch(states[:, :2], predicted.sample_headings(states))
    scoring = _time(
        lambda: expected_scores(T_wc, T_wo, fitted.frontier, fitted.occupied, cam, cfg.alpha).mean(axis=1),
        reps,
    )
    rows = [
        _stats(cold, "clustering_cold"),
        _stats(warm_clust, "clustering_warm"),
        _stats(mvee, "ellipsoids", n_ellipsoids=fitted.frontier.count + fitted.occupied.count),
        _stats(
            scoring,
            "scoring",
            pairs=int(T_wc.shape[0] * cfg.n_samples * (fitted.frontier.count + fitted.occupied.count)),
        ),
    ]

    # whole plans: the cold first plan of a fresh planner, then warm plans
    colds = []
    for _ in range(1 if quick else 3):
        fresh = Planner(cfg)
        t0 = time.perf_counter()
        fresh.plan(vmap, current, predicted, *wide, rng_seed=1)
        colds.append(1e3 * (time.perf_counter() - t0))
    warm = [planner.plan(vmap, current, predicted, *wide, rng_seed=i).timing_ms["total"] for i in range(reps)]
    rows.append(_stats(colds, "plan_cold"))
    rows.append(_stats(warm, "plan_warm", p90_ms=float(np.percentile(warm, 90))))

    # fast scorer vs the rasterizing reference on the same views
    n_views = 4 if quick else 16
    T_co = relative_poses(T_wc[:: max(1, T_wc.shape[0] // n_views)], T_wo[:1]).reshape(-1, 4, 4)
    ell, _ = _stack(fitted.frontier, fitted.occupied)
    fast = _time(lambda: project(T_co, ell, cam), 3)
    t0 = time.perf_counter()
    ref = raster_areas(T_co, ell, cam)
    ref_ms = 1e3 * (time.perf_counter() - t0)
    areas = project(T_co, ell, cam).area
    rel = float(abs(areas.sum() - ref.sum()) / max(ref.sum(), 1.0))
    rows.append(
        _stats(
            fast,
            "fast_projection",
            views=int(T_co.shape[0]),
            raster_ms=ref_ms,
            raster_over_fast=ref_ms / float(np.median(fast)),
            area_rel_diff=rel,
        )
    )
    notes.append(f"fast vs raster total area relative difference {rel:.2e} over {T_co.shape[0]} views")
    return {"name": NAME, "rows": rows, "notes": notes}
