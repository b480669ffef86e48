"""Minimum-volume enclosing ellipsoids of voxel clusters (Khachiyan's algorithm, batched over clusters).

An ellipsoid is ``{x : (x - m)^T A (x - m) <= 1}``; we keep both ``shape`` A and its inverse ``dual``
S = A^-1 (the scorer projects S, the raster reference tests A).

* Only convex-hull vertices enter (same MVEE, far fewer points); clusters are padded to one
  (C, P, 4) array so every Khachiyan iteration is two batched matrix products for all clusters at
  once; converged clusters stop moving. Wolfe-Atwood away steps cut the iterations ~4x.
* Stopping rule (Todd & Yildirim): max_i q_i^T X^-1 q_i <= (1 + tol)(d + 1), which bounds the volume
  by (1 + tol)^(d/2) of the optimum. Afterwards the ellipsoid is scaled so it contains every point exactly.
* Flat clusters: 5-15% of frontier clusters lie in one voxel plane (measured), where the MVEE is
  singular. Such clusters are thickened by duplicating their points half a voxel to each side along
  every direction with (almost) no spread; then each semi-axis is floored at half a voxel, so an
  ellipsoid is never thinner than the voxel it stands for.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from planner import kernels

log = logging.getLogger(__name__)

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

    def take(self, index: slice | np.ndarray) -> Ellipsoids:
        """The ellipsoids selected by ``index``."""
        return Ellipsoids(self.centers[index], self.shape[index], self.dual[index])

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
_SYM4 = np.array([[_PAIRS4.index((min(a, b), max(a, b))) for b in range(_D + 1)] for a in range(_D + 1)])
_FLAT4 = np.array([a * (_D + 1) + b for a, b in _PAIRS4])
_TWICE = np.array([1.0 if a == b else 2.0 for a, b in _PAIRS4])
#: Directions whose extreme points start Khachiyan (a Kumar-Yildirim-like core set): fewer iterations
#: than starting from uniform weights over all points.
_CORE_DIRS = np.array(
    [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, 1, -1], [1, -1, 1], [1, -1, -1]], float
)


def _khachiyan(F: np.ndarray, u: np.ndarray, tol: float) -> None:
    """In place: Khachiyan weights u (C, P) of clusters with features F (C, P, 10), all clusters at once
    (the numpy fallback of ``kernels``)."""
    C = F.shape[0]
    # Working copies of the live clusters, compacted only when some converge (not every iteration).
    live, Fl, ul = np.arange(C), F, u.copy()
    rows = np.arange(C)
    for _ in range(_MAX_ITER):
        X = np.matmul(ul[:, None, :], Fl)[:, 0, :][:, _SYM4]
        coef = np.linalg.inv(X).reshape(-1, (_D + 1) ** 2)[:, _FLAT4] * _TWICE
        M = np.matmul(Fl, coef[:, :, None])[:, :, 0]
        j = M.argmax(axis=1)  # padded points have M = 0 < d + 1 <= max over real points
        k = np.where(ul > 0.0, M, np.inf).argmin(axis=1)
        Mj, Mk, uk = M[rows, j], M[rows, k], ul[rows, k]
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
        ul *= (1.0 - grow + shrink)[:, None]
        ul[rows, j] += grow
        ul[rows, k] -= shrink
        np.maximum(ul, 0.0, out=ul)
        if not active.all():
            u[live] = ul
            live, Fl, ul = live[active], Fl[active], ul[active]
            rows = np.arange(live.size)
    u[live] = ul


def mvee_batch(sets: list[np.ndarray], tol: float = 1e-2) -> tuple[np.ndarray, np.ndarray]:
    """Khachiyan MVEE of each point set (n_c, 3) (full-dimensional). Returns centres (C, 3), A (C, 3, 3).

    With lifted points q = [x, 1] and their 10 quadratic features F(q) (products q_a q_b), both the
    moment matrix X = sum_p u_p q_p q_p^T and the distances M_p = q_p^T X^-1 q_p are batched
    matrix-vector products over (C, P, 10); padded points have F = 0 and weight 0. Converged clusters
    leave the batch.
    """
    C = len(sets)
    P = max(s.shape[0] for s in sets)
    F = np.zeros((C, P, len(_PAIRS4)))
    u = np.zeros((C, P))
    for c, s in enumerate(sets):
        local = s - s.mean(axis=0)  # Khachiyan is affine invariant; centring helps the conditioning
        q = np.concatenate([local, np.ones((s.shape[0], 1))], axis=1)
        F[c, : s.shape[0]] = q[:, [a for a, _ in _PAIRS4]] * q[:, [b for _, b in _PAIRS4]]
        proj = local @ _CORE_DIRS.T
        core = np.unique(np.concatenate([proj.argmin(axis=0), proj.argmax(axis=0)]))
        # most weight on the core set, a little spread over all points: the start must be full rank
        # even when the core points are (nearly) coplanar
        u[c, : s.shape[0]] = 0.1 / s.shape[0]
        u[c, core] += 0.9 / core.size
    compiled = kernels.get()
    if compiled is not None:
        n = np.array([s.shape[0] for s in sets], dtype=np.int64)
        compiled["khachiyan"](F, u, n, float(tol), _MAX_ITER, _SYM4, _FLAT4, _TWICE)
    else:
        _khachiyan(F, u, tol)
    moments = np.matmul(u[:, None, :], F)[:, 0, :][:, _SYM4]  # [[E xx^T, E x], [E x^T, 1]] (centred)
    means = np.stack([s.mean(axis=0) for s in sets])
    centers = moments[:, :_D, _D]
    second = moments[:, :_D, :_D] - np.einsum("ci,cj->cij", centers, centers)
    A = np.linalg.inv(second) / _D
    centers = centers + means
    # exact containment: scale A down by the largest Mahalanobis radius over each set's points
    scale = np.ones(C)
    for c, s in enumerate(sets):
        diff = s - centers[c]
        scale[c] = max(1.0, float(np.einsum("pi,ij,pj->p", diff, A[c], diff).max()))
    return centers, A / scale[:, None, None]


def interior_voxels(points: np.ndarray, labels: np.ndarray, voxel_m: float) -> np.ndarray:
    """Mask (n,) of voxel centres that are the midpoint of two other centres of the same cluster
    along x, y or z. Such points lie inside their cluster's convex hull, so dropping them changes no
    enclosing ellipsoid; it halves the points and makes the hulls cheap (pure integer hashing)."""
    rel = (points - points.min(axis=0)) / voxel_m  # grid indices whatever the grid's offset
    ijk = np.round(rel).astype(np.int64) + 1
    on_grid = np.all(np.abs(rel + 1 - ijk) < 1e-6, axis=1)  # off-grid points are never dropped
    dims = ijk.max(axis=0) + 2
    # Fast path: a dense grid of label + 1 per cell (~0.5 MB), exact when no two points share a cell.
    cells = np.zeros(dims, dtype=np.int32)
    cells[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = labels.astype(np.int32) + 1
    if np.count_nonzero(cells) == points.shape[0] and labels.min() >= 0:
        mine = labels.astype(np.int32) + 1
        inner = np.zeros(points.shape[0], dtype=bool)
        for e in np.eye(3, dtype=np.int64):
            lo, hi = ijk - e, ijk + e
            below = cells[lo[:, 0], lo[:, 1], lo[:, 2]] == mine
            inner |= below & (cells[hi[:, 0], hi[:, 1], hi[:, 2]] == mine)
        return inner & on_grid
    key = ((labels.astype(np.int64) * dims[0] + ijk[:, 0]) * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    table = np.sort(key)

    def present(k: np.ndarray) -> np.ndarray:
        i = np.minimum(np.searchsorted(table, k), table.size - 1)
        return table[i] == k

    inner = np.zeros(points.shape[0], dtype=bool)
    for stride in (dims[1] * dims[2], dims[2], 1):
        inner |= present(key - stride) & present(key + stride)
    return inner & on_grid


def _hull_vertices(points: np.ndarray) -> np.ndarray:
    """The convex-hull vertices of points (n, 3): the MVEE depends only on them, and Khachiyan's cost
    grows with the number of points (a cluster of 150 voxels has ~30 hull vertices)."""
    if points.shape[0] <= 96:  # below this qhull costs more than the extra Khachiyan work
        return points
    try:
        return points[ConvexHull(points).vertices]
    except QhullError:
        return points


def covariance_ellipsoids(sets: list[np.ndarray], voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Fallback enclosing ellipsoids: each set's covariance shape (plus the quantization variance) around
    its mean, scaled to contain every point. Larger than the MVEE, never singular."""
    centers = np.stack([s.mean(axis=0) for s in sets])
    A = np.empty((len(sets), 3, 3))
    for c, s in enumerate(sets):
        d = s - centers[c]
        P = np.linalg.inv(d.T @ d / s.shape[0] + voxel_m**2 / 12.0 * np.eye(3))
        A[c] = P / max(float(np.einsum("pi,ij,pj->p", d, P, d).max()), 1e-12)
    return centers, A


def floor_axes(A: np.ndarray, min_semi_axis_m: float) -> np.ndarray:
    """A (E, 3, 3) with every semi-axis length raised to at least ``min_semi_axis_m``."""
    lam, vec = np.linalg.eigh(A)
    lam = np.minimum(lam, 1.0 / min_semi_axis_m**2)
    return np.einsum("eij,ej,ekj->eik", vec, lam, vec)


class EllipsoidCache:
    """The ellipsoids of the last ``cluster_ellipsoids`` call, one per cluster, keyed by the exact bytes
    of the cluster's non-interior points (and the voxel size and tolerance).

    An ellipsoid depends only on its own cluster's points (thickening, hull, Khachiyan and the axis
    floor all run per cluster), so a cluster a map change did not touch gets back the same bits
    without refitting. Only the last call's clusters are kept: memory stays bounded."""

    def __init__(self) -> None:
        self._entries: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(points: np.ndarray, voxel_m: float, tol: float) -> bytes:
        head = np.array([points.shape[0], voxel_m, tol], dtype=float).tobytes()
        return head + np.ascontiguousarray(points, dtype=float).tobytes()


def _groups(points: np.ndarray, labels: np.ndarray, clusters: np.ndarray) -> list[np.ndarray]:
    """``[points[labels == j] for j in clusters]`` (same rows, same order) by one stable sort."""
    order = np.argsort(labels, kind="stable")
    ordered = labels[order]
    lo, hi = np.searchsorted(ordered, clusters, "left"), np.searchsorted(ordered, clusters, "right")
    return [points[order[a:b]] for a, b in zip(lo, hi, strict=True)]


def _fit_sets(sets: list[np.ndarray], voxel_m: float, tol: float) -> tuple[np.ndarray, np.ndarray] | None:
    """MVEE centres (C, 3) and floored A (C, 3, 3) of thickened hull sets, or None when Khachiyan fails."""
    if not sets:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    try:
        centers, A = mvee_batch(sets, tol)
        ok = bool(np.all(np.isfinite(A)) and np.all(np.linalg.eigvalsh(A) > 0))
    except np.linalg.LinAlgError:
        ok = False
    return (centers, floor_axes(A, 0.5 * voxel_m)) if ok else None


def cluster_ellipsoids(
    points: np.ndarray,
    labels: np.ndarray,
    voxel_m: float,
    tol: float = 1e-2,
    cache: EllipsoidCache | None = None,
) -> Ellipsoids:
    """One enclosing ellipsoid per non-empty cluster of points (n, 3) with integer ``labels`` (n,).

    ``cache``: reuse the ellipsoids of clusters whose points are unchanged since its last call (the
    same bits as a refit), and keep this call's for the next."""
    if points.shape[0] == 0:
        return Ellipsoids.empty()
    keep = ~interior_voxels(points, labels, voxel_m)
    groups = _groups(points[keep], labels[keep], np.unique(labels))
    keys = [EllipsoidCache.key(g, voxel_m, tol) for g in groups] if cache is not None else []
    old = cache._entries if cache is not None else {}
    todo = [c for c in range(len(groups)) if not keys or keys[c] not in old]
    fitted = _fit_sets([_hull_vertices(thicken(groups[c], voxel_m)) for c in todo], voxel_m, tol)
    if fitted is None:  # numerically singular iterate (not seen in tests): never fail a plan over it
        if cache is not None:
            cache._entries = {}
        return _covariance_fallback(groups, voxel_m)
    C = len(groups)
    centers, A, dual = np.empty((C, 3)), np.empty((C, 3, 3)), np.empty((C, 3, 3))
    if todo:
        centers[todo], A[todo], dual[todo] = fitted[0], fitted[1], np.linalg.inv(fitted[1])
    done = set(todo)
    for c in range(C):
        if c not in done:
            centers[c], A[c], dual[c] = old[keys[c]]
    if cache is not None:
        cache.hits += C - len(todo)
        cache.misses += len(todo)
        cache._entries = {keys[c]: (centers[c].copy(), A[c].copy(), dual[c].copy()) for c in range(C)}
    return Ellipsoids(centers, A, dual)


def _covariance_fallback(groups: list[np.ndarray], voxel_m: float) -> Ellipsoids:
    sets = [_hull_vertices(thicken(g, voxel_m)) for g in groups]
    log.warning("MVEE failed on %d clusters; using covariance-shaped enclosing ellipsoids", len(sets))
    centers, A = covariance_ellipsoids(sets, voxel_m)
    A = floor_axes(A, 0.5 * voxel_m)
    return Ellipsoids(centers, A, np.linalg.inv(A))
