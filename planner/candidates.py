"""Candidate viewpoints around the predicted object (paper Sec. "Prediction-Conditioned Candidate
Viewpoint Generation").

Ellipse: the predicted position covariance is rotated into the heading frame of the predicted object,
its diagonal gives sigma_par / sigma_perp, semi-axes a = r_off + kappa*sigma_par, b = r_off +
kappa*sigma_perp, azimuths phi_i = 2*pi*(i-1)/I. Ring: radius r_off + kappa*sqrt(lambda_max) of the
position covariance. Every candidate yaw points at the predicted centre. Under isotropic noise the two
coincide exactly (``docs/ring-vs-ellipse.md``).

``max_radius_m`` keeps the candidates within the depth camera's usable stand-off
(``planner.sensor_range``): ``limit="cap"`` caps the semi-axes (the radius), ``limit="clip"`` shortens
each offset; the yaw still points at the centre.
"""

from __future__ import annotations

import numpy as np

from mapping.geometry import planar_T_batch
from planner.errors import InvalidInputError
from planner.sensor_range import clip_offsets


def _check(center_xy: np.ndarray, position_cov: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(center_xy, dtype=float).reshape(-1)
    S = np.asarray(position_cov, dtype=float)
    if c.shape != (2,) or S.shape != (2, 2) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(S))):
        raise InvalidInputError(
            f"candidates need a finite centre (2,) and covariance (2, 2), got {c.shape}, {S.shape}"
        )
    if n < 1:
        raise InvalidInputError(f"number of candidates must be >= 1, got {n}")
    return c, 0.5 * (S + S.T)


def ellipse_axes(
    position_cov: np.ndarray, heading_rad: float, r_off_m: float, kappa: float
) -> tuple[float, float]:
    """Semi-axes (a along the heading, b across it) of the uncertainty-adaptive ellipse (m)."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    R = np.array([[c, -s], [s, c]])
    S_heading = R.T @ position_cov @ R
    sigma_par = float(np.sqrt(max(S_heading[0, 0], 0.0)))
    sigma_perp = float(np.sqrt(max(S_heading[1, 1], 0.0)))
    return r_off_m + kappa * sigma_par, r_off_m + kappa * sigma_perp


def ring_radius(position_cov: np.ndarray, r_off_m: float, kappa: float) -> float:
    """Radius of the isotropic ring: r_off + kappa * sqrt(largest eigenvalue) (m)."""
    lam_max = float(np.linalg.eigvalsh(0.5 * (position_cov + position_cov.T))[-1])
    return r_off_m + kappa * float(np.sqrt(max(lam_max, 0.0)))


def candidate_poses(
    center_xy: np.ndarray,
    heading_rad: float,
    position_cov: np.ndarray,
    n: int,
    r_off_m: float,
    kappa: float,
    shape: str = "ellipse",
    *,
    max_radius_m: float = np.inf,
    limit: str = "cap",
) -> tuple[np.ndarray, np.ndarray]:
    """Planar base poses on the ellipse (or ring): positions (n, 2) and inward yaws (n,) in the world,
    none farther than ``max_radius_m`` from the centre (``limit``: "cap" the axes or "clip" offsets)."""
    c, S = _check(center_xy, position_cov, n)
    if limit not in ("cap", "clip"):
        raise InvalidInputError(f"unknown range limit {limit!r} (known: cap, clip)")
    cap = max_radius_m if limit == "cap" else np.inf
    phi = 2.0 * np.pi * np.arange(n) / n
    if shape == "ellipse":
        a, b = ellipse_axes(S, heading_rad, r_off_m, kappa)
        a, b = min(a, cap), min(b, cap)
        q = np.stack([a * np.cos(phi), b * np.sin(phi)], axis=1)
        ch, sh = np.cos(heading_rad), np.sin(heading_rad)
        offsets = q @ np.array([[ch, -sh], [sh, ch]]).T
    elif shape == "ring":
        r = min(ring_radius(S, r_off_m, kappa), cap)
        # the ring carries no orientation of its own; azimuths start at the heading like the ellipse
        offsets = r * np.stack([np.cos(phi + heading_rad), np.sin(phi + heading_rad)], axis=1)
    else:
        raise InvalidInputError(f"unknown candidate shape {shape!r} (known: ellipse, ring)")
    if limit == "clip" and np.isfinite(max_radius_m):
        offsets = clip_offsets(offsets, max_radius_m)
    xy = c[None, :] + offsets
    yaw = np.arctan2(-offsets[:, 1], -offsets[:, 0])
    return xy, yaw


def camera_poses(xy: np.ndarray, yaw_rad: np.ndarray, T_base_cam: np.ndarray) -> np.ndarray:
    """Candidate camera poses ``T_world_cam`` (n, 4, 4) = base pose (zero roll/pitch) @ extrinsics."""
    return planar_T_batch(np.asarray(xy, dtype=float), np.asarray(yaw_rad, dtype=float)) @ T_base_cam
