"""The ellipsoid proxy of the voxel map (paper Sec. "Efficient voxel map proxy"): frontier and occupied
voxel centres are clustered separately with BIC-selected Gaussian mixtures, and each cluster becomes
one minimum-volume enclosing ellipsoid.

``EllipsoidProxy`` keeps the previous mixtures as warm starts (the map changes little between planning
steps); ``reset()`` forgets them. Given the same sequence of maps it returns the same ellipsoids.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from planner.clustering import Mixture, assign, select_gmm
from planner.ellipsoids import EllipsoidCache, Ellipsoids, cluster_ellipsoids
from planner.errors import InvalidInputError

if TYPE_CHECKING:
    from planner.config import PlannerConfig


class MapView(Protocol):
    """What the planner reads of a voxel map (``mapping.VoxelMap`` is one): voxel size (m), the frontier
    voxel centres (M_F, 3) and the centres of the voxels with a label (M, 3), all in the object frame."""

    @property
    def resolution(self) -> float: ...

    def frontier(self) -> np.ndarray: ...

    def centers(self, label: Any) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class VoxelSets:
    """Voxel centres in the object frame: ``frontier`` (M_F, 3), ``occupied`` (M_O, 3); voxel size (m)."""

    frontier: np.ndarray
    occupied: np.ndarray
    resolution_m: float

    def __post_init__(self) -> None:
        for name in ("frontier", "occupied"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.size == 0:
                arr = np.zeros((0, 3))
            if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
                raise InvalidInputError(
                    f"{name} voxel centres must be a finite (M, 3) array, got shape {arr.shape}"
                )
            object.__setattr__(self, name, arr)
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise InvalidInputError(f"voxel resolution must be > 0, got {self.resolution_m!r}")

    @staticmethod
    def from_map(voxel_map: MapView) -> VoxelSets:
        """Frontier and occupied centres of a ``mapping.VoxelMap`` (any ``MapView``)."""
        from mapping import Label  # the map type lives in mapping; imported here so planner stays light

        try:
            frontier, occupied = voxel_map.frontier(), voxel_map.centers(Label.OCCUPIED)
            resolution = float(voxel_map.resolution)
        except AttributeError:
            raise InvalidInputError(
                "expected a mapping.VoxelMap (frontier(), centers(label), resolution),"
                f" got {type(voxel_map).__name__}"
            ) from None
        return VoxelSets(np.asarray(frontier, dtype=float), np.asarray(occupied, dtype=float), resolution)


@dataclass(frozen=True, eq=False)
class ProxyResult:
    """Ellipsoids of both sets, the mixtures (None for an empty set; fitted to a sub-sample above
    ``max_cluster_points``), the cluster label of every voxel (None for an empty set) and the stage
    timings (ms)."""

    frontier: Ellipsoids
    occupied: Ellipsoids
    mixture_frontier: Mixture | None
    mixture_occupied: Mixture | None
    labels_frontier: np.ndarray | None
    labels_occupied: np.ndarray | None
    clustering_ms: float
    ellipsoids_ms: float

    @property
    def k_frontier(self) -> int:
        return self.mixture_frontier.k if self.mixture_frontier is not None else 0

    @property
    def k_occupied(self) -> int:
        return self.mixture_occupied.k if self.mixture_occupied is not None else 0


class EllipsoidProxy:
    """Clusters the two voxel sets and fits one MVEE per cluster, warm-started from the last call.

    A call on the SAME voxel sets as the previous call returns the previous result: re-planning on an
    unchanged map (a retried query, a second policy on the same step) then gives the same ellipsoids
    instead of a fit warm-started from itself, so a plan depends only on the sequence of maps.
    """

    def __init__(
        self,
        *,
        k_frontier: tuple[int, int],
        k_occupied: tuple[int, int],
        reg_covar_m2: float | None,
        seed: int,
        warm_start: bool,
        bic_tie_tol: float,
        em_max_iter: int,
        em_tol: float,
        mvee_tol: float,
        max_cluster_points: int,
    ) -> None:
        """GMM k within ``k_frontier`` / ``k_occupied`` (min, max) by BIC (differences below
        ``bic_tie_tol`` go to the smaller k), EM regularization ``reg_covar_m2`` (None: voxel^2/12),
        ``em_max_iter`` / ``em_tol``; sets above ``max_cluster_points`` sub-sampled with ``seed``;
        MVEE tolerance ``mvee_tol``. Build one from a ``PlannerConfig`` with ``from_config``."""
        self.k_frontier = k_frontier
        self.k_occupied = k_occupied
        self.reg_covar_m2 = reg_covar_m2
        self.seed = seed
        self.warm_start = warm_start
        self.bic_tie_tol = bic_tie_tol
        self.em_max_iter = em_max_iter
        self.em_tol = em_tol
        self.mvee_tol = mvee_tol
        self.max_cluster_points = max_cluster_points
        self._warm: dict[str, Mixture | None] = {"frontier": None, "occupied": None}
        self._last: tuple[VoxelSets, ProxyResult] | None = None
        # clusters a map change did not touch keep their ellipsoids (bit-identical to a refit)
        self._ellipsoid_cache = EllipsoidCache()

    @classmethod
    def from_config(cls, config: PlannerConfig) -> EllipsoidProxy:
        """The proxy a ``PlannerConfig`` describes."""
        return cls(
            k_frontier=(config.k_min_frontier, config.k_max_frontier),
            k_occupied=(config.k_min_occupied, config.k_max_occupied),
            reg_covar_m2=config.reg_covar_m2,
            seed=config.seed,
            warm_start=config.warm_start,
            bic_tie_tol=config.bic_tie_tol,
            em_max_iter=config.em_max_iter,
            em_tol=config.em_tol,
            mvee_tol=config.mvee_tol,
            max_cluster_points=config.max_cluster_points,
        )

    def reset(self) -> None:
        """Forget the warm-start mixtures and the last result."""
        self._warm = {"frontier": None, "occupied": None}
        self._last = None
        self._ellipsoid_cache = EllipsoidCache()

    def _unchanged(self, sets: VoxelSets) -> ProxyResult | None:
        if self._last is None:
            return None
        old, result = self._last
        same = (
            old.resolution_m == sets.resolution_m
            and np.array_equal(old.frontier, sets.frontier)
            and np.array_equal(old.occupied, sets.occupied)
        )
        return result if same else None

    def _subsample(self, X: np.ndarray) -> np.ndarray:
        if X.shape[0] <= self.max_cluster_points:
            return X
        rng = np.random.default_rng(self.seed)
        keep = np.sort(rng.choice(X.shape[0], self.max_cluster_points, replace=False))
        return X[keep]

    def _cluster(self, kind: str, X: np.ndarray, k_range: tuple[int, int], reg: float) -> Mixture | None:
        if X.shape[0] == 0:
            self._warm[kind] = None
            return None
        mix = select_gmm(
            X,
            k_range[0],
            k_range[1],
            reg,
            seed=self.seed,
            warm=self._warm[kind] if self.warm_start else None,
            tie_tol=self.bic_tie_tol,
            max_iter=self.em_max_iter,
            tol=self.em_tol,
        )
        self._warm[kind] = mix
        return mix

    def _ellipsoids(
        self, XF: np.ndarray, lf: np.ndarray | None, XO: np.ndarray, lo: np.ndarray | None, voxel_m: float
    ) -> tuple[Ellipsoids, Ellipsoids]:
        """Both sets' clusters in ONE batched MVEE call (half the per-iteration overhead)."""
        offset = int(lf.max()) + 1 if lf is not None else 0  # occupied labels after the frontier ones
        parts = [(X, lab + shift) for X, lab, shift in ((XF, lf, 0), (XO, lo, offset)) if lab is not None]
        if not parts:
            return Ellipsoids.empty(), Ellipsoids.empty()
        points = np.concatenate([X for X, _ in parts])
        labels = np.concatenate([lab for _, lab in parts])
        both = cluster_ellipsoids(points, labels, voxel_m, self.mvee_tol, self._ellipsoid_cache)
        n_f = np.unique(lf).size if lf is not None else 0  # ellipsoids come in label order
        return both.take(slice(0, n_f)), both.take(slice(n_f, both.count))

    def fit(self, sets: VoxelSets) -> ProxyResult:
        """Ellipsoids (object frame) of the frontier and occupied sets."""
        reg = self.reg_covar_m2 if self.reg_covar_m2 is not None else sets.resolution_m**2 / 12.0
        t0 = time.perf_counter()
        cached = self._unchanged(sets)
        if cached is not None:
            return replace(cached, clustering_ms=1e3 * (time.perf_counter() - t0), ellipsoids_ms=0.0)
        XF, XO = sets.frontier, sets.occupied
        mf = self._cluster("frontier", self._subsample(XF), self.k_frontier, reg)
        mo = self._cluster("occupied", self._subsample(XO), self.k_occupied, reg)
        # every voxel (not only the sub-sample) goes to its most responsible cluster, so the
        # ellipsoids enclose the whole set
        lf = assign(mf, XF) if mf is not None else None
        lo = assign(mo, XO) if mo is not None else None
        t1 = time.perf_counter()
        ef, eo = self._ellipsoids(XF, lf, XO, lo, sets.resolution_m)
        t2 = time.perf_counter()
        result = ProxyResult(ef, eo, mf, mo, lf, lo, 1e3 * (t1 - t0), 1e3 * (t2 - t1))
        self._last = (VoxelSets(XF.copy(), XO.copy(), sets.resolution_m), result)
        return result
