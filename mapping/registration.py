"""Scan-to-map registration: the world pose of the map frame, measured from one depth frame.

The map is object-centric: its frame was fixed by the pose at which the first frame was fused, and it
moves rigidly with the object. Before a new frame is fused, its points (world frame, from the known
camera pose) are aligned to the map's occupied surface over the planar unknowns (x, y, yaw) of
``T_world_map``, starting from the predicted map pose. Steps (``register``):

1. Source: the frame's returns inside the map box (at the predicted pose, plus a margin) and above the
   ground, down-sampled to one point per ``source_voxel_m`` cell.
2. Target: ``mapping.surface.MapSurface``, one point per occupied voxel (the mean of the points fused
   into it) with the normal of their scatter.
3. ``mapping.planar_icp.align_planar``: point-to-plane Gauss-Newton with a Tukey kernel, coarse to fine.
4. Covariance from the problem's own Hessian: ``cov_inflation * sigma^2 * H^-1`` plus a floor, where
   sigma^2 is the weighted residual variance. Directions the geometry does not constrain get a large
   variance (H is near singular there).
5. The gate: refuse with a reason rather than return a pose that would corrupt the map (see
   ``Refusal``); a fit in a wrong local minimum is told by its residuals (``poor_fit``). With an
   uncertain predicted yaw, the best-ranked of several yaw starts that passes the gate is taken
   (hypothesize and verify). A registration is a measurement for the smoother to weigh, never a pose
   to overwrite.

The configuration, result and refusal types live in ``mapping.registration_types`` (re-exported).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from mapping.errors import InvalidInputError
from mapping.fusion import depth_to_points
from mapping.geometry import wrap_angle
from mapping.planar_icp import PlanarFit, align_planar, estimate_normals
from mapping.registration_gate import derived_max_inlier_rmse_m, find_competitor
from mapping.registration_types import (
    Refusal,
    RegistrationConfig,
    RegistrationInputError,
    RegistrationMode,
    RegistrationResult,
)
from mapping.surface import MapSurface
from mapping.voxel_map import VoxelMap

__all__ = [
    "Refusal",
    "RegistrationConfig",
    "RegistrationInputError",
    "RegistrationMode",
    "RegistrationResult",
    "check_pose_cov",
    "conditioning",
    "register_frame",
    "register_points",
    "source_points",
]


def check_pose_cov(pose: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pose`` as finite float (3,) and ``cov`` as a finite symmetric PSD (3, 3), or raise."""
    p = np.asarray(pose, dtype=float)
    c = np.asarray(cov, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise RegistrationInputError(f"predicted pose must be a finite (3,) array, got shape {p.shape}")
    if c.shape != (3, 3) or not np.all(np.isfinite(c)):
        raise RegistrationInputError(f"predicted covariance must be a finite 3x3, got shape {c.shape}")
    if not np.allclose(c, c.T, atol=1e-9 * max(1.0, float(np.abs(c).max()))):
        raise RegistrationInputError("predicted covariance is not symmetric")
    if float(np.linalg.eigvalsh(c)[0]) < -1e-12:
        raise RegistrationInputError("predicted covariance is not positive semi-definite")
    return p, c


def source_points(
    points_world: np.ndarray, voxel_map: VoxelMap, pose: np.ndarray, cfg: RegistrationConfig
) -> np.ndarray:
    """The frame points (M, 3) used for registration: near the map box at ``pose``, above the ground,
    one point (the mean) per ``cfg.source_voxel_m`` cell."""
    mc = voxel_map.config
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = points_world[:, 0] - pose[0], points_world[:, 1] - pose[1]
    qx, qy = c * dx + s * dy, -s * dx + c * dy
    lim = mc.half_extent_xy + cfg.box_margin_m
    z = points_world[:, 2]
    keep = (np.abs(qx) <= lim) & (np.abs(qy) <= lim) & (z >= mc.z_min + cfg.ground_clearance_m)
    keep &= z <= mc.z_max + cfg.box_margin_m
    pts = points_world[keep]
    if len(pts) == 0:
        return pts.reshape(0, 3)
    keys = np.floor(pts / cfg.source_voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    codes = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inverse, counts = np.unique(codes, return_inverse=True, return_counts=True)
    means = np.column_stack([np.bincount(inverse, weights=pts[:, i]) for i in range(3)])
    return np.asarray(means / counts[:, None])


def _fit_cov(fit: PlanarFit, cfg: RegistrationConfig) -> np.ndarray:
    """``cov_inflation * sigma^2 * H^-1`` + floor; unconstrained directions get huge, finite variance."""
    vals, vecs = np.linalg.eigh(fit.hessian)
    top = float(vals[-1])
    if not (math.isfinite(top) and top > 0.0):  # no correspondences at all: know nothing
        return np.diag([1e6, 1e6, 1e6])
    vals = np.maximum(vals, 1e-12 * top)
    sigma2 = max(fit.sigma2 if math.isfinite(fit.sigma2) else 1.0, cfg.residual_sigma_floor_m**2)
    cov = cfg.cov_inflation * sigma2 * (vecs / vals) @ vecs.T
    floor = np.diag([cfg.min_sigma_xy_m**2, cfg.min_sigma_xy_m**2, cfg.min_sigma_yaw_rad**2])
    cov = 0.5 * (cov + cov.T) + floor
    return np.asarray(cov)


def conditioning(hessian: np.ndarray, source_world: np.ndarray, pose: np.ndarray) -> float:
    """Smallest over largest eigenvalue of the Hessian with yaw expressed as arc length at the source's
    RMS radius about the map origin (so metres and radians compare): near 0 for a sphere's yaw or a
    wall's slide, O(0.1..1) for a shape that pins all three."""
    rho = float(np.sqrt(np.mean(np.sum((source_world[:, :2] - pose[:2]) ** 2, axis=1))))
    S = np.diag([1.0, 1.0, 1.0 / max(rho, 1e-6)])
    ev = np.linalg.eigvalsh(S @ hessian @ S)
    return float(ev[0] / ev[-1]) if ev[-1] > 0 else 0.0


def _starts(
    src: np.ndarray,
    target: np.ndarray,
    normals: np.ndarray,
    pred: np.ndarray,
    pred_cov: np.ndarray,
    cfg: RegistrationConfig,
    tree: cKDTree,
) -> list[np.ndarray]:
    """Start poses for the full fit, best first: the prediction alone, or (when the predicted yaw is
    uncertain) the yaw offsets within 3 sigma of it ranked by the mean Tukey weight of a coarse fit
    from each (ties: nearest offset), at most ``max_hypotheses`` of them."""
    sigma_yaw = math.sqrt(max(float(pred_cov[2, 2]), 0.0))
    offsets = [o for o in cfg.yaw_starts_deg if abs(math.radians(o)) <= 3.0 * sigma_yaw]
    if len(offsets) <= 1:
        return [pred]
    coarse = src[:: max(1, len(src) // 300)]
    stages = cfg.max_correspondence_m[:2]
    ranked: list[tuple[float, float, np.ndarray]] = []
    for o in offsets:
        start = pred + np.array([0.0, 0.0, math.radians(o)])
        fit = align_planar(
            coarse,
            target,
            normals,
            start,
            max_correspondence_m=stages,
            tukey_ratio=cfg.tukey_ratio,
            max_iterations=4,
            tree=tree,
        )
        ranked.append((fit.score, -abs(o), start))
    ranked.sort(key=lambda r: (r[0], r[1]), reverse=True)
    return [r[2] for r in ranked[: cfg.max_hypotheses]]


def _refused(reason: Refusal, t0: float, n_src: int, n_tgt: int, pose: np.ndarray) -> RegistrationResult:
    return RegistrationResult(
        pose=pose.copy(),
        cov=np.full((3, 3), np.nan),
        fitness=0.0,
        inlier_rmse_m=math.nan,
        iterations=0,
        time_ms=1e3 * (time.perf_counter() - t0),
        n_source=n_src,
        n_target=n_tgt,
        reason=reason.value,
    )


def register_points(
    points_world: np.ndarray,
    surface: MapSurface,
    predicted_pose: np.ndarray,
    predicted_cov: np.ndarray,
    config: RegistrationConfig | None = None,
    *,
    anchor_prior: bool = False,
) -> RegistrationResult:
    """Register world points (N, 3) of one frame to the map's occupied ``surface``, starting from the
    predicted map pose (3,) with covariance (3, 3); see the module docstring. Bad input raises
    ``RegistrationInputError``; a refusal is a result with ``reason`` set. ``anchor_prior`` adds the
    map anchor's prior (``prior_sigma_*``) to the predicted covariance (before any pose tracking)."""
    t0 = time.perf_counter()
    cfg = config or RegistrationConfig()
    pred, pred_cov = check_pose_cov(predicted_pose, predicted_cov)
    if anchor_prior:  # no registration fused yet: the map's offset from the object is still unknown
        pred_cov = pred_cov + np.diag(
            [cfg.prior_sigma_xy_m**2, cfg.prior_sigma_xy_m**2, cfg.prior_sigma_yaw_rad**2]
        )
    pts = np.asarray(points_world, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise RegistrationInputError(f"points_world must be (N, 3), got shape {pts.shape}")
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    voxel_map = surface.voxel_map
    target, normals = surface.points_and_normals()
    if len(target) < cfg.min_target_points:
        return _refused(Refusal.NO_SURFACE, t0, 0, len(target), pred)
    src = source_points(pts, voxel_map, pred, cfg)
    if len(src) < cfg.min_source_points:
        return _refused(Refusal.TOO_FEW_POINTS, t0, len(src), len(target), pred)
    if cfg.normals == "neighbours":
        normals = estimate_normals(target, cfg.normal_radius_m)
    max_rmse = cfg.max_inlier_rmse_m
    if cfg.depth_sigma_m is not None:
        stage_m = cfg.max_correspondence_m[-1]
        res_m = voxel_map.config.resolution
        max_rmse = derived_max_inlier_rmse_m(float(cfg.depth_sigma_m), res_m, stage_m, cfg.tukey_ratio)
    tree = cKDTree(target)  # one tree for every start's fit
    first: RegistrationResult | None = None
    for start in _starts(src, target, normals, pred, pred_cov, cfg, tree):
        res = _fit_and_gate(
            src, target, normals, start, pred, pred_cov, cfg, t0, max_rmse, tree, voxel_map.config.resolution
        )
        if res.accepted:  # hypothesize and verify: the best-ranked start that passes every gate
            return res
        first = first or res
    assert first is not None
    return replace(first, time_ms=1e3 * (time.perf_counter() - t0))


def _fit_and_gate(
    src: np.ndarray,
    target: np.ndarray,
    normals: np.ndarray,
    start: np.ndarray,
    pred: np.ndarray,
    pred_cov: np.ndarray,
    cfg: RegistrationConfig,
    t0: float,
    max_rmse_m: float,
    tree: cKDTree,
    voxel_m: float,
) -> RegistrationResult:
    """The full coarse-to-fine fit from ``start`` and the gate (``poor_fit`` above ``max_rmse_m``,
    ``ambiguous`` last: its probes cost several fits)."""
    fit = align_planar(
        src,
        target,
        normals,
        start,
        max_correspondence_m=cfg.max_correspondence_m,
        tukey_ratio=cfg.tukey_ratio,
        max_iterations=cfg.max_iterations,
        tree=tree,
    )
    cov = _fit_cov(fit, cfg)
    d2 = _mahalanobis2(fit.pose, pred, pred_cov + cov)
    sig, cond = np.sqrt(np.diag(cov)), conditioning(fit.hessian, src, fit.pose)
    if fit.fitness < cfg.min_fitness or fit.n_inliers < cfg.min_source_points // 2:
        reason = Refusal.LOW_OVERLAP.value
    elif not fit.converged:
        reason = Refusal.NO_CONVERGENCE.value
    elif not fit.inlier_rmse_m <= max_rmse_m:
        reason = Refusal.POOR_FIT.value
    elif (
        max(sig[0], sig[1]) > cfg.max_sigma_xy_m
        or sig[2] > cfg.max_sigma_yaw_rad
        or not cond >= cfg.min_conditioning
    ):
        reason = Refusal.DEGENERATE.value
    elif not d2 <= cfg.gate_sigma**2:
        reason = Refusal.JUMP.value
    else:
        reason = _ambiguity(src, target, normals, fit, cfg, tree, voxel_m)
    return RegistrationResult(
        pose=fit.pose,
        cov=cov,
        fitness=fit.fitness,
        inlier_rmse_m=fit.inlier_rmse_m,
        iterations=fit.iterations,
        time_ms=1e3 * (time.perf_counter() - t0),
        n_source=len(src),
        n_target=len(target),
        reason=reason,
        mahalanobis=math.sqrt(d2) if math.isfinite(d2) else math.inf,
        conditioning=cond,
    )


def _mahalanobis2(pose: np.ndarray, pred: np.ndarray, cov: np.ndarray) -> float:
    """Squared Mahalanobis distance of ``pose`` (3,) from ``pred`` (3,) under ``cov`` (3, 3), yaw wrapped."""
    delta = pose - pred
    delta[2] = float(wrap_angle(float(delta[2])))
    try:
        return float(delta @ np.linalg.solve(cov, delta))
    except np.linalg.LinAlgError:
        return math.inf


def _ambiguity(
    src: np.ndarray,
    target: np.ndarray,
    normals: np.ndarray,
    fit: PlanarFit,
    cfg: RegistrationConfig,
    tree: cKDTree,
    voxel_m: float,
) -> str:
    """``ambiguous`` when ``cfg.ambiguity_test`` is on and a second minimum explains the frame as well."""
    if not cfg.ambiguity_test:
        return ""
    rival = find_competitor(
        src,
        target,
        normals,
        fit,
        stages_m=cfg.max_correspondence_m,
        tukey_ratio=cfg.tukey_ratio,
        max_iterations=cfg.max_iterations,
        voxel_m=voxel_m,
        source_voxel_m=cfg.source_voxel_m,
        sigma_floor_m=cfg.residual_sigma_floor_m,
        tree=tree,
    )
    return "" if rival is None else Refusal.AMBIGUOUS.value


def register_frame(
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    surface: MapSurface,
    predicted_pose: np.ndarray,
    predicted_cov: np.ndarray,
    config: RegistrationConfig | None = None,
) -> RegistrationResult:
    """``register_points`` of a depth frame (H, W) with intrinsics K (3, 3) taken from ``T_world_cam``."""
    try:
        pts = depth_to_points(depth, K, T_world_cam, surface.voxel_map.config.max_range_m)
    except InvalidInputError as exc:
        raise RegistrationInputError(str(exc)) from None
    return register_points(pts, surface, predicted_pose, predicted_cov, config)
