"""Noisy planar position measurements of the object: true position + N(0, sigma^2 I), seeded.

Options model an imperfect external tracker: each measurement is dropped with probability
``dropout_prob`` (the estimator then predicts through the gap), and a delay ``delay_s`` makes the
measurement available at planning time t describe the object at ``t - delay_s`` (it is stamped with that
source time, design.md §3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.errors import SimConfigError
from sim.trajectories import Trajectory


@dataclass(frozen=True)
class MeasurementConfig:
    """Measurement noise sigma (m), dropout probability, delay (s)."""

    sigma_m: float = 0.10
    dropout_prob: float = 0.0
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_m) and self.sigma_m >= 0.0):
            raise SimConfigError(f"measurement.sigma_m: must be >= 0, got {self.sigma_m!r}")
        if not 0.0 <= self.dropout_prob < 1.0:
            raise SimConfigError(f"measurement.dropout_prob: must be in [0, 1), got {self.dropout_prob!r}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise SimConfigError(f"measurement.delay_s: must be >= 0, got {self.delay_s!r}")


@dataclass(frozen=True)
class Measurement:
    """One position fix: source time ``t_s``, ``xy`` (2,), the noise ``sigma_m`` it was drawn with."""

    t_s: float
    xy: np.ndarray
    sigma_m: float


class MeasurementSource:
    """Draws measurements of ``trajectory`` with its own generator (one draw pattern per call, so that
    dropouts never shift the noise of later measurements)."""

    def __init__(self, trajectory: Trajectory, cfg: MeasurementConfig, rng: np.random.Generator) -> None:
        self.trajectory = trajectory
        self.cfg = cfg
        self._rng = rng

    def measure(self, t_s: float) -> Measurement | None:
        """The measurement available at time ``t_s``, or None when it is dropped."""
        noise = self._rng.standard_normal(2) * self.cfg.sigma_m
        keep = self._rng.random() >= self.cfg.dropout_prob
        if not keep:
            return None
        t_src = float(t_s) - self.cfg.delay_s
        xy = self.trajectory.state(t_src)[:2] + noise
        return Measurement(t_s=t_src, xy=xy, sigma_m=self.cfg.sigma_m)
