"""Pinhole depth camera and its mount on the robot base (defaults follow the paper).

The default principal point follows pybullet's TinyRenderer pixel convention (cx = W/2, cy = H/2 - 1,
measured; any other point leaves a 2-3 mm error at 1.7 m): with it, back-projected rendered depth lies
on the mesh to 0.01 mm. The same model is used by the planner to score candidate views, so scoring and
rendering agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.errors import InvalidInputError
from mapping.geometry import R_BASE_OPTICAL, make_T


@dataclass(frozen=True)
class Camera:
    """Intrinsics (pixels), image size, depth range (m) and the base -> optical mount translation (m)."""

    width: int = 320
    height: int = 240
    fx: float = 277.19
    fy: float = 277.19
    cx: float = 160.0
    cy: float = 119.0
    min_depth_m: float = 0.1
    max_depth_m: float = 2.5
    mount_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.3)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise InvalidInputError("camera width, height, fx and fy must be positive")
        if not 0 < self.min_depth_m < self.max_depth_m:
            raise InvalidInputError("camera depth range must satisfy 0 < min_depth_m < max_depth_m")

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def T_base_cam(self) -> np.ndarray:
        """Base -> camera optical frame extrinsics (4, 4): camera looks along base x, level."""
        return make_T(R_BASE_OPTICAL, np.array(self.mount_xyz_m, dtype=float))
