"""The pose-tracking extension of the state: heading, yaw rate and the map anchor (all linear).

Before the first pose measurement the state is the paper's ``[px, py, vx, vy]``. The first pose
measurement augments it to the 9-vector::

    [px, py, vx, vy, theta, omega, bx, by, btheta]

- ``(theta, omega)``: the object's heading (rad, unwrapped: it is never wrapped inside the state) and
  yaw rate (rad/s), a 1-D WNOA process of its own with PSD ``q_yaw`` (rad^2/s^3);
- ``b = (bx, by, btheta)``: the anchor, the world-frame offset of the map frame from the object frame,
  a random walk with PSD ``q_anchor`` (m^2/s, on bx and by) and ``q_anchor_yaw`` (rad^2/s, on btheta).
  With ``anchor_turns`` the translation also turns with the object (the true offset is body-fixed,
  ``b_xy = R(theta) a``): ``b_xy(t + dt) = R(omega0 dt) b_xy(t) + w``, ``omega0`` the yaw rate of the
  state's prediction (``anchor_rate``; the WNOA prediction's yaw rate is constant over the step, so
  this is exact for a constant turn rate). ``omega0`` is a deterministic function of the prior, taken
  where the lateral factor's linearization point is taken, so the transition is a known linear map
  that every backend builds identically. Its error is first order in the yaw-rate error:
  ``|b| |domega| dt`` per step (0.15 m x 0.05 rad/s x 1 s ~ 8 mm), which the random walk absorbs.

A pose measurement (scan-to-map registration) observes the map frame's world pose
``z = H_MAP @ x = [px + bx, py + by, theta + btheta]``; a position fix still observes ``[px, py]``.

Optionally (``lateral_sigma_mps``), every pose-tracking state carries one **lateral-velocity factor**:
the object moves along its heading (ground vehicles, boats, animals; the simulator's paths), so the
velocity perpendicular to it is ~0, ``h(theta, v) = -sin(theta) vx + cos(theta) vy = 0 + n``,
``n ~ N(0, lateral_sigma_mps^2)`` (side-slip). It is what separates the heading from the anchor yaw
(a registration sees only their sum). It is linearized once, at the state's prediction
``(theta0, v0)`` (``lateral_row``), a deterministic function of the prior, so every backend builds
the same linear factor and the model stays exactly Gaussian. The linear factor's error at a point
``dtheta``, ``dv`` away from the linearization point is second order: at most ``s dtheta^2 / 2 +
|dv| |dtheta|`` with ``s`` the speed (at a 20 deg heading error and 0.5 m/s, ~0.03 m/s).
Everything is linear, so the Kalman reference and the GTSAM graphs compute the same Gaussian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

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


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: np.ndarray) -> np.ndarray: ...
def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """``a`` (a float, or elementwise an array) wrapped to [-pi, pi): the estimator's own wrap, as
    ``mapping.geometry.wrap_angle`` (the cores do not import each other)."""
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


def anchor_transition(dt_s: float, omega0: float | None) -> np.ndarray:
    """Transition (3, 3) of the anchor over ``dt_s``: identity (``omega0`` None), else the translation
    rotated by ``omega0 dt_s`` and the yaw unchanged."""
    phi = np.eye(3)
    if omega0 is not None:
        c, s = math.cos(omega0 * dt_s), math.sin(omega0 * dt_s)
        phi[0, 0], phi[0, 1], phi[1, 0], phi[1, 1] = c, -s, s, c
    return phi


def anchor_rate(mean_prev: np.ndarray, turns: bool) -> float | None:
    """``omega0`` of the anchor transition from ``mean_prev`` (9,) to the next state: the yaw rate of
    the prediction (constant over the step under the WNOA prior), or None when the anchor does not turn."""
    return float(mean_prev[OMEGA]) if turns else None


def full_transition(dt_s: float, omega0: float | None = None) -> np.ndarray:
    """State transition of the 9-state (9, 9): block-diagonal WNOA, heading WNOA, and the anchor
    (identity, or its translation rotated by ``omega0 dt_s``; ``anchor_transition``)."""
    phi = np.eye(N_FULL)
    phi[:4, :4] = transition(dt_s)
    phi[THETA, OMEGA] = dt_s
    if omega0 is not None:
        phi[ANCHOR, ANCHOR] = anchor_transition(dt_s, omega0)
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
    q_anchor_yaw: float, omega0: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form prediction of the 9-state over ``dt_s`` (the anchor turning by ``omega0 dt_s``
    unless ``omega0`` is None)."""
    phi = full_transition(dt_s, omega0)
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


def lateral_row(theta0: float, v0: np.ndarray) -> tuple[np.ndarray, float]:
    """The lateral-velocity factor linearized at ``(theta0, v0)``: ``(row (9,), rhs)`` of the linear
    measurement ``row @ x = rhs``, i.e. ``n0 . v - s0 theta = -s0 theta0`` with the lateral direction
    ``n0 = (-sin theta0, cos theta0)`` and the speed along the heading
    ``s0 = cos theta0 v0x + sin theta0 v0y`` (at zero speed: ``n0 . v = 0``)."""
    c, s = math.cos(theta0), math.sin(theta0)
    s0 = c * float(v0[0]) + s * float(v0[1])
    row = np.zeros(N_FULL)
    row[2], row[3], row[THETA] = -s, c, -s0
    return row, -s0 * theta0


def lateral_prediction(mean_prev: np.ndarray, dt_s: float) -> tuple[float, np.ndarray]:
    """``(theta0, v0)`` of the 9-state prediction ``dt_s`` after ``mean_prev`` (the linearization
    point of a new state's lateral factor)."""
    return float(mean_prev[THETA] + dt_s * mean_prev[OMEGA]), np.asarray(mean_prev[2:4], dtype=float).copy()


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
    #: sigma of the lateral-velocity factor (m/s); None: no such factor
    lateral_sigma_mps: float | None = 0.1
    #: the anchor's translation turns with the predicted yaw rate (``anchor_transition``)
    anchor_turns: bool = True

    def prior(self, heading_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """``augmentation_prior`` with these settings."""
        return augmentation_prior(
            heading_rad, self.init_yaw_var, self.init_yaw_rate_var, self.anchor_sigma_xy_m,
            self.anchor_sigma_yaw_rad,
        )
