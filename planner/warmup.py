"""Compile (or load from the cache) every planner and fusion kernel ahead of the first real plan.

``warmup()`` plans once on a small synthetic scene (a half-seen spherical shell, an object moving at
0.5 m/s) and fuses two synthetic frames (the exact rule and a pooled one), which calls each compiled
kernel with the argument types real plans and frames use, so numba compiles exactly the signatures
later processes load from ``kernels.cache_dir()``.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from planner import kernels

log = logging.getLogger(__name__)


def warmup() -> float:
    """Plan once on a synthetic scene; returns the wall time (s). A no-op (0.0) without numba."""
    if not kernels.enabled():
        return 0.0
    from estimator.belief import Belief
    from planner.config import PlannerConfig
    from planner.planner import Planner
    from planner.proxy import VoxelSets

    t0 = time.perf_counter()
    res_m = 0.03
    g = np.mgrid[-0.45:0.45:res_m, -0.45:0.45:res_m, 0.02:0.92:res_m].reshape(3, -1).T
    r = np.linalg.norm(g - np.array([0.0, 0.0, 0.45]), axis=1)
    shell = g[(r > 0.40) & (r < 0.43)]
    sets = VoxelSets(shell[(shell[:, 0] <= 0.1) & (shell[:, 0] > 0.0)], shell[shell[:, 0] > 0.1], res_m)
    current = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.diag([0.01, 0.01, 0.004, 0.004]), q_c=0.01)
    Planner(PlannerConfig()).plan(
        sets, current, current.predict(1.0), (2.0, 0.0, np.pi), (100.0, 100.0), 1.0, rng_seed=0
    )
    _warm_fusion()
    wall_s = time.perf_counter() - t0
    log.info("planner kernels ready in %.2f s (cache %s)", wall_s, kernels.cache_dir())
    return wall_s


def _warm_fusion() -> None:
    """Fuse a flat wall at 320x240 (exact rule) and 640x480 (pooled): every fusion kernel compiled."""
    from mapping import Camera, VoxelMap

    T_obj_cam = np.array(  # optical axis along +x, 1.5 m before the origin
        [[0.0, 0.0, 1.0, -1.5], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0]]
    )
    for w, h in ((320, 240), (640, 480)):
        s = w / 320
        cam = Camera(width=w, height=h, fx=277.19 * s, fy=277.19 * s, cx=w / 2, cy=h / 2 - 1)
        VoxelMap().integrate(np.full((h, w), 1.6, dtype=np.float32), cam.K, T_obj_cam)
