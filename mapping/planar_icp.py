"""Planar (x, y, yaw) point-to-plane ICP: a small Gauss-Newton solver with a Tukey kernel.

The unknown is the planar pose ``T_world_map`` = (x_m, y_m, yaw_rad) that carries a target surface
(points with normals, given in the map frame) onto source points given in the world frame. A source
point p maps into the map frame as q = R(-yaw) (p - c) with c = (x, y, 0); its residual is the
point-to-plane distance r = n . (q - m) to its nearest target point m with normal n. The Jacobian of
q_xy is closed form: dq_xy/dc = -R(-yaw), dq_xy/dyaw = (q_y, -q_x), so one iteration is one KD-tree
query plus a 3x3 solve. Only the three planar unknowns are estimated (the object moves on the
ground): a full 6-DoF ICP projected to the plane afterwards lets roll/pitch absorb part of the error.

Directions the geometry does not constrain (a sphere's or a vertical cylinder's yaw, a wall's slide)
have (near) zero information: a step is taken only in the eigen-directions of the Hessian whose
eigenvalue exceeds ``rel_eig_floor`` times the largest, so those directions keep the start value
instead of drifting on noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from mapping.geometry import wrap_angle

#: Nearest neighbours used to fit a normal to each target point.
NORMAL_NEIGHBOURS = 12


@dataclass(frozen=True)
class PlanarFit:
    """Outcome of ``align_planar``: pose, Hessian H = sum w J^T J (3, 3), weighted residual variance,
    inlier count and RMSE (m), fitness = the fraction of source points with a target point within
    ``overlap_m`` at the final pose (the overlap), iterations and whether it converged."""

    pose: np.ndarray
    hessian: np.ndarray
    sigma2: float
    n_inliers: int
    inlier_rmse_m: float
    fitness: float
    iterations: int
    converged: bool
    #: Mean Tukey weight over the source points at the final pose (1 = every point on the surface).
    score: float = 0.0


def estimate_normals(points: np.ndarray, radius_m: float) -> np.ndarray:
    """Unit normals (M, 3) of points (M, 3) by PCA over neighbours within ``radius_m`` (vectorized).

    A point with fewer than three neighbours gets the zero normal (it contributes nothing)."""
    m = len(points)
    if m == 0:
        return np.zeros((0, 3))
    k = min(NORMAL_NEIGHBOURS, m)
    dist, idx = cKDTree(points).query(points, k=k, distance_upper_bound=radius_m)
    dist, idx = np.asarray(dist).reshape(m, k), np.asarray(idx).reshape(m, k)
    valid = np.isfinite(dist)
    safe = np.where(valid, idx, 0)
    nb = points[safe]  # (M, k, 3)
    w = valid[..., None].astype(float)
    cnt = valid.sum(axis=1)
    mean = (nb * w).sum(axis=1) / np.maximum(cnt, 1)[:, None]
    d = (nb - mean[:, None, :]) * w
    cov = np.einsum("mki,mkj->mij", d, d)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    normals[cnt < 3] = 0.0
    return normals


def _tukey_weights(r: np.ndarray, k: float) -> np.ndarray:
    u = np.clip(1.0 - (r / k) ** 2, 0.0, None)
    return u * u


def _to_map(points_world: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = points_world[:, 0] - pose[0], points_world[:, 1] - pose[1]
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, points_world[:, 2]))


def align_planar(
    source_world: np.ndarray,
    target_map: np.ndarray,
    target_normals: np.ndarray,
    start_pose: np.ndarray,
    *,
    max_correspondence_m: tuple[float, ...] = (0.15, 0.08, 0.04),
    tukey_ratio: float = 0.5,
    max_iterations: int = 10,
    tol_m: float = 2e-4,
    tol_rad: float = 2e-4,
    rel_eig_floor: float = 1e-6,
    tree: cKDTree | None = None,
    overlap_m: float = 0.05,
) -> PlanarFit:
    """Align ``source_world`` (N, 3) to the surface ``target_map`` (M, 3) with ``target_normals`` (M, 3)
    from ``start_pose`` (3,) = T_world_map (x, y, yaw); coarse to fine over ``max_correspondence_m``,
    at most ``max_iterations`` Gauss-Newton steps per stage, Tukey's k = ``tukey_ratio`` x the stage's
    distance (a fixed small k would ignore every residual of a start a few centimetres off).
    ``tree`` reuses a KD-tree of the target."""
    tree = cKDTree(target_map) if tree is None else tree
    pose = np.asarray(start_pose, dtype=float).copy()
    iterations, converged = 0, False
    H = np.zeros((3, 3))
    last = len(max_correspondence_m) - 1
    for stage, max_d in enumerate(max_correspondence_m):
        k = tukey_ratio * max_d
        # Coarse stages only bring the pose into the basin of the fine ones: a quarter of the points
        # and a few steps are enough there.
        src = source_world if stage >= last - 1 else source_world[::4]
        cap = max_iterations if stage >= last - 1 else min(max_iterations, 4)
        for _ in range(cap):
            iterations += 1
            H, g, _, _ = _normal_equations(src, target_map, target_normals, pose, tree, max_d, k)
            step = _constrained_step(H, g, rel_eig_floor)
            pose = pose + step
            if abs(step[0]) < tol_m and abs(step[1]) < tol_m and abs(step[2]) < tol_rad:
                converged = stage == last
                break
            # Tukey reweighting and changing correspondences can leave a sub-millimetre limit cycle:
            # a last step within 5x the tolerance still counts as settled.
            converged = stage == last and bool(
                abs(step[0]) < 5 * tol_m and abs(step[1]) < 5 * tol_m and abs(step[2]) < 5 * tol_rad
            )
    # Final statistics at the final pose and the finest correspondence distance.
    max_d = max_correspondence_m[-1]
    fit = _fit_at(source_world, target_map, target_normals, pose, tree, max_d, tukey_ratio * max_d, overlap_m)
    return replace(fit, iterations=iterations, converged=converged)


def _fit_at(
    source_world: np.ndarray,
    target_map: np.ndarray,
    target_normals: np.ndarray,
    pose: np.ndarray,
    tree: cKDTree,
    max_d: float,
    k: float,
    overlap_m: float,
) -> PlanarFit:
    """The fit's statistics at ``pose`` (3,) (its yaw wrapped in place) for correspondences within
    ``max_d`` and Tukey's ``k``; no iterations, not converged (the caller's loop says)."""
    H, _, r, w = _normal_equations(source_world, target_map, target_normals, pose, tree, max_d, k)
    inl = w > 0.0
    n_in = int(np.count_nonzero(inl))
    wsum = float(w.sum())
    sigma2 = float((w * r * r).sum() / max(wsum, 1e-12)) if n_in else math.inf
    rmse = float(np.sqrt(np.mean(r[inl] ** 2))) if n_in else math.inf
    pose[2] = wrap_angle(pose[2])
    return PlanarFit(
        pose=pose,
        hessian=H,
        sigma2=sigma2,
        n_inliers=n_in,
        inlier_rmse_m=rmse,
        fitness=_overlap(source_world, pose, tree, overlap_m),
        iterations=0,
        converged=False,
        score=wsum / len(source_world) if len(source_world) else 0.0,
    )


def robust_cost(
    source_world: np.ndarray,
    target_map: np.ndarray,
    target_normals: np.ndarray,
    pose: np.ndarray,
    tree: cKDTree,
    max_d: float,
    k: float,
) -> float:
    """Twice the Tukey loss summed over every source point (N, 3) at ``pose`` (3,), in m^2.

    Near a residual of 0 a point costs r^2 (so a cost difference over sigma^2 is a likelihood-ratio
    statistic); a point without a correspondence within ``max_d`` or beyond ``k`` costs the cap k^2/3,
    so two poses are compared over the same points whatever their overlap."""
    _, _, _, w = _normal_equations(source_world, target_map, target_normals, pose, tree, max_d, k)
    # 2 rho(r) = k^2/3 (1 - (1 - (r/k)^2)^3) and the Tukey weight is (1 - (r/k)^2)^2.
    return float(k * k / 3.0 * np.sum(1.0 - w**1.5))


def _overlap(src: np.ndarray, pose: np.ndarray, tree: cKDTree, radius_m: float) -> float:
    if len(src) == 0:
        return 0.0
    dist, _ = tree.query(_to_map(src, pose), k=1, distance_upper_bound=radius_m)
    return float(np.count_nonzero(np.isfinite(dist))) / len(src)


def _normal_equations(
    src: np.ndarray,
    tgt: np.ndarray,
    normals: np.ndarray,
    pose: np.ndarray,
    tree: cKDTree,
    max_d: float,
    tukey_k: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """H (3, 3), gradient g (3,), residuals (N,) and weights (N,) at ``pose``."""
    q = _to_map(src, pose)
    dist, idx = tree.query(q, k=1, distance_upper_bound=max_d)
    found = np.isfinite(dist)
    r = np.zeros(len(src))
    w = np.zeros(len(src))
    if not np.any(found):
        return np.zeros((3, 3)), np.zeros(3), r, w
    qf, nf = q[found], normals[idx[found]]
    rf = np.einsum("ij,ij->i", nf, qf - tgt[idx[found]])
    wf = _tukey_weights(rf, tukey_k) * (np.abs(nf).sum(axis=1) > 0)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    # d q_xy / d (x, y) = -R(-yaw) = -[[c, s], [-s, c]]; d q_xy / d yaw = (q_y, -q_x).
    J = np.column_stack(
        (
            -(nf[:, 0] * c - nf[:, 1] * s),
            -(nf[:, 0] * s + nf[:, 1] * c),
            nf[:, 0] * qf[:, 1] - nf[:, 1] * qf[:, 0],
        )
    )
    Jw = J * wf[:, None]
    r[found], w[found] = rf, wf
    return Jw.T @ J, Jw.T @ rf, r, w


def _constrained_step(H: np.ndarray, g: np.ndarray, rel_eig_floor: float) -> np.ndarray:
    """Gauss-Newton step -H^-1 g restricted to the eigen-directions the data constrain."""
    vals, vecs = np.linalg.eigh(H)
    top = float(vals[-1]) if len(vals) else 0.0
    if not (top > 0.0 and math.isfinite(top)):
        return np.zeros(3)
    keep = vals > rel_eig_floor * top
    proj = vecs[:, keep].T @ g
    return np.asarray(-(vecs[:, keep] @ (proj / vals[keep])))
