"""The depth frame message: what a camera hands to the map (owned by ``mapping``, carried on the wire)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """One depth image: ``depth_m`` (H, W) float32 z-depth (0/NaN/inf = no return), ``K`` (3, 3),
    ``T_world_cam`` (4, 4) optical-frame pose, source time ``t_s``, running ``seq``."""

    t_s: float
    depth_m: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    seq: int = 0
