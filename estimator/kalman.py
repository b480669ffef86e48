"""``kalman`` backend: a numpy Kalman filter over ALL measurements — the exact reference.

Choice (documented in docs/estimator-model.md): a fixed-lag smoother marginalizes dropped states into
a prior, so its latest-state marginal equals the Kalman filter over the full history (~1e-14), not a
filter re-run on the last ``window`` measurements alone (which differs by ~3e-3). This backend is
therefore the full-history filter. ``window`` only sets how many checkpoints it keeps: the filter state
just before the first measurement of each of the last ``window`` states, from which the smoother
re-filters when a measurement arrives out of order. Robust losses are not supported (the config
rejects them).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from estimator.errors import ConfigError
from estimator.measurements import Fix, Measurement, Pose
from estimator.motion import propagate
from estimator.pose_model import (
    H_MAP,
    PoseParams,
    anchor_rate,
    augment,
    lateral_prediction,
    lateral_row,
    propagate_full,
)


@dataclass(frozen=True, eq=False)
class KalmanCheckpoint:
    """The filter at time ``t`` before any measurement of that state was applied."""

    t: float
    mean: np.ndarray
    cov: np.ndarray


def _inv_3x3(S: np.ndarray) -> np.ndarray:
    """Inverse of a (3, 3) matrix by its adjugate (LAPACK's threaded solve stalls when cores are busy)."""
    a, b, c = S[0]
    d, e, f = S[1]
    g, h, i = S[2]
    adj = np.array([
        [e * i - f * h, c * h - b * i, b * f - c * e],
        [f * g - d * i, a * i - c * g, c * d - a * f],
        [d * h - e * g, b * g - a * h, a * e - b * d],
    ])
    return adj / (a * adj[0, 0] + b * adj[1, 0] + c * adj[2, 0])


class KalmanCore:
    """Full-history Kalman filter: WNOA motion prior, position fixes, and (after the first pose
    measurement) the 9-state with heading, yaw rate and anchor."""

    def __init__(
        self, *, q_c: float, window: int, init_pos_var: float, init_vel_var: float,
        robust: str | None = None, robust_k: float = 1.345, pose: PoseParams | None = None,
    ) -> None:
        del robust_k  # robust is rejected by SmootherConfig
        if robust is not None:
            raise ConfigError("smoother.robust: the kalman backend has no robust loss; use isam2 or batch")
        self._q_c = q_c
        self._pose = PoseParams() if pose is None else pose
        self._init_cov = np.diag([init_pos_var, init_pos_var, init_vel_var, init_vel_var])
        self._t = 0.0
        self._mean = np.zeros(4)
        self._cov = np.eye(4)
        self._started = False
        # one checkpoint per kept state; None stands for "before the first measurement ever"
        self._checkpoints: deque[KalmanCheckpoint | None] = deque(maxlen=window)

    @property
    def pose_tracking(self) -> bool:
        """True once the state has been augmented by a pose measurement."""
        return self._mean.shape[0] > 4

    def mean(self) -> np.ndarray:
        """Mean of the latest state, (4,) or (9,)."""
        return self._mean.copy()

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of the latest state."""
        return self._mean.copy(), self._cov.copy()

    def checkpoint(self) -> KalmanCheckpoint | None:
        """The filter before the oldest kept state's measurements (None: replay from the start)."""
        return self._checkpoints[0] if self._checkpoints else None

    def restore(self, ckpt: KalmanCheckpoint) -> None:
        """Start from ``ckpt`` (a fresh core only); the next measurement at ``ckpt.t`` is on that state."""
        self._t, self._mean, self._cov = ckpt.t, ckpt.mean.copy(), ckpt.cov.copy()
        self._started = True
        self._checkpoints.clear()
        self._checkpoints.append(ckpt)

    def apply(self, t_s: float, m: Measurement) -> None:
        """Apply ``m`` at ``t_s`` >= the latest time (a later time first predicts to it)."""
        if not self._started:
            if not isinstance(m, Fix):
                raise ConfigError("the first measurement must be a position fix")
            # Prior N([xy, 0, 0], diag(init vars)), then xy applied as a measurement.
            self._t = t_s
            self._mean = np.array([m.xy[0], m.xy[1], 0.0, 0.0])
            self._cov = self._init_cov.copy()
            self._started = True
            self._checkpoints.append(None)
        elif t_s > self._t:
            if self.pose_tracking:
                p = self._pose
                theta0, v0 = lateral_prediction(self._mean, t_s - self._t)
                omega0 = anchor_rate(self._mean, p.anchor_turns)  # from the same prior as theta0, v0
                self._mean, self._cov = propagate_full(
                    self._mean, self._cov, t_s - self._t, self._q_c, p.q_yaw, p.q_anchor, p.q_anchor_yaw,
                    omega0,
                )
                self._apply_lateral(theta0, v0)  # part of the state's prior: before its checkpoint
            else:
                self._mean, self._cov = propagate(self._mean, self._cov, t_s - self._t, self._q_c)
            self._t = t_s
            self._checkpoints.append(KalmanCheckpoint(t_s, self._mean.copy(), self._cov.copy()))
        if isinstance(m, Fix):
            self._apply_fix(m)
        else:
            self._apply_pose(m)

    def _apply_fix(self, m: Fix) -> None:
        """Measurement update with ``H = [I 0]``, ``R = cov`` or ``sigma^2 I`` (then symmetrized)."""
        P = self._cov
        R = m.sigma_m**2 * np.eye(2) if m.cov is None else m.cov
        S = P[:2, :2] + R
        # 2x2 inverse in closed form: LAPACK's threaded solve stalls for ms when the cores are busy
        S_inv = np.array([[S[1, 1], -S[0, 1]], [-S[1, 0], S[0, 0]]]) / (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0])
        K = P[:, :2] @ S_inv  # (n, 2) = P H^T S^-1
        self._mean = self._mean + K @ (m.xy - self._mean[:2])
        cov = P - K @ S @ K.T
        self._cov = 0.5 * (cov + cov.T)

    def _apply_pose(self, m: Pose) -> None:
        """Augment at the first pose, then the update with ``H = H_MAP`` (3, 9), ``R = m.cov``."""
        if m.start_heading_rad is not None:
            if self.pose_tracking:
                raise ConfigError("pose tracking has already started")
            self._mean, self._cov = augment(self._mean, self._cov, *self._pose.prior(m.start_heading_rad))
            self._apply_lateral(m.start_heading_rad, self._mean[2:4].copy())
        elif not self.pose_tracking:
            raise ConfigError("the first pose measurement must start pose tracking")
        P = self._cov
        PHt = P @ H_MAP.T
        S = H_MAP @ PHt + m.cov
        K = PHt @ _inv_3x3(S)
        self._mean = self._mean + K @ (m.z - H_MAP @ self._mean)
        cov = P - K @ S @ K.T
        self._cov = 0.5 * (cov + cov.T)

    def _apply_lateral(self, theta0: float, v0: np.ndarray) -> None:
        """The lateral-velocity factor linearized at ``(theta0, v0)`` (nothing when it is off)."""
        sigma = self._pose.lateral_sigma_mps
        if not sigma:
            return
        row, rhs = lateral_row(theta0, v0)
        P = self._cov
        Ph = P @ row
        S = float(row @ Ph) + sigma**2
        K = Ph / S
        self._mean = self._mean + K * (rhs - float(row @ self._mean))
        cov = P - S * np.outer(K, K)
        self._cov = 0.5 * (cov + cov.T)
