"""Ground truth in the object frame: the paper's merged depth views, and points sampled on the mesh surface.

The voxel completeness (the paper's metric) keeps its ground truth from rendered views (below); the
shape metrics (``mapping.shape_metrics``) score against ``sample_surface``: points drawn uniformly by
area on the mesh's triangles, seeded, at a stated spacing, so a ground-truth point is within a few
millimetres of every surface point and τ = 1 cm measures the reconstruction, not the sampling.

The rendered views (paper Sec. "Experimental Goals and Metrics"): the ground truth merges depth
observations from robot-accessible viewpoints uniformly spaced around the object. Here: ``n_views``
(24) robot poses on a circle of radius ``r_off_m`` (1.7 m) around the object at the identity pose,
each facing the object's origin, rendered noise-free with the episode's camera. The result is cached
on disk (``.npz``) keyed by the normalised mesh, the camera and the view geometry, so every run and
every worker process reuses it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
from pathlib import Path

import numpy as np

from mapping.camera import Camera
from mapping.fusion import backproject
from mapping.geometry import transform_points
from sim.meshes import TargetMesh
from sim.render import T_world_cam_of

log = logging.getLogger(__name__)

DEFAULT_CACHE_DIR = Path("~/.cache/mua-nbv")
_CACHE_VERSION = 1


def backproject_depth(depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    """Camera-frame points (n, 3) of the valid (> 0, finite) pixels of ``depth_m`` (H, W)
    (``mapping.backproject`` with the camera's intrinsics)."""
    return backproject(depth_m, camera.K)


#: Mean spacing of the surface samples: sqrt(area / n) = 4 mm. For uniform samples of density
#: 1/spacing² the distance from a surface point to its nearest sample is Rayleigh-like: median 1.9 mm,
#: beyond 5 mm for 0.7 % of the surface, beyond 1 cm for none (exp(-19.6)).
SURFACE_SPACING_M = 0.004
#: Triangles lying on the ground (every vertex within this height of z = 0) are never visible to a
#: camera above the floor; they are left out of the surface ground truth.
GROUND_CONTACT_M = 0.005


def sample_surface(target: TargetMesh, spacing_m: float = SURFACE_SPACING_M, seed: int = 0) -> np.ndarray:
    """Object-frame points (n, 3) float64 drawn uniformly by area on the mesh's triangles (the ones on
    the ground left out), n = round(area / spacing_m²): mean spacing ``spacing_m``; same seed, same
    points."""
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"spacing_m must be > 0, got {spacing_m!r}")
    tri = np.asarray(target.vertices, dtype=float)[np.asarray(target.triangles)]  # (m, 3, 3)
    tri = tri[tri[:, :, 2].max(axis=1) > GROUND_CONTACT_M]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    total = float(area.sum())
    n = round(total / spacing_m**2)
    if n == 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EA]))
    face = rng.choice(len(tri), size=n, p=area / total)
    u, v = rng.uniform(size=(2, n))
    flip = u + v > 1.0  # fold the unit square onto the triangle: uniform barycentric coordinates
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    return tri[face, 0] + u[:, None] * e1[face] + v[:, None] * e2[face]


def gt_view_poses(n_views: int, r_off_m: float) -> list[tuple[float, float, float]]:
    """Robot base poses (x, y, yaw) every 360/n_views degrees on a circle, each facing the origin."""
    poses = []
    for i in range(n_views):
        a = 2.0 * math.pi * i / n_views
        poses.append((r_off_m * math.cos(a), r_off_m * math.sin(a), math.atan2(-math.sin(a), -math.cos(a))))
    return poses


def cache_key(target: TargetMesh, camera: Camera, n_views: int, r_off_m: float) -> str:
    """Stable key of one ground truth (mesh content, camera, view geometry, format version)."""
    spec = {
        "v": _CACHE_VERSION,
        "mesh": target.digest,
        "camera": dataclasses.asdict(camera),
        "n_views": n_views,
        "r_off_m": round(r_off_m, 9),
    }
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]


def render_ground_truth(
    target: TargetMesh, camera: Camera, n_views: int = 24, r_off_m: float = 1.7
) -> np.ndarray:
    """Merged object-frame points (n, 3) float32 from ``n_views`` noise-free depth views around the object."""
    from sim.world import World

    clouds = []
    with World(target, camera) as world:
        world.set_object_pose(0.0, 0.0, 0.0)  # object frame = world frame
        for pose in gt_view_poses(n_views, r_off_m):
            T_world_cam = T_world_cam_of(pose, camera)
            depth = world.render_depth(T_world_cam)
            clouds.append(transform_points(T_world_cam, backproject_depth(depth, camera)))
    return np.concatenate(clouds, axis=0).astype(np.float32)


def load_ground_truth(
    target: TargetMesh,
    camera: Camera,
    *,
    n_views: int = 24,
    r_off_m: float = 1.7,
    cache_dir: str | Path | None = DEFAULT_CACHE_DIR,
) -> tuple[np.ndarray, bool]:
    """Ground-truth points (n, 3) in the object frame and whether they came from the cache.

    ``cache_dir=None`` disables the cache. Writes are atomic (temp file + rename) because several
    worker processes may fill the same cache at once.
    """
    if cache_dir is None:
        return render_ground_truth(target, camera, n_views, r_off_m), False
    directory = Path(cache_dir).expanduser()
    path = directory / f"gt-{cache_key(target, camera, n_views, r_off_m)}.npz"
    if path.is_file():
        try:
            with np.load(path) as data:
                return data["points"], True
        except (OSError, KeyError, ValueError) as exc:
            log.warning("ground-truth cache %s unreadable (%s); re-rendering", path, exc)
    points = render_ground_truth(target, camera, n_views, r_off_m)
    directory.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, points=points, target=np.array(target.name))
    os.replace(tmp, path)
    log.info("ground truth for %s: %d points cached at %s", target.name, len(points), path)
    return points, False
