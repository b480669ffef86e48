"""Does the motion model still explain the data? Normalized innovation squared over a window.

Each measurement is compared with the belief PREDICTED to its time, before it is applied: a position
fix ``z`` (2,) with covariance ``R`` gives ``NIS = (z - p)^T (P + R)^-1 (z - p)`` with ``p``, ``P`` the
predicted position and its covariance; a map-pose measurement (3,) the same against ``map_pose()`` /
``map_pose_cov()`` (yaw wrapped). When the model is right, NIS is chi-square with the measurement's
dimension and successive values are independent (the innovations of a Kalman filter are white; every
backend's latest belief is that filter's), so the sum over the last ``window`` values is chi-square
with the summed dimensions. ``ConsistencyMonitor`` compares that sum with its two-sided ``alpha`` band:
``high`` (the data move more than the model allows: an object crabbing sideways, a turn the motion
prior does not expect) or ``low`` (the model is too cautious), else ``consistent``; ``warming`` until
the window is full. The false-alarm rate of ``high`` is ``alpha / 2`` per check.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import chi2

from estimator.belief import Belief
from estimator.errors import ConfigError, InvalidMeasurementError
from estimator.pose_model import wrap_angle

STATUSES = ("warming", "consistent", "high", "low")


def fix_nis(predicted: Belief, xy: np.ndarray, cov: np.ndarray) -> float:
    """NIS of a position fix ``xy`` (2,) with covariance ``cov`` (2, 2) against ``predicted``."""
    z, R = np.asarray(xy, dtype=float), np.asarray(cov, dtype=float)
    if z.shape != (2,) or R.shape != (2, 2) or not (np.all(np.isfinite(z)) and np.all(np.isfinite(R))):
        raise InvalidMeasurementError(
            f"fix_nis: expected finite xy (2,) and cov (2, 2), got {z.shape}, {R.shape}"
        )
    nu = z - predicted.position
    return _quadratic(nu, predicted.position_cov + R)


def pose_nis(predicted: Belief, pose: np.ndarray, cov: np.ndarray) -> float:
    """NIS of a map-pose measurement ``pose`` (3,) = (x, y, yaw) with covariance ``cov`` (3, 3)."""
    z, R = np.asarray(pose, dtype=float), np.asarray(cov, dtype=float)
    if z.shape != (3,) or R.shape != (3, 3) or not (np.all(np.isfinite(z)) and np.all(np.isfinite(R))):
        raise InvalidMeasurementError(
            f"pose_nis: expected finite pose (3,) and cov (3, 3), got {z.shape}, {R.shape}"
        )
    nu = z - predicted.map_pose()
    nu[2] = float(wrap_angle(float(nu[2])))
    return _quadratic(nu, predicted.map_pose_cov() + R)


def _quadratic(nu: np.ndarray, S: np.ndarray) -> float:
    try:
        return float(nu @ np.linalg.solve(0.5 * (S + S.T), nu))
    except np.linalg.LinAlgError:
        raise InvalidMeasurementError("innovation covariance is singular") from None


@dataclass(frozen=True)
class ConsistencyConfig:
    """``window``: how many NIS values are summed; ``alpha``: two-sided level of the chi-square band."""

    window: int = 10
    alpha: float = 0.01

    def __post_init__(self) -> None:
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise ConfigError(f"consistency.window: expected an integer >= 1, got {self.window!r}")
        a = self.alpha
        if isinstance(a, bool) or not isinstance(a, int | float) or not (0.0 < a < 1.0):
            raise ConfigError(f"consistency.alpha: expected a number in (0, 1), got {a!r}")


class ConsistencyMonitor:
    """The windowed NIS test of the module docstring; ``add`` one value per measurement."""

    def __init__(self, config: ConsistencyConfig | None = None) -> None:
        self.config = config or ConsistencyConfig()
        self._values: deque[tuple[float, int]] = deque(maxlen=self.config.window)
        self.refused = 0  # bad values given to ``add`` (counted, nothing changed)

    def add(self, nis: float, dof: int) -> str:
        """Add one NIS value of a ``dof``-dimensional measurement; return the new status. A bad value
        (negative, non-finite, dof not 1..3) raises ``InvalidMeasurementError`` and changes nothing."""
        ok_dof = not isinstance(dof, bool) and isinstance(dof, int) and 1 <= dof <= 3
        if (
            not ok_dof
            or isinstance(nis, bool)
            or not isinstance(nis, int | float)
            or not (math.isfinite(nis) and nis >= 0)
        ):
            self.refused += 1
            raise InvalidMeasurementError(
                f"consistency: expected NIS >= 0 and dof 1..3, got {nis!r}, {dof!r}"
            )
        self._values.append((float(nis), dof))
        return self.status

    @property
    def status(self) -> str:
        """One of ``STATUSES``."""
        if len(self._values) < self.config.window:
            return "warming"
        total, lo, hi = self.band()
        return "high" if total > hi else "low" if total < lo else "consistent"

    def band(self) -> tuple[float, float, float]:
        """(windowed NIS sum, lower, upper bound of its band)."""
        total = sum(v for v, _ in self._values)
        dof = sum(d for _, d in self._values)
        if dof == 0:
            return 0.0, 0.0, math.inf
        a = self.config.alpha
        return total, float(chi2.ppf(a / 2.0, dof)), float(chi2.ppf(1.0 - a / 2.0, dof))

    def reset(self) -> None:
        self._values.clear()

    def to_record(self) -> dict[str, Any]:
        """JSON-ready: status, the windowed sum, its band and the number of values."""
        total, lo, hi = self.band()
        return {"status": self.status, "nis_sum": total, "band": [lo, hi], "n": len(self._values)}
