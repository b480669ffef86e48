"""``kalman`` backend: a numpy Kalman filter over ALL measurements — the exact reference.

Choice: a fixed-lag smoother marginalizes dropped states
into a prior, so its latest-state marginal equals the Kalman filter over the full history (~1e-14),
not a filter re-run on the last ``window`` measurements alone (which differs by ~3e-3). This backend
is therefore the full-history filter; ``window`` is accepted for a uniform interface and unused.
Robust losses are not supported here (the config rejects them).
"""

from __future__ import annotations

import numpy as np

from estimator.errors import ConfigError
from estimator.motion import propagate


class KalmanCore:
    """Full-history Kalman filter with the WNOA motion prior and position-only measurements."""

    def __init__(
        self, *, q_c: float, window: int, init_pos_var: float, init_vel_var: float,
        robust: str | None = None, robust_k: float = 1.345,
    ) -> None:
        del window, robust_k  # the filter keeps no window; robust is rejected by SmootherConfig
        if robust is not None:
            raise ConfigError("smoother.robust: the kalman backend has no robust loss; use isam2 or batch")
        self._q_c = q_c
        self._init_cov = np.diag([init_pos_var, init_pos_var, init_vel_var, init_vel_var])
        self._t = 0.0
        self._mean = np.zeros(4)
        self._cov = np.eye(4)

    def initialize(
        self, t_s: float, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Prior ``N([xy, 0, 0], diag(init vars))``, then ``xy`` applied as a measurement."""
        self._t = t_s
        self._mean = np.array([xy[0], xy[1], 0.0, 0.0])
        self._cov = self._init_cov.copy()
        return self.add_measurement(xy, sigma_m, cov)

    def add_state(
        self, t_s: float, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predict over ``t_s - t`` with Phi/Q, then apply ``xy``."""
        self._mean, self._cov = propagate(self._mean, self._cov, t_s - self._t, self._q_c)
        self._t = t_s
        return self.add_measurement(xy, sigma_m, cov)

    def add_measurement(
        self, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Measurement update with ``H = [I 0]``, ``R = cov`` or ``sigma^2 I`` (Joseph-free form, then
        symmetrized)."""
        P = self._cov
        R = sigma_m**2 * np.eye(2) if cov is None else cov
        S = P[:2, :2] + R
        # 2x2 inverse in closed form: LAPACK's threaded solve stalls for ms when the cores are busy
        S_inv = np.array([[S[1, 1], -S[0, 1]], [-S[1, 0], S[0, 0]]]) / (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0])
        K = P[:, :2] @ S_inv  # (4, 2) = P H^T S^-1
        self._mean = self._mean + K @ (xy - self._mean[:2])
        cov = P - K @ S @ K.T
        self._cov = 0.5 * (cov + cov.T)
        return self._mean.copy(), self._cov.copy()
