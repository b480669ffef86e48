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


_PAIRS4 = [(a, b) for a in range(_D + 1) for b in range(a, _D + 1)]  # the 10 entries of a sym. 4x4


def _sym4(flat: np.ndarray) -> np.ndarray:
    """Symmetric (C, 4, 4) from the 10 upper-triangle entries (C, 10) in ``_PAIRS4`` order."""
    out = np.empty((flat.shape[0], _D + 1, _D + 1))
    for col, (a, b) in enumerate(_PAIRS4):
        out[:, a, b] = out[:, b, a] = flat[:, col]
    return out


def mvee_batch(sets: list[np.ndarray], tol: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """Khachiyan MVEE of each point set (n_c, 3) (full-dimensional). Returns centres (C, 3), A (C, 3, 3).

    With lifted points q = [x, 1] and their 10 quadratic features F(q) (products q_a q_b), both the
    moment matrix X = sum_p u_p q_p q_p^T and the distances M_p = q_p^T X^-1 q_p are batched
    matrix-vector products over (C, P, 10); padded points have F = 0 and weight 0.
    """
    C = len(sets)
    P = max(s.shape[0] for s in sets)
    F = np.zeros((C, P, len(_PAIRS4)))
    counts = np.array([s.shape[0] for s in sets])
    for c, s in enumerate(sets):
        q = np.concatenate([s, np.ones((s.shape[0], 1))], axis=1)
        for col, (a, b) in enumerate(_PAIRS4):
            F[c, : s.shape[0], col] = q[:, a] * q[:, b]
    twice = np.array([1.0 if a == b else 2.0 for a, b in _PAIRS4])
    u = np.zeros((C, P))
    for c, n in enumerate(counts):
        u[c, :n] = 1.0 / n
    rows = np.arange(C)
    for _ in range(_MAX_ITER):
        X = _sym4(np.matmul(u[:, None, :], F)[:, 0, :])
        Xinv = np.linalg.inv(X)
        coef = np.stack([Xinv[:, a, b] for a, b in _PAIRS4], axis=1) * twice
        M = np.matmul(F, coef[:, :, None])[:, :, 0]
        j = M.argmax(axis=1)  # padded points have M = 0 < d + 1 <= max over real points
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
    moments = _sym4(np.matmul(u[:, None, :], F)[:, 0, :])  # [[E xx^T, E x], [E x^T, 1]]
    centers = moments[:, :_D, _D]
    second = moments[:, :_D, :_D] - np.einsum("ci,cj->cij", centers, centers)
    A = np.linalg.inv(second) / _D
    # exact containment: scale A down by the largest Mahalanobis radius over each set's points
    scale = np.ones(C)
    for c, s in enumerate(sets):
        diff = s - centers[c]
        scale[c] = max(1.0, float(np.einsum("pi,ij,pj->p", diff, A[c], diff).max()))
    return centers, A / scale[:, None, None]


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
