"""The pose-tracking extension of the state: heading, yaw rate and the map anchor (all linear).

Before the first pose measurement the state is the paper's ``[px, py, vx, vy]``. The first pose
measurement augments it to the 9-vector::

    [px, py, vx, vy, theta, omega, bx, by, btheta]

- ``(theta, omega)``: the object's heading (rad, unwrapped: it is never wrapped inside the state) and
  yaw rate (rad/s), a 1-D WNOA process of its own with PSD ``q_yaw`` (rad^2/s^3);
- ``b = (bx, by, btheta)``: the anchor, the world-frame offset of the map frame from the object frame,
  a random walk with PSD ``q_anchor`` (m^2/s, on bx and by) and ``q_anchor_yaw`` (rad^2/s, on btheta).

A pose measurement (scan-to-map registration) observes the map frame's world pose
``z = H_MAP @ x = [px + bx, py + by, theta + btheta]``; a position fix still observes ``[px, py]``.
Everything is linear, so the Kalman reference and the GTSAM graphs compute the same Gaussian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator.motion import process_noise, transition

N_BASE = 4
N_FULL = 9
STATE_NAMES = ("px", "py", "vx", "vy", "theta", "omega", "bx", "by", "btheta")
THETA, OMEGA = 4, 5
ANCHOR = slice(6, 9)

#: Rows of the object pose ``(px, py, theta)`` and of the map pose ``(px + bx, py + by, theta + btheta)``.
H_OBJECT = np.zeros((3, N_FULL))
H_OBJECT[0, 0] = H_OBJECT[1, 1] = H_OBJECT[2, THETA] = 1.0
H_MAP = H_OBJECT.copy()
H_MAP[0, 6] = H_MAP[1, 7] = H_MAP[2, 8] = 1.0
H_OBJECT.setflags(write=False)
H_MAP.setflags(write=False)


def wrap_angle(a: float) -> float:
    """``a`` wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def unwrap_to(angle_rad: float, reference_rad: float) -> float:
    """The representative of ``angle_rad`` (mod 2 pi) within pi of ``reference_rad``."""
    return reference_rad + wrap_angle(angle_rad - reference_rad)


def yaw_transition(dt_s: float) -> np.ndarray:
    """``[[1, dt], [0, 1]]`` of the 1-D WNOA heading process."""
    return np.array([[1.0, dt_s], [0.0, 1.0]])


def yaw_process_noise(dt_s: float, q_yaw: float) -> np.ndarray:
    """Discrete noise ``q_yaw [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` of the heading process."""
    return q_yaw * np.array([[dt_s**3 / 3.0, dt_s**2 / 2.0], [dt_s**2 / 2.0, dt_s]])


def anchor_process_noise(dt_s: float, q_anchor: float, q_anchor_yaw: float) -> np.ndarray:
    """Diagonal random-walk noise of the anchor over ``dt_s`` (3, 3)."""
    return np.diag([q_anchor * dt_s, q_anchor * dt_s, q_anchor_yaw * dt_s])


def full_transition(dt_s: float) -> np.ndarray:
    """State transition of the 9-state (9, 9): block-diagonal WNOA, heading WNOA, identity anchor."""
    phi = np.eye(N_FULL)
    phi[:4, :4] = transition(dt_s)
    phi[THETA, OMEGA] = dt_s
    return phi


def full_process_noise(
    dt_s: float, q_c: float, q_yaw: float, q_anchor: float, q_anchor_yaw: float
) -> np.ndarray:
    """Discrete process noise of the 9-state (9, 9), block-diagonal."""
    Q = np.zeros((N_FULL, N_FULL))
    Q[:4, :4] = process_noise(dt_s, q_c)
    Q[4:6, 4:6] = yaw_process_noise(dt_s, q_yaw)
    Q[ANCHOR, ANCHOR] = anchor_process_noise(dt_s, q_anchor, q_anchor_yaw)
    return Q


def propagate_full(
    mean: np.ndarray, cov: np.ndarray, dt_s: float, q_c: float, q_yaw: float, q_anchor: float,
    q_anchor_yaw: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form prediction of the 9-state over ``dt_s``."""
    phi = full_transition(dt_s)
    new_cov = phi @ cov @ phi.T + full_process_noise(dt_s, q_c, q_yaw, q_anchor, q_anchor_yaw)
    return phi @ mean, 0.5 * (new_cov + new_cov.T)


def augmentation_prior(
    heading_rad: float, init_yaw_var: float, init_yaw_rate_var: float, anchor_sigma_xy_m: float,
    anchor_sigma_yaw_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean (5,) and diagonal covariance (5, 5) of ``[theta, omega, bx, by, btheta]`` when pose tracking
    starts: the nominal heading, zero yaw rate, zero anchor; independent of the 4-state."""
    mean = np.array([heading_rad, 0.0, 0.0, 0.0, 0.0])
    sxy2 = anchor_sigma_xy_m**2
    var = [init_yaw_var, init_yaw_rate_var, sxy2, sxy2, anchor_sigma_yaw_rad**2]
    return mean, np.diag(var)


def augment(
    mean4: np.ndarray, cov4: np.ndarray, prior_mean: np.ndarray, prior_cov: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The 9-state ``([mean4, prior_mean], blockdiag(cov4, prior_cov))``."""
    cov = np.zeros((N_FULL, N_FULL))
    cov[:4, :4] = cov4
    cov[4:, 4:] = prior_cov
    return np.concatenate([mean4, prior_mean]), cov


@dataclass(frozen=True)
class PoseParams:
    """The pose-tracking parameters a core needs (validated by ``SmootherConfig``)."""

    q_yaw: float = 0.05
    q_anchor: float = 2e-4
    q_anchor_yaw: float = 1e-6
    init_yaw_var: float = 2.0
    init_yaw_rate_var: float = 0.25
    anchor_sigma_xy_m: float = 0.15
    anchor_sigma_yaw_rad: float = 0.35

    def prior(self, heading_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """``augmentation_prior`` with these settings."""
        return augmentation_prior(
            heading_rad, self.init_yaw_var, self.init_yaw_rate_var, self.anchor_sigma_xy_m,
            self.anchor_sigma_yaw_rad,
        )
