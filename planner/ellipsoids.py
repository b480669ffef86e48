"""Minimum-volume enclosing ellipsoids of voxel clusters (Khachiyan's algorithm, batched over clusters).

An ellipsoid is ``{x : (x - m)^T A (x - m) <= 1}``; we keep both ``shape`` A and its inverse ``dual``
S = A^-1 (the scorer projects S, the raster reference tests A).

* Only convex-hull vertices enter (same MVEE, far fewer points); clusters are padded to one
  (C, P, 4) array so every Khachiyan iteration is two batched matrix products for all clusters at
  once; converged clusters stop moving. Wolfe-Atwood away steps cut the iterations ~4x.
* Stopping rule (Todd & Yildirim): max_i q_i^T X^-1 q_i <= (1 + tol)(d + 1), which bounds the volume
  by (1 + tol)^(d/2) of the optimum. Afterwards the ellipsoid is scaled so it contains every point exactly.
* Flat clusters: 5-15% of frontier clusters lie in one voxel plane (pitfalls.md), where the MVEE is
  singular. Such clusters are thickened by duplicating their points half a voxel to each side along
  every direction with (almost) no spread; then each semi-axis is floored at half a voxel, so an
  ellipsoid is never thinner than the voxel it stands for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

_D = 3
_MAX_ITER = 5000


@dataclass(frozen=True, eq=False)
class Ellipsoids:
    """``centers`` (E, 3), ``shape`` A (E, 3, 3), ``dual`` S = A^-1 (E, 3, 3), all in one frame."""

    centers: np.ndarray
    shape: np.ndarray
    dual: np.ndarray

    @property
    def count(self) -> int:
        return int(self.centers.shape[0])

    @staticmethod
    def empty() -> Ellipsoids:
        return Ellipsoids(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3, 3)))

    @staticmethod
    def from_dual(centers: np.ndarray, dual: np.ndarray) -> Ellipsoids:
        """From centres (E, 3) and S (E, 3, 3) symmetric positive definite."""
        dual = 0.5 * (dual + np.swapaxes(dual, 1, 2))
        return Ellipsoids(np.asarray(centers, dtype=float), np.linalg.inv(dual), dual)

    def volumes(self) -> np.ndarray:
        """Volumes (E,) in m³: 4/3 pi / sqrt(det A)."""
        return 4.0 / 3.0 * np.pi / np.sqrt(np.linalg.det(self.shape))


def thicken(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Points (n, 3), duplicated +-voxel/2 along every principal direction with spread below voxel/4."""
    centred = points - points.mean(axis=0)
    lam, vec = np.linalg.eigh(centred.T @ centred / max(points.shape[0], 1))
    out = points
    for j in range(_D):
        if np.sqrt(max(lam[j], 0.0)) < 0.25 * voxel_m:
            step = 0.5 * voxel_m * vec[:, j]
            out = np.concatenate([out - step, out + step])
    return out


def mvee_batch(sets: list[np.ndarray], tol: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """Khachiyan MVEE of each point set (n_c, 3) (full-dimensional). Returns centres (C, 3), A (C, 3, 3)."""
    C = len(sets)
    P = max(s.shape[0] for s in sets)
    Q = np.zeros((C, P, _D + 1))
    mask = np.zeros((C, P), dtype=bool)
    for c, s in enumerate(sets):
        Q[c, : s.shape[0], :_D] = s
        Q[c, : s.shape[0], _D] = 1.0
        mask[c, : s.shape[0]] = True
    counts = mask.sum(axis=1)
    u = mask / counts[:, None]
    rows = np.arange(C)
    for _ in range(_MAX_ITER):
        X = np.matmul(np.swapaxes(Q * u[:, :, None], 1, 2), Q)
        M = (np.matmul(Q, np.linalg.inv(X)) * Q).sum(axis=2)
        j = np.where(mask, M, -np.inf).argmax(axis=1)
        k = np.where(u > 0.0, M, np.inf).argmin(axis=1)
        Mj, Mk, uk = M[rows, j], M[rows, k], u[rows, k]
        active = Mj > (1.0 + tol) * (_D + 1)
        if not active.any():
            break
        # Wolfe-Atwood away steps (Todd & Yildirim's WA-TY): shrink the weight of the point that is
        # deepest inside when that gains more than growing the one farthest outside.
        away = active & ((_D + 1) - Mk > Mj - (_D + 1)) & (uk < 1.0)
        grow = np.where(active & ~away, (Mj - _D - 1) / ((_D + 1) * (Mj - 1)), 0.0)
        shrink = np.where(
            away,
            np.minimum(
                ((_D + 1) - Mk) / ((_D + 1) * np.maximum(Mk - 1, 1e-12)), uk / np.maximum(1.0 - uk, 1e-12)
            ),
            0.0,
        )
        u *= (1.0 - grow + shrink)[:, None]
        u[rows, j] += grow
        u[rows, k] -= shrink
        np.maximum(u, 0.0, out=u)
    pts = Q[:, :, :_D]
    centers = np.einsum("cp,cpi->ci", u, pts)
    second = np.einsum("cp,cpi,cpj->cij", u, pts, pts) - np.einsum("ci,cj->cij", centers, centers)
    A = np.linalg.inv(second) / _D
    # exact containment: scale A down by the largest Mahalanobis radius over each set's points
    diff = pts - centers[:, None, :]
    r2 = np.einsum("cpi,cij,cpj->cp", diff, A, diff)
    r2[~mask] = 0.0
    A = A / np.maximum(r2.max(axis=1), 1.0)[:, None, None]
    return centers, A


def _hull_vertices(points: np.ndarray) -> np.ndarray:
    """The convex-hull vertices of points (n, 3): the MVEE depends only on them, and Khachiyan's cost
    grows with the number of points (a cluster of 150 voxels has ~30 hull vertices)."""
    if points.shape[0] <= 16:
        return points
    try:
        return points[ConvexHull(points).vertices]
    except QhullError:
        return points


def floor_axes(A: np.ndarray, min_semi_axis_m: float) -> np.ndarray:
    """A (E, 3, 3) with every semi-axis length raised to at least ``min_semi_axis_m``."""
    lam, vec = np.linalg.eigh(A)
    lam = np.minimum(lam, 1.0 / min_semi_axis_m**2)
    return np.einsum("eij,ej,ekj->eik", vec, lam, vec)


def cluster_ellipsoids(
    points: np.ndarray, labels: np.ndarray, voxel_m: float, tol: float = 1e-2
) -> Ellipsoids:
    """One enclosing ellipsoid per non-empty cluster of points (n, 3) with integer ``labels`` (n,)."""
    if points.shape[0] == 0:
        return Ellipsoids.empty()
    sets = [_hull_vertices(thicken(points[labels == j], voxel_m)) for j in np.unique(labels)]
    centers, A = mvee_batch(sets, tol)
    A = floor_axes(A, 0.5 * voxel_m)
    return Ellipsoids(centers, A, np.linalg.inv(A))
