"""The ellipsoid proxy of the voxel map (paper Sec. "Efficient voxel map proxy"): frontier and occupied
voxel centres are clustered separately with BIC-selected Gaussian mixtures, and each cluster becomes
one minimum-volume enclosing ellipsoid.

``EllipsoidProxy`` keeps the previous mixtures as warm starts (the map changes little between planning
steps); ``reset()`` forgets them. Given the same sequence of maps it returns the same ellipsoids.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.clustering import Mixture, select_gmm
from planner.config import PlannerConfig
from planner.ellipsoids import Ellipsoids, cluster_ellipsoids
from planner.errors import InvalidInputError


@dataclass(frozen=True, eq=False)
class VoxelSets:
    """Voxel centres in the object frame: ``frontier`` (M_F, 3), ``occupied`` (M_O, 3); voxel size (m)."""

    frontier: np.ndarray
    occupied: np.ndarray
    resolution_m: float

    def __post_init__(self) -> None:
        for name in ("frontier", "occupied"):
            arr = (
                np.asarray(getattr(self, name), dtype=float).reshape(-1, 3)
                if np.size(getattr(self, name))
                else np.zeros((0, 3))
            )
            if not np.all(np.isfinite(arr)):
                raise InvalidInputError(f"{name} voxel centres must be finite")
            object.__setattr__(self, name, arr)
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise InvalidInputError(f"voxel resolution must be > 0, got {self.resolution_m!r}")

    @staticmethod
    def from_map(voxel_map: Any) -> VoxelSets:
        """Frontier and occupied centres of a ``mapping.VoxelMap`` (anything with the same three members)."""
        from mapping import Label  # the map type lives in mapping; imported here so planner stays light

        return VoxelSets(
            np.asarray(voxel_map.frontier(), dtype=float),
            np.asarray(voxel_map.centers(Label.OCCUPIED), dtype=float),
            float(voxel_map.resolution),
        )


@dataclass(frozen=True, eq=False)
class ProxyResult:
    """Ellipsoids of both sets, the chosen mixture sizes and the stage timings (ms)."""

    frontier: Ellipsoids
    occupied: Ellipsoids
    k_frontier: int
    k_occupied: int
    clustering_ms: float
    ellipsoids_ms: float


class EllipsoidProxy:
    """Clusters the two voxel sets and fits one MVEE per cluster, warm-started from the last call."""

    def __init__(self, config: PlannerConfig) -> None:
        self._cfg = config
        self._warm: dict[str, Mixture | None] = {"frontier": None, "occupied": None}

    def reset(self) -> None:
        """Forget the warm-start mixtures."""
        self._warm = {"frontier": None, "occupied": None}

    def _subsample(self, X: np.ndarray) -> np.ndarray:
        if X.shape[0] <= self._cfg.max_cluster_points:
            return X
        rng = np.random.default_rng(self._cfg.seed)
        keep = np.sort(rng.choice(X.shape[0], self._cfg.max_cluster_points, replace=False))
        return X[keep]

    def _cluster(self, kind: str, X: np.ndarray, k_min: int, k_max: int, reg: float) -> Mixture | None:
        if X.shape[0] == 0:
            self._warm[kind] = None
            return None
        cfg = self._cfg
        mix = select_gmm(
            X,
            k_min,
            k_max,
            reg,
            seed=cfg.seed,
            warm=self._warm[kind] if cfg.warm_start else None,
            tie_tol=cfg.bic_tie_tol,
            max_iter=cfg.em_max_iter,
            tol=cfg.em_tol,
        )
        self._warm[kind] = mix
        return mix

    def fit(self, sets: VoxelSets) -> ProxyResult:
        """Ellipsoids (object frame) of the frontier and occupied sets."""
        cfg = self._cfg
        reg = cfg.reg_covar_m2 if cfg.reg_covar_m2 is not None else sets.resolution_m**2 / 12.0
        t0 = time.perf_counter()
        XF, XO = self._subsample(sets.frontier), self._subsample(sets.occupied)
        mf = self._cluster("frontier", XF, cfg.k_min_frontier, cfg.k_max_frontier, reg)
        mo = self._cluster("occupied", XO, cfg.k_min_occupied, cfg.k_max_occupied, reg)
        t1 = time.perf_counter()
        ef = cluster_ellipsoids(XF, mf.labels, sets.resolution_m, cfg.mvee_tol) if mf else Ellipsoids.empty()
        eo = cluster_ellipsoids(XO, mo.labels, sets.resolution_m, cfg.mvee_tol) if mo else Ellipsoids.empty()
        t2 = time.perf_counter()
        return ProxyResult(ef, eo, mf.k if mf else 0, mo.k if mo else 0, 1e3 * (t1 - t0), 1e3 * (t2 - t1))
