"""Compile (or load from the cache) every planner kernel ahead of the first real plan.

``warmup()`` plans once on a small synthetic scene (a half-seen spherical shell, an object moving at
0.5 m/s), which calls each compiled kernel with the argument types a real plan uses, so numba compiles
exactly the signatures later plans load from ``kernels.cache_dir()``.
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
    wall_s = time.perf_counter() - t0
    log.info("planner kernels ready in %.2f s (cache %s)", wall_s, kernels.cache_dir())
    return wall_s
