"""Rigid transforms (4x4 homogeneous, ``T_a_b`` maps coordinates in frame b into frame a).

Frames (``docs/frames.md``): world z up; robot base x forward, z up; camera optical z forward,
x right, y down; the object frame has its origin at the planar object position and x along the heading.
"""

from __future__ import annotations

import math

import numpy as np

from mapping.errors import InvalidInputError

#: Rotation taking optical-frame coordinates into a base-like frame (x fwd, y left, z up):
#: optical z (forward) -> base x, optical x (right) -> base -y, optical y (down) -> base -z.
R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_of(T: np.ndarray) -> float:
    """Yaw (rad) of a transform's rotation about z, ``atan2(R[1, 0], R[0, 0])``; ``T`` (3, 3) or (4, 4)."""
    return math.atan2(float(T[1, 0]), float(T[0, 0]))


def rot_z(yaw_rad: float) -> np.ndarray:
    """Rotation about z by ``yaw_rad``, shape (3, 3)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous transform from rotation (3, 3) and translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def planar_T(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> np.ndarray:
    """``T_world_frame`` of a planar pose (zero roll and pitch), shape (4, 4)."""
    return make_T(rot_z(yaw_rad), np.array([x_m, y_m, z_m]))


def planar_T_batch(xy: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """Planar poses for ``xy`` (n, 2) and ``yaw_rad`` (n,), shape (n, 4, 4)."""
    n = xy.shape[0]
    T = np.zeros((n, 4, 4))
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, :2, 3] = xy
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (..., 4, 4) without a general matrix inverse."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Points (n, 3) expressed in frame b, mapped into frame a."""
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def check_rigid(T: np.ndarray, name: str = "T", tol: float = 1e-6) -> np.ndarray:
    """Return ``T`` as float (4, 4) or raise ``InvalidInputError`` if it is not a finite rigid transform."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InvalidInputError(f"{name} must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (
        not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=tol)
        or not np.allclose(R @ R.T, np.eye(3), atol=tol)
        or np.linalg.det(R) < 0.0
    ):
        raise InvalidInputError(f"{name} is not rigid (rotation not orthonormal or last row not 0 0 0 1)")
    return T
