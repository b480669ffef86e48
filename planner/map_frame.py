"""Where a depth frame is fused: the estimated map pose, refined by scan-to-map registration.

The map is object-centric; its frame sits at ``T_world_map`` (the object pose composed with the anchor
fixed by the first fused frame). With registration off a frame is fused at the belief's object pose,
exactly as before. With registration on (``MapFrameTracker``), the frame is first registered against
the map's occupied surface from the belief's predicted map pose and its covariance; an accepted
registration is the pose the frame is fused at (and a pose measurement for the estimator), a refused
one leaves the frame at the predicted map pose.

With ``retry_refused`` > 0 a refused frame that was not fused (low overlap, or a fit that did not
verify) is kept, at most that many, the oldest dropped first; after each accepted registration has
grown the map, the kept frames are registered again, from their own prediction moved by the correction
the accepted registration just measured (early on the prediction's error is mostly the anchor's, shared
by neighbouring frames). An accepted retry is fused then and returned in ``FusionOutcome.late`` with
its own time, for the estimator to insert in its window.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from mapping.fusion import depth_to_points
from mapping.geometry import invert_T, planar_T, transform_points, yaw_of
from mapping.registration import RegistrationConfig, RegistrationResult, register_points
from mapping.surface import MapSurface
from mapping.voxel_map import IntegrateStats, VoxelMap


@dataclass(frozen=True)
class LateRegistration:
    """A kept frame registered after the map grew: its time (s), the registration and its fusion."""

    t_s: float
    registration: RegistrationResult
    stats: IntegrateStats

    def to_record(self) -> dict[str, Any]:
        return {"t_s": float(self.t_s), "registration": self.registration.to_record()}


@dataclass(frozen=True)
class _Kept:
    t_s: float
    depth: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    points_world: np.ndarray
    pose: np.ndarray
    cov: np.ndarray


#: Refusals worth a second try once the map has more surface.
_RETRIED = ("low_overlap", "poor_fit", "no_convergence", "jump", "ambiguous")


@dataclass(frozen=True)
class FusionOutcome:
    """One fused frame: the map's ``IntegrateStats``, the pose ``T_world_map`` (4, 4) it was fused at,
    and the registration (None when registration is off)."""

    stats: IntegrateStats | None
    T_world_map: np.ndarray
    registration: RegistrationResult | None = None
    late: tuple[LateRegistration, ...] = ()

    @property
    def fused(self) -> bool:
        """False when a refused frame was not fused (its predicted pose was too uncertain)."""
        return self.stats is not None

    @property
    def pose_measurement(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(pose (3,), cov (3, 3)) for the estimator when the registration was accepted, else None."""
        reg = self.registration
        return (reg.pose.copy(), reg.cov.copy()) if reg is not None and reg.accepted else None

    def to_record(self) -> dict[str, Any]:
        """JSON-ready summary of the fusion pose and the registration."""
        T = self.T_world_map
        return {
            "fused": self.fused,
            "fused_map_pose": [float(T[0, 3]), float(T[1, 3]), yaw_of(T)],
            "registration": None if self.registration is None else self.registration.to_record(),
            **({"late_registrations": [r.to_record() for r in self.late]} if self.late else {}),
        }


class MapFrameTracker:
    """Registration before fusion: keeps the map's sub-voxel surface (``mapping.MapSurface``)."""

    def __init__(self, voxel_map: VoxelMap, config: RegistrationConfig) -> None:
        self.config = config
        self.surface = MapSurface(voxel_map)
        self.counts: dict[str, int] = {"accepted": 0}
        self._kept: deque[_Kept] = deque()

    def reset(self) -> None:
        self.surface.reset()
        self.counts = {"accepted": 0}
        self._kept.clear()

    @property
    def kept(self) -> int:
        """How many refused frames wait for a retry."""
        return len(self._kept)

    def fuse(
        self,
        depth: np.ndarray,
        K: np.ndarray,
        T_world_cam: np.ndarray,
        predicted_pose: np.ndarray,
        predicted_cov: np.ndarray,
        *,
        anchor_prior: bool = False,
        t_s: float | None = None,
    ) -> FusionOutcome:
        """Register the frame (H, W) from the predicted map pose (3,) / covariance (3, 3), fuse it at the
        registered pose when accepted (else at the prediction) and add its points to the surface.
        ``anchor_prior``: the estimator does not track the map anchor yet (no pose fused so far).
        ``t_s`` (the frame's time) lets a refused frame be kept for a retry (``retry_refused``)."""
        vmap = self.surface.voxel_map
        points_world = depth_to_points(depth, K, T_world_cam, vmap.config.max_range_m)
        reg = register_points(
            points_world, self.surface, predicted_pose, predicted_cov, self.config, anchor_prior=anchor_prior
        )
        key = "accepted" if reg.accepted else reg.reason
        self.counts[key] = self.counts.get(key, 0) + 1
        pose = reg.pose if reg.accepted else np.asarray(predicted_pose, dtype=float)
        T_world_map = planar_T(float(pose[0]), float(pose[1]), float(pose[2]))
        if (
            not reg.accepted
            and reg.reason != "no_surface"
            and not self._confident(predicted_cov, anchor_prior)
        ):
            self.counts["not_fused"] = self.counts.get("not_fused", 0) + 1
            if t_s is not None and self.config.retry_refused > 0 and reg.reason in _RETRIED:
                self._keep(
                    _Kept(float(t_s), depth, K, T_world_cam, points_world, predicted_pose, predicted_cov)
                )
            return FusionOutcome(stats=None, T_world_map=T_world_map, registration=reg)
        stats = self._integrate(depth, K, T_world_cam, points_world, T_world_map)
        late: tuple[LateRegistration, ...] = ()
        if reg.accepted and self._kept:
            late = self._retry(T_world_map @ invert_T(_planar(predicted_pose)))
        return FusionOutcome(stats=stats, T_world_map=T_world_map, registration=reg, late=late)

    def _integrate(
        self,
        depth: np.ndarray,
        K: np.ndarray,
        T_world_cam: np.ndarray,
        points_world: np.ndarray,
        T_world_map: np.ndarray,
    ) -> IntegrateStats:
        T_map_world = invert_T(T_world_map)
        stats = self.surface.voxel_map.integrate(depth, K, T_map_world @ T_world_cam)
        self.surface.add(transform_points(T_map_world, points_world))
        return stats

    def _keep(self, frame: _Kept) -> None:
        if len(self._kept) >= self.config.retry_refused:
            self._kept.popleft()
            self.counts["retry_dropped"] = self.counts.get("retry_dropped", 0) + 1
        self._kept.append(frame)
        self.counts["kept"] = self.counts.get("kept", 0) + 1

    def _retry(self, T_correction: np.ndarray) -> tuple[LateRegistration, ...]:
        """Register the kept frames again (oldest first) from their predictions moved by
        ``T_correction`` (4, 4, world frame); fuse and return those accepted now."""
        out: list[LateRegistration] = []
        for kept in list(self._kept):
            T_pred = T_correction @ _planar(kept.pose)
            pred = np.array([T_pred[0, 3], T_pred[1, 3], yaw_of(T_pred)])
            reg = register_points(kept.points_world, self.surface, pred, kept.cov, self.config)
            if not reg.accepted:
                self.counts["retry_refused"] = self.counts.get("retry_refused", 0) + 1
                continue
            self._kept.remove(kept)
            self.counts["retry_accepted"] = self.counts.get("retry_accepted", 0) + 1
            T_world_map = _planar(reg.pose)
            stats = self._integrate(kept.depth, kept.K, kept.T_world_cam, kept.points_world, T_world_map)
            out.append(LateRegistration(kept.t_s, reg, stats))
        return tuple(out)

    def _confident(self, predicted_cov: np.ndarray, anchor_prior: bool) -> bool:
        c = np.asarray(predicted_cov, dtype=float)
        sxy = math.sqrt(max(float(c[0, 0]), float(c[1, 1]), 0.0))
        syaw = math.sqrt(max(float(c[2, 2]), 0.0))
        cfg = self.config
        return (
            not anchor_prior and sxy <= cfg.fuse_refused_sigma_xy_m and syaw <= cfg.fuse_refused_sigma_yaw_rad
        )


def _planar(pose: np.ndarray) -> np.ndarray:
    p = np.asarray(pose, dtype=float)
    return planar_T(float(p[0]), float(p[1]), float(p[2]))
