"""Noisy planar position measurements of the object: true position + N(0, R), seeded.

R = sigma^2 I + sigma_along^2 h h^T, h the unit true heading at the measurement time: a fix whose
timestamp jitters by sigma_t has an extra along-track error of speed * sigma_t (``sigma_along_m``; 0 by
default, which keeps R isotropic and the random draws exactly those of the isotropic model).
Options model an imperfect external tracker: each measurement is dropped with probability
``dropout_prob`` (the estimator then predicts through the gap), and a delay ``delay_s`` makes the
measurement available at planning time t describe the object at ``t - delay_s`` (it is stamped with that
source time, ``docs/frames.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.errors import SimConfigError
from sim.trajectories import Trajectory


@dataclass(frozen=True)
class MeasurementConfig:
    """Measurement noise sigma (m), extra along-track std (m), dropout probability, delay (s), and
    ``fixes_per_step``: fixes per planning step (1: one at each step, as in the paper; n: also n - 1
    evenly spaced in the step before it, a faster position source)."""

    sigma_m: float = 0.10
    dropout_prob: float = 0.0
    delay_s: float = 0.0
    sigma_along_m: float = 0.0
    fixes_per_step: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_m) and self.sigma_m >= 0.0):
            raise SimConfigError(f"measurement.sigma_m: must be >= 0, got {self.sigma_m!r}")
        if not (math.isfinite(self.sigma_along_m) and self.sigma_along_m >= 0.0):
            raise SimConfigError(f"measurement.sigma_along_m: must be >= 0, got {self.sigma_along_m!r}")
        if self.sigma_along_m > 0.0 and self.sigma_m == 0.0:
            # R = s^2 h h^T alone is singular: no estimator can weigh such a fix
            raise SimConfigError("measurement.sigma_along_m: needs sigma_m > 0 (R would be singular)")
        if not 0.0 <= self.dropout_prob < 1.0:
            raise SimConfigError(f"measurement.dropout_prob: must be in [0, 1), got {self.dropout_prob!r}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise SimConfigError(f"measurement.delay_s: must be >= 0, got {self.delay_s!r}")
        n = self.fixes_per_step
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100:
            raise SimConfigError(f"measurement.fixes_per_step: must be an integer in 1..100, got {n!r}")


@dataclass(frozen=True)
class Measurement:
    """One position fix: source time ``t_s``, ``xy`` (2,), the noise ``sigma_m`` and full covariance
    ``cov`` (2, 2) (m^2, = sigma^2 I + sigma_along^2 h h^T) it was drawn with."""

    t_s: float
    xy: np.ndarray
    sigma_m: float
    cov: np.ndarray


class MeasurementSource:
    """Draws measurements of ``trajectory`` with its own generator (one draw pattern per call, so that
    dropouts never shift the noise of later measurements)."""

    def __init__(self, trajectory: Trajectory, cfg: MeasurementConfig, rng: np.random.Generator) -> None:
        self.trajectory = trajectory
        self.cfg = cfg
        self._rng = rng

    def measure(self, t_s: float) -> Measurement | None:
        """The measurement available at time ``t_s``, or None when it is dropped."""
        cfg = self.cfg
        noise = self._rng.standard_normal(2) * cfg.sigma_m
        # The along-track draw exists only when used, so the isotropic default draws what it always did.
        along = float(self._rng.standard_normal()) * cfg.sigma_along_m if cfg.sigma_along_m > 0 else 0.0
        keep = self._rng.random() >= cfg.dropout_prob
        if not keep:
            return None
        t_src = float(t_s) - cfg.delay_s
        state = self.trajectory.state(t_src)
        h = np.array([math.cos(state[4]), math.sin(state[4])])
        xy = state[:2] + noise + along * h if cfg.sigma_along_m > 0 else state[:2] + noise
        cov = cfg.sigma_m**2 * np.eye(2) + cfg.sigma_along_m**2 * np.outer(h, h)
        return Measurement(t_s=t_src, xy=xy, sigma_m=cfg.sigma_m, cov=0.5 * (cov + cov.T))
