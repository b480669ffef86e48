"""The fit-quality threshold of the registration gate, derived from the sensor and the map.

A correct alignment leaves, per source point, the residual of a surface sample against the map's
voxel-mean plane: the depth noise of the sample (at most ``sigma_d``: a source cell is the mean of at
least one return) and the error of the plane model of a curved surface inside one voxel. For a patch of
curvature ``1/R`` the plane through the voxel mean misses a point at tangential distance ``t`` by about
``t^2 / (2R)``; with ``t`` uniform over a disc of radius ``v/2`` its RMS is ``v^2 / (8 sqrt(3) R)``. The
tightest curvature a voxel surface represents is ``R = v``, so the model error is at most
``v / (8 sqrt(3))`` (2.2 mm at 3 cm voxels). The bound on a correct fit's inlier RMSE is then
``sqrt(sigma_d^2 + (v / (8 sqrt(3)))^2)``. A fit in a wrong minimum leaves residuals spread over the
finest stage's Tukey window ``[-k, k]``: RMSE about ``k / sqrt(3)`` (5.8 mm at k = 1 cm). A bound at or
above that level cannot tell the two apart, which ``derived_max_inlier_rmse_m`` reports.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

from mapping.errors import InvalidInputError
from mapping.planar_icp import PlanarFit, align_planar, robust_cost

log = logging.getLogger(__name__)


def voxel_model_rmse_m(voxel_m: float) -> float:
    """RMS error (m) of the voxel-mean plane model of a surface curved at radius ``voxel_m``."""
    return voxel_m / (8.0 * math.sqrt(3.0))


def wrong_fit_rmse_m(finest_distance_m: float, tukey_ratio: float) -> float:
    """Inlier RMSE (m) of residuals spread evenly over the finest stage's Tukey window."""
    return tukey_ratio * finest_distance_m / math.sqrt(3.0)


@lru_cache(maxsize=32)  # one warning per configuration, not one per frame
def derived_max_inlier_rmse_m(
    depth_sigma_m: float, voxel_m: float, finest_distance_m: float, tukey_ratio: float
) -> float:
    """Inlier-RMSE bound (m) of a correct fit: ``sqrt(depth_sigma_m^2 + voxel_model_rmse_m(voxel_m)^2)``.

    Logs a warning when it reaches the wrong-fit level (the finest stage is then too narrow for the
    sensor's noise and ``poor_fit`` stops separating wrong minima)."""
    for name, v in (("depth_sigma_m", depth_sigma_m), ("voxel_m", voxel_m)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v >= 0):
            raise InvalidInputError(f"{name}: expected a finite number >= 0, got {v!r}")
    bound = math.hypot(float(depth_sigma_m), voxel_model_rmse_m(float(voxel_m)))
    wrong = wrong_fit_rmse_m(finest_distance_m, tukey_ratio)
    if bound >= wrong:
        log.warning(
            "registration: derived RMSE bound %.1f mm reaches the wrong-fit level %.1f mm; "
            "poor_fit cannot separate wrong minima at this depth noise",
            1e3 * bound,
            1e3 * wrong,
        )
    return bound


#: Level of the likelihood-ratio test that tells a competitor from the best fit: the jump gate's 0.999.
AMBIGUITY_P = 0.999
#: chi^2 quantile of one degree of freedom (a competitor is one more hypothesis) at ``AMBIGUITY_P``.
AMBIGUITY_CHI2 = 10.827566170662733


@dataclass(frozen=True)
class Competitor:
    """A second minimum: its pose (3,), its separation from the best fit (m, yaw as arc length at the
    frame's RMS radius) and its cost minus the best fit's (m^2, ``robust_cost``)."""

    pose: np.ndarray
    separation_m: float
    cost_gap_m2: float


def ambiguity_margin_m2(sigma2_m2: float, voxel_m: float, source_voxel_m: float) -> float:
    """Cost difference (m^2) below which two fits explain a frame equally well: ``AMBIGUITY_CHI2``
    times the residual variance, inflated by the source points per map voxel face ``(v / s)^2`` (they
    share that voxel's plane-model error, so they are not independent samples)."""
    share = max(1.0, (voxel_m / source_voxel_m) ** 2)
    return AMBIGUITY_CHI2 * sigma2_m2 * share


def probe_starts(
    pose: np.ndarray, hessian: np.ndarray, rho_m: float, centre_xy: np.ndarray, distances_m: tuple[float, ...]
) -> list[np.ndarray]:
    """Start poses (3,) for the second-minimum search: ``pose`` moved by +-d (m, yaw as arc length at
    ``rho_m``) along the weakest eigen-direction of ``hessian`` (3, 3) for each d, then the 180 deg
    flip of the map about the frame's centre ``centre_xy`` (2,) (the view stays where it is)."""
    h = np.asarray(hessian, dtype=float)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)):
        raise InvalidInputError(f"hessian: expected a finite (3, 3) array, got shape {h.shape}")
    if not (math.isfinite(rho_m) and rho_m > 0) or not all(math.isfinite(d) and d > 0 for d in distances_m):
        raise InvalidInputError(
            f"probe distances and radius must be finite and > 0, got {distances_m}, {rho_m}"
        )
    S = np.diag([1.0, 1.0, 1.0 / rho_m])
    _, vecs = np.linalg.eigh(S @ h @ S)
    step = S @ vecs[:, 0]  # unit length in the scaled metric
    starts = [pose + sign * d * step for d in distances_m for sign in (1.0, -1.0)]
    flip = np.array([2.0 * centre_xy[0] - pose[0], 2.0 * centre_xy[1] - pose[1], pose[2] + math.pi])
    return [*starts, flip]


def separation_m(a: np.ndarray, b: np.ndarray, rho_m: float) -> float:
    """Distance (m) between planar poses a, b (3,), yaw as arc length at ``rho_m``."""
    dyaw = math.remainder(float(a[2] - b[2]), 2.0 * math.pi)
    return math.sqrt(float(a[0] - b[0]) ** 2 + float(a[1] - b[1]) ** 2 + (rho_m * dyaw) ** 2)


def find_competitor(
    src: np.ndarray,
    target: np.ndarray,
    normals: np.ndarray,
    fit: PlanarFit,
    *,
    stages_m: tuple[float, ...],
    tukey_ratio: float,
    max_iterations: int,
    voxel_m: float,
    source_voxel_m: float,
    sigma_floor_m: float,
    tree: cKDTree,
) -> Competitor | None:
    """The first second minimum of the fit of ``src`` (N, 3) to the map (``target``, ``normals`` (M, 3))
    that lies more than half a voxel from ``fit.pose`` with a cost within ``ambiguity_margin_m2``
    of it, or None (the fit is unambiguous). Probes (``probe_starts``) at every coarser stage's
    distance, each refined from that stage down; the flip over every stage."""
    src = np.asarray(src, dtype=float)
    if src.ndim != 2 or src.shape[1] != 3 or len(src) == 0 or not np.all(np.isfinite(src)):
        raise InvalidInputError(f"src: expected finite (N, 3) points with N >= 1, got shape {src.shape}")
    if not stages_m or not all(math.isfinite(d) and d > 0 for d in stages_m):
        raise InvalidInputError(f"stages_m: expected positive distances, got {stages_m!r}")
    finest = stages_m[-1]
    k = tukey_ratio * finest
    pose = np.asarray(fit.pose, dtype=float)
    best = robust_cost(src, target, normals, pose, tree, finest, k)
    rho = max(float(np.sqrt(np.mean(np.sum((src[:, :2] - pose[:2]) ** 2, axis=1)))), 1e-6)
    sigma2 = max(fit.sigma2 if math.isfinite(fit.sigma2) else 0.0, sigma_floor_m**2)
    margin = ambiguity_margin_m2(sigma2, voxel_m, source_voxel_m)
    coarse = stages_m[:-1]
    starts = probe_starts(pose, fit.hessian, rho, src[:, :2].mean(axis=0), coarse)
    for i, start in enumerate(starts):
        stages = stages_m if i == len(starts) - 1 else stages_m[i // 2 :]
        probe = align_planar(
            src,
            target,
            normals,
            start,
            max_correspondence_m=stages,
            tukey_ratio=tukey_ratio,
            max_iterations=max_iterations,
            tree=tree,
        )
        sep = separation_m(probe.pose, pose, rho)
        if sep <= 0.5 * voxel_m:
            continue  # back in the best fit's basin
        gap = robust_cost(src, target, normals, probe.pose, tree, finest, k) - best
        if gap <= margin:
            return Competitor(pose=probe.pose, separation_m=sep, cost_gap_m2=gap)
    return None
