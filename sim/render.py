"""Depth rendering math for pybullet's TinyRenderer: view and projection matrices, depth linearisation.

TinyRenderer conventions, measured: a symmetric frustum puts the principal
point at pixel (W/2, H/2 - 1) in (column, row) index coordinates; matrices are column-major; the camera
is an OpenGL camera (x right, y up, looking along -z), i.e. the optical frame with y and z flipped. A
principal point elsewhere is obtained by shifting the frustum (``projection_matrix``).
"""

from __future__ import annotations

import numpy as np

from mapping.camera import Camera
from mapping.geometry import invert_T

#: optical (x right, y down, z forward) -> OpenGL camera (x right, y up, z backward)
_T_OPTICAL_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def view_matrix(T_world_cam: np.ndarray) -> list[float]:
    """pybullet view matrix (16 floats, column-major) of an optical-frame camera pose (4, 4)."""
    T_world_gl = T_world_cam @ _T_OPTICAL_GL
    return [float(v) for v in invert_T(T_world_gl).flatten(order="F")]


def projection_matrix(camera: Camera, near_m: float, far_m: float) -> list[float]:
    """OpenGL projection (16 floats, column-major) reproducing ``camera.K`` on TinyRenderer's pixel grid."""
    W, H = camera.width, camera.height
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * camera.fx / W
    P[1, 1] = 2.0 * camera.fy / H
    # Frustum shifts that move the principal point from TinyRenderer's (W/2, H/2 - 1) to (cx, cy).
    P[0, 2] = (W - 2.0 * camera.cx) / W
    P[1, 2] = 2.0 * (camera.cy - (H / 2.0 - 1.0)) / H
    P[2, 2] = -(far_m + near_m) / (far_m - near_m)
    P[2, 3] = -2.0 * far_m * near_m / (far_m - near_m)
    P[3, 2] = -1.0
    return [float(v) for v in P.flatten(order="F")]


def linearise_depth(zbuffer: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """Metric z-depth (same shape) from an OpenGL depth buffer in [0, 1]."""
    z = np.asarray(zbuffer, dtype=np.float64)
    return far_m * near_m / (far_m - (far_m - near_m) * z)


def T_world_cam_of(robot_pose: tuple[float, float, float], camera: Camera) -> np.ndarray:
    """Optical-frame camera pose (4, 4) of a robot at planar pose (x_m, y_m, yaw_rad)."""
    from mapping.geometry import planar_T

    x, y, yaw = robot_pose
    return planar_T(x, y, yaw) @ camera.T_base_cam
