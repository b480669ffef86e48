"""The registration's configuration, result and refusal reasons (``mapping.registration`` is the
algorithm; everything here is re-exported there)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

import numpy as np

from mapping.errors import InvalidInputError


class Refusal(StrEnum):
    """Why a registration was refused (the frame is then fused at the predicted map pose)."""

    NO_SURFACE = "no_surface"  # the map has (almost) no occupied surface yet
    TOO_FEW_POINTS = "too_few_points"  # the frame has too few returns on the object
    LOW_OVERLAP = "low_overlap"  # too few frame points land near the known surface
    NO_CONVERGENCE = "no_convergence"  # Gauss-Newton did not settle in the finest stage
    POOR_FIT = "poor_fit"  # the inliers' residuals are wider than a correct alignment leaves them
    DEGENERATE = "degenerate"  # a direction is unconstrained (a sphere's yaw, a plane's slide)
    AMBIGUOUS = "ambiguous"  # another minimum explains the frame as well (a slide, a flip)
    JUMP = "jump"  # beyond the predicted 3 sigma (prediction + registration covariance)


class RegistrationMode(StrEnum):
    """Registration before fusion, decided once per run (``RegistrationMode.of``)."""

    OFF = "off"  # frames are fused at the estimated object pose
    ON = "on"  # each frame is registered to the map first (planner.map_frame)

    @classmethod
    def of(cls, registration: RegistrationConfig | None) -> RegistrationMode:
        """The mode of ``registration``; no registration config at all is ``OFF``."""
        return cls.OFF if registration is None else registration.mode


class RegistrationInputError(InvalidInputError):
    """A malformed pose, covariance or point set was given to the registration."""


@dataclass(frozen=True)
class RegistrationConfig:
    """Registration parameters (metres, radians). ``mode`` switches registration before fusion on or
    off (off: frames are fused at the estimated object pose, as without registration). ``gate_sigma``
    is the Mahalanobis bound of the jump gate; ``max_sigma_*`` bound the registration's own standard
    deviations and ``min_conditioning`` the Hessian's (see ``conditioning``): beyond, ``degenerate``."""

    mode: RegistrationMode = RegistrationMode.OFF
    source_voxel_m: float = 0.02
    #: "voxel": each voxel's own point scatter (cheap); "neighbours": PCA over ``normal_radius_m``.
    normals: Literal["voxel", "neighbours"] = "voxel"
    normal_radius_m: float = 0.08
    max_correspondence_m: tuple[float, ...] = (0.15, 0.08, 0.04, 0.02)
    tukey_ratio: float = 0.5
    max_iterations: int = 10
    box_margin_m: float = 0.2
    ground_clearance_m: float = 0.03
    min_source_points: int = 100
    min_target_points: int = 50
    min_fitness: float = 0.3
    cov_inflation: float = 10.0
    residual_sigma_floor_m: float = 0.002
    min_sigma_xy_m: float = 0.001
    min_sigma_yaw_rad: float = math.radians(0.1)
    min_conditioning: float = 0.003
    #: RMSE of the finest stage's inlier residuals above which the fit is a wrong local minimum: a
    #: correct alignment leaves the per-cell sensor noise (1.3-1.9 mm at 2 mm depth noise, 320x240,
    #: 1.7 m), a wrong one residuals spread over the Tukey window (3-5.5 mm). Raise it with the noise.
    max_inlier_rmse_m: float = 0.0025
    #: The sensor's depth noise (1 sigma, m). When set, the ``poor_fit`` bound is derived from it and
    #: the map's voxel size (``mapping.registration_gate``) and ``max_inlier_rmse_m`` is not used.
    depth_sigma_m: float | None = None
    max_sigma_xy_m: float = 0.05
    max_sigma_yaw_rad: float = math.radians(5.0)
    #: 4, not 3: the fit-quality gate (``max_inlier_rmse_m``) already refuses wrong minima, and a 3-DoF
    #: gate at 3 refused ~3 % of correct registrations behind an overconfident yaw-rate prediction.
    gate_sigma: float = 4.0
    #: Added to the predicted covariance while the belief has no pose tracking yet: the map frame sits
    #: where the first, uncertain object pose put it (the estimator's anchor prior, same defaults).
    prior_sigma_xy_m: float = 0.15
    prior_sigma_yaw_rad: float = 0.35
    #: Yaw offsets (deg) from the prediction tried by a coarse fit when within 3 sigma of it; the
    #: ``max_hypotheses`` best by mean Tukey weight are refined in turn and the first that passes the
    #: gate is taken (hypothesize and verify). A tracked, certain yaw leaves only the 0 offset.
    yaw_starts_deg: tuple[float, ...] = (
        0.0,
        30.0,
        -30.0,
        60.0,
        -60.0,
        90.0,
        -90.0,
        120.0,
        -120.0,
        150.0,
        -150.0,
        180.0,
    )
    max_hypotheses: int = 3
    #: A refused frame is fused at the predicted map pose only when that prediction is this certain
    #: (1 sigma); otherwise it is not fused, so a poor prediction cannot smear the map.
    fuse_refused_sigma_xy_m: float = 0.03
    fuse_refused_sigma_yaw_rad: float = math.radians(3.0)
    #: How many refused, unfused frames (low overlap or a fit that did not verify) are kept and
    #: registered again after each accepted registration has grown the map (0: none, as before).
    retry_refused: int = 0
    #: Refuse a fit as ``ambiguous`` when a second minimum explains the frame within the noise: fits
    #: started along the Hessian's weakest direction and from the 180 deg flip about the frame's centre
    #: (``mapping.registration_gate.find_competitor``). Off: the gate as before.
    ambiguity_test: bool = False

    def __post_init__(self) -> None:
        positive = (
            "source_voxel_m",
            "normal_radius_m",
            "tukey_ratio",
            "cov_inflation",
            "residual_sigma_floor_m",
            "min_conditioning",
            "max_inlier_rmse_m",
            "min_sigma_xy_m",
            "min_sigma_yaw_rad",
            "max_sigma_xy_m",
            "max_sigma_yaw_rad",
            "gate_sigma",
            "prior_sigma_xy_m",
            "prior_sigma_yaw_rad",
            "fuse_refused_sigma_xy_m",
            "fuse_refused_sigma_yaw_rad",
        )
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"registration.{name}: expected a finite number > 0, got {v!r}")
        for name in ("box_margin_m", "ground_clearance_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"registration.{name}: expected a finite number >= 0, got {v!r}")
        d = self.depth_sigma_m
        if d is not None and (
            isinstance(d, bool) or not isinstance(d, int | float) or not (math.isfinite(d) and d >= 0)
        ):
            raise InvalidInputError(f"registration.depth_sigma_m: expected a finite number >= 0, got {d!r}")
        try:
            object.__setattr__(self, "mode", RegistrationMode(self.mode))
        except ValueError:
            raise InvalidInputError(f"registration.mode: expected off|on, got {self.mode!r}") from None
        if self.normals not in ("voxel", "neighbours"):
            raise InvalidInputError(f"registration.normals: expected voxel|neighbours, got {self.normals!r}")
        stages = tuple(float(v) for v in self.max_correspondence_m)
        if not stages or not all(math.isfinite(v) and v > 0 for v in stages):
            raise InvalidInputError("registration.max_correspondence_m: expected positive distances")
        object.__setattr__(self, "max_correspondence_m", stages)
        starts = tuple(float(v) for v in self.yaw_starts_deg)
        if not starts or not all(math.isfinite(v) for v in starts):
            raise InvalidInputError("registration.yaw_starts_deg: expected finite degrees")
        object.__setattr__(self, "yaw_starts_deg", starts)
        for name in ("max_iterations", "min_source_points", "min_target_points", "max_hypotheses"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"registration.{name}: expected an integer >= 1, got {v!r}")
        if not isinstance(self.ambiguity_test, bool):
            raise InvalidInputError(
                f"registration.ambiguity_test: expected true|false, got {self.ambiguity_test!r}"
            )
        r = self.retry_refused
        if isinstance(r, bool) or not isinstance(r, int) or r < 0:
            raise InvalidInputError(f"registration.retry_refused: expected an integer >= 0, got {r!r}")
        if not (0.0 <= self.min_fitness <= 1.0):
            raise InvalidInputError(f"registration.min_fitness: expected 0..1, got {self.min_fitness!r}")


@dataclass(frozen=True)
class RegistrationResult:
    """One registration: ``pose`` (3,) = T_world_map (x_m, y_m, yaw_rad), ``cov`` (3, 3) in the same
    order, fitness (inlier fraction of the source), inlier RMSE (m), iterations, time (ms), the number
    of source and target points, and ``reason`` (a ``Refusal`` value) when refused, else "".

    A refused result still carries the pose and covariance when the solver ran (for diagnostics);
    ``accepted`` says whether a caller may use them."""

    pose: np.ndarray
    cov: np.ndarray
    fitness: float
    inlier_rmse_m: float
    iterations: int
    time_ms: float
    n_source: int
    n_target: int
    reason: str = ""
    mahalanobis: float = math.nan
    conditioning: float = math.nan

    @property
    def accepted(self) -> bool:
        return not self.reason

    def to_record(self) -> dict[str, object]:
        """JSON-ready summary (floats, lists)."""
        return {
            "accepted": self.accepted,
            "reason": self.reason or None,
            "pose": [_finite(v) for v in self.pose],
            "sigma": [_finite(math.sqrt(v)) if v >= 0 else None for v in np.diag(self.cov)],
            "fitness": _finite(self.fitness),
            "inlier_rmse_m": _finite(self.inlier_rmse_m),
            "iterations": int(self.iterations),
            "time_ms": _finite(self.time_ms),
            "n_source": int(self.n_source),
            "n_target": int(self.n_target),
            "mahalanobis": _finite(self.mahalanobis),
            "conditioning": _finite(self.conditioning),
        }


def _finite(v: float) -> float | None:
    """``float(v)`` when finite, else None (JSON has no NaN)."""
    f = float(v)
    return f if math.isfinite(f) else None
