"""Gaussian belief over the planar object state ``[px, py, vx, vy]`` (paper Eqs. current/predictive belief).

A ``Belief`` is immutable. It carries the motion prior's ``q_c`` it was estimated under, so that
``predict(t)`` can propagate it in closed form without the smoother. ``heading_rad`` is the nominal
heading (paper Eq. nominal heading): the direction of the mean velocity, or the heading it was given
(the previous nominal heading) when the mean speed is below ``min_speed_mps``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from estimator.errors import ConfigError, TimeOrderError
from estimator.motion import propagate

#: Speed below which the heading of a velocity is considered undefined (m/s).
DEFAULT_MIN_SPEED_MPS = 0.05


def heading_from_velocity(
    vx: np.ndarray | float, vy: np.ndarray | float, fallback_rad: float, min_speed_mps: float
) -> np.ndarray:
    """``atan2(vy, vx)`` elementwise, or ``fallback_rad`` where the speed is below ``min_speed_mps``."""
    vx_a = np.asarray(vx, dtype=float)
    vy_a = np.asarray(vy, dtype=float)
    speed = np.hypot(vx_a, vy_a)
    # speed > 0 too: with min_speed_mps = 0 a zero velocity still has no direction (atan2(0, 0) = 0).
    defined = (speed >= min_speed_mps) & (speed > 0.0)
    return np.where(defined, np.arctan2(vy_a, vx_a), fallback_rad)


@dataclass(frozen=True, eq=False)
class Belief:
    """Gaussian belief at time ``t`` (s): ``mean`` (4,), ``cov`` (4, 4) symmetric PSD.

    ``prev_heading_rad`` is the nominal heading to keep when the mean speed is too low to define one.
    """

    t: float
    mean: np.ndarray
    cov: np.ndarray
    q_c: float = 0.0
    prev_heading_rad: float = 0.0
    min_speed_mps: float = DEFAULT_MIN_SPEED_MPS
    backend: str = ""

    def __post_init__(self) -> None:
        mean = np.array(self.mean, dtype=float).reshape(-1)
        cov = np.array(self.cov, dtype=float)
        if mean.shape != (4,) or cov.shape != (4, 4):
            raise ConfigError(f"belief needs mean (4,) and cov (4, 4), got {mean.shape} and {cov.shape}")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov)) and math.isfinite(self.t)):
            raise ConfigError("belief has a non-finite t, mean or cov")
        mean.setflags(write=False)
        cov.setflags(write=False)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "t", float(self.t))

    @property
    def position(self) -> np.ndarray:
        """Mean planar position (2,)."""
        return self.mean[:2]

    @property
    def velocity(self) -> np.ndarray:
        """Mean planar velocity (2,)."""
        return self.mean[2:]

    @property
    def position_cov(self) -> np.ndarray:
        """Position block of the covariance (2, 2)."""
        return self.cov[:2, :2]

    @property
    def heading_rad(self) -> float:
        """Nominal heading: mean-velocity direction, else ``prev_heading_rad`` (paper Eq. nominal heading)."""
        return float(
            heading_from_velocity(self.mean[2], self.mean[3], self.prev_heading_rad, self.min_speed_mps)
        )

    def predict(self, t_s: float) -> Belief:
        """Closed-form prediction to ``t_s >= t`` under the WNOA prior; keeps the nominal heading."""
        if not math.isfinite(t_s) or t_s < self.t:
            raise TimeOrderError(f"cannot predict backwards: belief at t={self.t!r}, asked for t={t_s!r}")
        mean, cov = propagate(self.mean, self.cov, t_s - self.t, self.q_c)
        return Belief(
            t=t_s,
            mean=mean,
            cov=cov,
            q_c=self.q_c,
            prev_heading_rad=self.heading_rad,
            min_speed_mps=self.min_speed_mps,
            backend=self.backend,
        )

    def with_min_speed(self, min_speed_mps: float | None) -> Belief:
        """The same belief with another low-speed heading threshold (m/s); None keeps this one's."""
        return self if min_speed_mps is None else dataclasses.replace(self, min_speed_mps=min_speed_mps)

    def with_prev_heading(self, prev_heading_rad: float) -> Belief:
        """The same belief with another fallback heading (used to carry heading continuity across steps)."""
        return Belief(
            t=self.t,
            mean=self.mean,
            cov=self.cov,
            q_c=self.q_c,
            prev_heading_rad=float(prev_heading_rad),
            min_speed_mps=self.min_speed_mps,
            backend=self.backend,
        )

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` i.i.d. samples of the state, shape (n, 4). Exact for a singular (e.g. zero) covariance.

        Uses an eigendecomposition so a PSD-but-singular covariance works; a zero covariance returns the
        mean ``n`` times, which makes the Monte Carlo policy reduce exactly to the mean policy.
        """
        if n <= 0:
            raise ConfigError(f"number of samples must be positive, got {n}")
        w, v = np.linalg.eigh(self.cov)
        root = v * np.sqrt(np.clip(w, 0.0, None))
        z = rng.standard_normal((n, 4))
        return self.mean[None, :] + z @ root.T

    def sample_headings(self, samples: np.ndarray) -> np.ndarray:
        """Heading of each sampled state (n,); the nominal heading below the speed threshold."""
        return heading_from_velocity(samples[:, 2], samples[:, 3], self.heading_rad, self.min_speed_mps)
