"""Gaussian belief over the planar object state ``[px, py, vx, vy]`` (paper Eqs. current/predictive belief).

A ``Belief`` is immutable. It carries the motion prior's ``q_c`` it was estimated under, so that
``predict(t)`` can propagate it in closed form without the smoother. ``heading_rad`` is the nominal
heading (paper Eq. nominal heading): the direction of the mean velocity, or the heading it was given
(the previous nominal heading) when the mean speed is below ``min_speed_mps``.

Once pose measurements arrive (``estimator.pose_model``), the belief also carries the 9-state
``full_mean`` / ``full_cov`` (``[px, py, vx, vy, theta, omega, bx, by, btheta]``; ``mean`` and ``cov``
stay its first 4 entries) and the heading and anchor process noises. The pose accessors
(``object_pose``, ``map_pose``, their covariances, ``sample_map_poses``) work in both cases: with no
pose measurement the yaw is the nominal heading and the map frame is the object frame, exactly as the
4-state planner has always used them. ``to_dict`` / ``from_dict`` carry every field (plain floats).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from estimator.errors import ConfigError, TimeOrderError
from estimator.motion import propagate
from estimator.pose_model import H_MAP, H_OBJECT, N_FULL, THETA, propagate_full, wrap_angle

#: Speed below which the heading of a velocity is considered undefined (m/s).
DEFAULT_MIN_SPEED_MPS = 0.05

#: Variance of an angle uniform on the circle (rad^2): the heading variance when it is undefined.
UNIFORM_ANGLE_VAR = math.pi**2 / 3.0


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
    ``full_mean`` (9,) / ``full_cov`` (9, 9) are None until pose tracking starts; then ``mean`` and
    ``cov`` must equal their leading 4 entries exactly. ``q_yaw`` (rad^2/s^3), ``q_anchor`` (m^2/s) and
    ``q_anchor_yaw`` (rad^2/s) propagate the extra states in ``predict``.
    """

    t: float
    mean: np.ndarray
    cov: np.ndarray
    q_c: float = 0.0
    prev_heading_rad: float = 0.0
    min_speed_mps: float = DEFAULT_MIN_SPEED_MPS
    backend: str = ""
    full_mean: np.ndarray | None = None
    full_cov: np.ndarray | None = None
    q_yaw: float = 0.0
    q_anchor: float = 0.0
    q_anchor_yaw: float = 0.0
    #: The anchor's translation turns with the mean yaw rate over a prediction (``anchor_turns``).
    anchor_turns: bool = False
    #: The estimator's consistency monitor (``estimator.consistency``): "" when off, else its status.
    consistency: str = ""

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
        if (self.full_mean is None) != (self.full_cov is None):
            raise ConfigError("belief needs both full_mean and full_cov, or neither")
        if self.full_mean is not None:
            fm = np.array(self.full_mean, dtype=float).reshape(-1)
            fc = np.array(self.full_cov, dtype=float)
            if fm.shape != (N_FULL,) or fc.shape != (N_FULL, N_FULL):
                raise ConfigError(f"belief: full_mean (9,), full_cov (9, 9) got {fm.shape} {fc.shape}")
            if not (np.all(np.isfinite(fm)) and np.all(np.isfinite(fc))):
                raise ConfigError("belief has a non-finite full_mean or full_cov")
            if not (np.array_equal(fm[:4], mean) and np.array_equal(fc[:4, :4], cov)):
                raise ConfigError("belief mean / cov must equal the leading block of full_mean / full_cov")
            fm.setflags(write=False)
            fc.setflags(write=False)
            object.__setattr__(self, "full_mean", fm)
            object.__setattr__(self, "full_cov", fc)
        for name in ("q_yaw", "q_anchor", "q_anchor_yaw"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"belief {name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        if not isinstance(self.anchor_turns, bool):
            raise ConfigError(f"belief anchor_turns must be true or false, got {self.anchor_turns!r}")
        if self.consistency not in ("", "warming", "consistent", "high", "low"):
            raise ConfigError(f"belief consistency: expected a monitor status, got {self.consistency!r}")

    @property
    def pose_tracking(self) -> bool:
        """True once a pose measurement has augmented the state (``full_mean`` is set)."""
        return self.full_mean is not None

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
        if self.full_mean is None or self.full_cov is None:
            mean, cov = propagate(self.mean, self.cov, t_s - self.t, self.q_c)
            return Belief(
                t=t_s,
                mean=mean,
                cov=cov,
                q_c=self.q_c,
                prev_heading_rad=self.heading_rad,
                min_speed_mps=self.min_speed_mps,
                backend=self.backend,
                consistency=self.consistency,
            )
        # The smoother's own transition: the anchor turns by the mean yaw rate, as between states.
        omega0 = float(self.full_mean[5]) if self.anchor_turns else None
        fm, fc = propagate_full(
            self.full_mean, self.full_cov, t_s - self.t, self.q_c, self.q_yaw, self.q_anchor,
            self.q_anchor_yaw, omega0,
        )
        return replace(
            self, t=t_s, mean=fm[:4], cov=fc[:4, :4], full_mean=fm, full_cov=fc,
            prev_heading_rad=self.heading_rad,
        )

    def with_min_speed(self, min_speed_mps: float | None) -> Belief:
        """The same belief with another low-speed heading threshold (m/s); None keeps this one's."""
        return self if min_speed_mps is None else dataclasses.replace(self, min_speed_mps=min_speed_mps)

    def with_prev_heading(self, prev_heading_rad: float) -> Belief:
        """The same belief with another fallback heading (used to carry heading continuity across steps)."""
        return replace(self, prev_heading_rad=float(prev_heading_rad))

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

    # -- poses (object frame and map frame) ----------------------------------------------------------
    def object_pose(self) -> np.ndarray:
        """``(x, y, yaw)`` (3,) of the object frame; yaw is the tracked heading once pose tracking is on
        (wrapped to [-pi, pi)), else the nominal heading rule."""
        if self.full_mean is None:
            return np.array([self.mean[0], self.mean[1], self.heading_rad])
        return np.array([self.full_mean[0], self.full_mean[1], wrap_angle(float(self.full_mean[THETA]))])

    def map_pose(self) -> np.ndarray:
        """``(x, y, yaw)`` (3,) of the map frame: the object pose plus the anchor estimate (equal to
        ``object_pose()`` before any pose measurement)."""
        if self.full_mean is None:
            return self.object_pose()
        z = H_MAP @ self.full_mean
        return np.array([z[0], z[1], wrap_angle(float(z[2]))])

    def object_pose_cov(self) -> np.ndarray:
        """Covariance (3, 3) of ``object_pose()``. Before pose tracking the yaw part is the first-order
        variance of ``atan2(vy, vx)`` (uniform on the circle below the speed threshold)."""
        if self.full_cov is None:
            out = np.zeros((3, 3))
            out[:2, :2] = self.cov[:2, :2]
            out[2, 2], out[:2, 2] = nominal_heading_variance(self.mean, self.cov, self.min_speed_mps)
            out[2, :2] = out[:2, 2]
            return out
        return H_OBJECT @ self.full_cov @ H_OBJECT.T

    def map_pose_cov(self) -> np.ndarray:
        """Covariance (3, 3) of ``map_pose()`` (``object_pose_cov()`` before any pose measurement)."""
        if self.full_cov is None:
            return self.object_pose_cov()
        return H_MAP @ self.full_cov @ H_MAP.T

    def sample_map_poses(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` samples (n, 3) of the map pose ``(x, y, yaw)``.

        Before pose tracking: exactly the 4-D draws of ``sample(rng, n)`` with each heading from its
        sampled velocity (the paper's Monte Carlo). With pose tracking: draws of the 9-state mapped to
        ``(px + bx, py + by, theta + btheta)``, yaw wrapped to [-pi, pi).
        """
        if self.full_mean is None or self.full_cov is None:
            states = self.sample(rng, n)
            return np.column_stack([states[:, :2], self.sample_headings(states)])
        if n <= 0:
            raise ConfigError(f"number of samples must be positive, got {n}")
        w, v = np.linalg.eigh(self.full_cov)
        root = v * np.sqrt(np.clip(w, 0.0, None))
        x = self.full_mean[None, :] + rng.standard_normal((n, N_FULL)) @ root.T
        poses = x @ H_MAP.T
        poses[:, 2] = wrap_angle(poses[:, 2])
        return poses

    # -- serialisation -------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Every field as plain Python values (floats round-trip exactly through ``repr``/JSON).
        ``full_mean`` / ``full_cov`` and the pose process noises appear only with pose tracking."""
        out: dict[str, Any] = {
            "t": self.t, "mean": self.mean.tolist(), "cov": self.cov.tolist(), "q_c": float(self.q_c),
            "prev_heading_rad": float(self.prev_heading_rad), "min_speed_mps": float(self.min_speed_mps),
            "backend": self.backend,
        }
        if self.full_mean is not None and self.full_cov is not None:
            out.update(
                full_mean=self.full_mean.tolist(), full_cov=self.full_cov.tolist(), q_yaw=self.q_yaw,
                q_anchor=self.q_anchor, q_anchor_yaw=self.q_anchor_yaw, anchor_turns=self.anchor_turns,
            )
        if self.consistency:  # optional: older readers never see it unless the monitor is on
            out["consistency"] = self.consistency
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Belief:
        """Inverse of ``to_dict``; ``ConfigError`` on unknown or missing fields or bad values."""
        required = {"t", "mean", "cov"}
        optional = {
            "q_c", "prev_heading_rad", "min_speed_mps", "backend", "full_mean", "full_cov", "q_yaw",
            "q_anchor", "q_anchor_yaw", "anchor_turns", "consistency",
        }
        unknown = set(data) - required - optional
        if unknown or not required <= set(data):
            missing = sorted(required - set(data))
            raise ConfigError(f"belief dict: unknown {sorted(unknown)} / missing {missing}")
        try:
            return cls(**data)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"belief dict: {exc}") from None


def nominal_heading_variance(
    mean: np.ndarray, cov: np.ndarray, min_speed_mps: float
) -> tuple[float, np.ndarray]:
    """First-order variance of ``atan2(vy, vx)`` and its covariance with the position (2,); below the
    speed threshold (or at zero speed) the heading is undefined: ``UNIFORM_ANGLE_VAR`` and no correlation."""
    vx, vy = float(mean[2]), float(mean[3])
    s2 = vx * vx + vy * vy
    if math.sqrt(s2) < min_speed_mps or s2 == 0.0:
        return UNIFORM_ANGLE_VAR, np.zeros(2)
    J = np.array([-vy, vx]) / s2
    return float(J @ cov[2:, 2:] @ J), cov[:2, 2:] @ J
