"""Validated measurements as the smoother cores receive them, and their validation.

Validation is complete before any state is touched, so a rejected input leaves a smoother unchanged.
A ``Fix`` measures ``[px, py]``; a ``Pose`` measures the map frame's world pose
``[px + bx, py + by, theta + btheta]`` (``estimator.pose_model``) with its yaw already unwrapped
against the prediction, and says whether it starts pose tracking (then with the heading prior's mean).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.errors import InvalidMeasurementError


@dataclass(frozen=True, eq=False)
class Fix:
    """A planar position fix: noise ``sigma_m^2 I``, or the (2, 2) ``cov`` when given."""

    xy: np.ndarray
    sigma_m: float
    cov: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Pose:
    """A map-pose measurement ``z`` (3,) (x m, y m, yaw rad, unwrapped) with covariance ``cov`` (3, 3).

    ``start_heading_rad`` is None unless this pose starts pose tracking; then it is the mean of the
    heading prior (the nominal heading from velocity at that time).
    """

    z: np.ndarray
    cov: np.ndarray
    start_heading_rad: float | None = None


Measurement = Fix | Pose


def check_time(t_s: object) -> float:
    """A finite measurement time (s)."""
    if isinstance(t_s, bool) or not isinstance(t_s, int | float | np.floating | np.integer):
        raise InvalidMeasurementError(f"measurement time must be a number, got {t_s!r}")
    t = float(t_s)
    if not math.isfinite(t):
        raise InvalidMeasurementError(f"measurement time must be finite, got {t!r}")
    return t


def validate_fix(t_s: object, xy: object, sigma: object) -> tuple[float, np.ndarray, float | None]:
    """Checked ``(t_s, xy (2,), sigma or None)``; raises ``InvalidMeasurementError`` with one line."""
    t = check_time(t_s)
    try:
        z = np.array(xy, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMeasurementError(f"measurement xy must be 2 numbers, got {xy!r}") from None
    if z.shape != (2,):
        raise InvalidMeasurementError(f"measurement xy must have shape (2,), got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise InvalidMeasurementError(f"measurement xy must be finite, got {z.tolist()}")
    if sigma is None:
        return t, z, None
    if isinstance(sigma, bool) or not isinstance(sigma, int | float | np.floating | np.integer):
        raise InvalidMeasurementError(f"measurement sigma must be a number, got {sigma!r}")
    s = float(sigma)
    if not math.isfinite(s) or s <= 0:
        raise InvalidMeasurementError(f"measurement sigma must be finite and > 0, got {s!r}")
    return t, z, s


#: Relative asymmetry tolerated in a measurement covariance (a covariance computed in floating point,
#: e.g. sigma^2 I + s^2 h h^T, is symmetric only to rounding); it is symmetrized afterwards.
SYMMETRY_RTOL = 1e-9


def _matrix(cov: object, n: int, what: str) -> np.ndarray:
    try:
        c = np.array(cov, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMeasurementError(f"{what} must be {n}x{n} numbers, got {cov!r:.80}") from None
    if c.shape != (n, n):
        raise InvalidMeasurementError(f"{what} must have shape ({n}, {n}), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InvalidMeasurementError(f"{what} must be finite, got {c.tolist()}")
    if np.max(np.abs(c - c.T)) > SYMMETRY_RTOL * float(np.max(np.abs(c))):
        raise InvalidMeasurementError(f"{what} must be symmetric, got {c.tolist()}")
    return 0.5 * (c + c.T)


def validate_cov(cov: object) -> np.ndarray:
    """Checked (2, 2) measurement covariance, exactly symmetrized; raises ``InvalidMeasurementError``."""
    c = _matrix(cov, 2, "measurement cov")
    # Sylvester's criterion for 2x2: both leading minors positive <=> positive definite.
    if not (c[0, 0] > 0.0 and c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0] > 0.0):
        raise InvalidMeasurementError(f"measurement cov must be positive definite, got {c.tolist()}")
    return c


def validate_pose(
    t_s: object, pose: object, cov3: object, min_sigma_m: float, min_sigma_rad: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Checked ``(t_s, pose (3,), cov3 (3, 3))`` of a map-pose measurement.

    ``cov3`` must be finite, symmetric (to rounding) and positive definite, with every standard
    deviation of the position block at least ``min_sigma_m`` (its smallest eigenvalue, so a correlated
    near-singular block is caught too) and the yaw standard deviation at least ``min_sigma_rad``: a
    covariance claiming more precision than any registration has would pin the state.
    """
    t = check_time(t_s)
    try:
        z = np.array(pose, dtype=float)
    except (TypeError, ValueError):
        raise InvalidMeasurementError(f"pose must be 3 numbers (x, y, yaw), got {pose!r:.80}") from None
    if z.shape != (3,):
        raise InvalidMeasurementError(f"pose must have shape (3,), got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise InvalidMeasurementError(f"pose must be finite, got {z.tolist()}")
    c = _matrix(cov3, 3, "pose cov")
    try:
        L = np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise InvalidMeasurementError(f"pose cov must be positive definite, got {c.tolist()}") from None
    if not np.all(np.diag(L) > 0.0):
        raise InvalidMeasurementError(f"pose cov must be positive definite, got {c.tolist()}")
    min_var_xy = float(np.linalg.eigvalsh(c[:2, :2])[0])
    if min_var_xy < min_sigma_m**2:
        raise InvalidMeasurementError(
            f"pose cov: position sigma {math.sqrt(max(min_var_xy, 0.0)):.3g} m is below the floor"
            f" {min_sigma_m} m"
        )
    # the yaw sigma conditioned on the position: a strong x-yaw correlation is a precise yaw too
    cond_var_yaw = float(L[2, 2] ** 2)
    if cond_var_yaw < min_sigma_rad**2:
        raise InvalidMeasurementError(
            f"pose cov: yaw sigma {math.sqrt(cond_var_yaw):.3g} rad is below the floor {min_sigma_rad} rad"
        )
    return t, z, c
