"""Object-centric bounded voxel map: unknown / free / occupied labels, depth fusion, frontier.

The grid is a box in the object frame, aligned with the completeness lattice of ``mapping.metrics``
(voxel boundaries at integer multiples of ``resolution``, voxel key ``floor(p / resolution)``), so a
map voxel is exactly a completeness voxel. x and y span ``[-half_extent_xy, half_extent_xy]`` rounded
outwards to whole voxels; z spans ``[z_min, z_max]`` rounded outwards likewise, but returns below
``z_min`` (the ground) never count as hits. ``origin`` is the minimum corner; voxel (i, j, k) spans
``origin + [i, i+1) * resolution`` etc. and its centre is ``origin + (i + 0.5) * resolution``.
Defaults: 54 x 54 x 44 voxels, origin (-0.81, -0.81, 0.0).

Evidence rule (clamped log-odds, as OctoMap): every voxel keeps a log-odds value and an "observed"
flag. A frame adds ``log_odds_hit`` to voxels containing a returned point and ``log_odds_miss`` to
voxels it sees through (``mapping.fusion.frame_evidence``), at most one step per voxel per frame (hits
win), clamped to ``[log_odds_min, log_odds_max]``. Label: UNKNOWN if never observed, else OCCUPIED if
log-odds > 0, else FREE. With the defaults (+0.85 / -0.4) a voxel hit once survives two frames that
see through it, so one noisy frame cannot erase a surface; a voxel hit by many frames needs many more.
Because each frame moves each voxel one step in one direction, fusing a frame into a fresh map twice
gives the same labels as fusing it once; on a map built from other views, re-fusing a frame can flip
only voxels whose accumulated evidence disagrees with that frame (that is what evidence is for).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum

import numpy as np

from mapping.carve import carve_into, carve_misses, carve_setup
from mapping.errors import InvalidInputError
from mapping.frontier import FRONTIER_RULES, FrontierRule, frontier_mask
from mapping.fusion import check_depth_f32, check_intrinsics, frame_hits, pool_size
from mapping.geometry import check_rigid

#: A grid larger than this is almost certainly a unit mistake (e.g. resolution in mm).
MAX_VOXELS = 50_000_000


class Label(IntEnum):
    """Voxel labels stored in ``VoxelMap.labels``."""

    UNKNOWN = 0
    FREE = 1
    OCCUPIED = 2


@dataclass(frozen=True)
class MapConfig:
    """Grid geometry (m), frontier rule, sensor range (m) and the log-odds evidence parameters."""

    resolution: float = 0.03
    half_extent_xy: float = 0.8
    z_min: float = 0.02
    z_max: float = 1.3
    frontier_rule: FrontierRule = "boundary"
    max_range_m: float = 2.5
    log_odds_hit: float = 0.85
    log_odds_miss: float = -0.4
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    #: A voxel is seen through only if its centre is this many voxels in front of the surface.
    surface_margin_vox: float = 0.5

    def __post_init__(self) -> None:
        finite = (self.resolution, self.half_extent_xy, self.z_min, self.z_max, self.max_range_m)
        if not all(math.isfinite(v) for v in finite):
            raise InvalidInputError("map geometry and max_range_m must be finite")
        if self.resolution <= 0.0:
            raise InvalidInputError(f"resolution must be positive, got {self.resolution}")
        if self.half_extent_xy <= 0.0 or self.z_max <= self.z_min:
            raise InvalidInputError("need half_extent_xy > 0 and z_max > z_min")
        if self.frontier_rule not in FRONTIER_RULES:
            raise InvalidInputError(
                f"unknown frontier rule {self.frontier_rule!r} (known: {', '.join(FRONTIER_RULES)})"
            )
        if self.max_range_m <= 0.0:
            raise InvalidInputError(f"max_range_m must be positive, got {self.max_range_m}")
        if not (self.log_odds_min < 0.0 < self.log_odds_max):
            raise InvalidInputError("need log_odds_min < 0 < log_odds_max")
        if not (0.0 < self.log_odds_hit <= self.log_odds_max and self.log_odds_min <= self.log_odds_miss < 0):
            raise InvalidInputError(
                "need 0 < log_odds_hit <= log_odds_max and log_odds_min <= log_odds_miss < 0"
            )
        if not (math.isfinite(self.surface_margin_vox) and self.surface_margin_vox >= 0.0):
            raise InvalidInputError("surface_margin_vox must be finite and >= 0")
        if math.prod(self.shape) > MAX_VOXELS:
            raise InvalidInputError(f"grid {self.shape} exceeds {MAX_VOXELS} voxels (check the units)")

    @property
    def origin_key(self) -> tuple[int, int, int]:
        """Lattice key ``floor(origin / resolution)`` of the grid's minimum corner."""
        return self._lattice()[0]

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels per axis (nx, ny, nz)."""
        return self._lattice()[1]

    def _lattice(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        # Round outwards to whole voxels; the tolerance keeps exact multiples from growing a layer.
        r = self.resolution
        lo_xy = math.floor(-self.half_extent_xy / r + 1e-9)
        n_xy = max(1, math.ceil(self.half_extent_xy / r - 1e-9) - lo_xy)
        lo_z = math.floor(self.z_min / r + 1e-9)
        n_z = max(1, math.ceil(self.z_max / r - 1e-9) - lo_z)
        return (lo_xy, lo_xy, lo_z), (n_xy, n_xy, n_z)


@dataclass(frozen=True)
class IntegrateStats:
    """What one ``VoxelMap.integrate`` call changed."""

    newly_occupied: int
    newly_free: int
    points_used: int
    points_total: int
    voxels_hit: int
    voxels_seen_through: int


class VoxelMap:
    """Bounded object-centric voxel grid fused from depth frames (see the module docstring)."""

    def __init__(
        self,
        resolution: float = 0.03,
        half_extent_xy: float = 0.8,
        z_min: float = 0.02,
        z_max: float = 1.3,
        *,
        frontier_rule: FrontierRule = "boundary",
        max_range_m: float = 2.5,
        log_odds_hit: float = 0.85,
        log_odds_miss: float = -0.4,
        log_odds_min: float = -2.0,
        log_odds_max: float = 3.5,
        surface_margin_vox: float = 0.5,
    ) -> None:
        cfg = MapConfig(
            resolution=resolution,
            half_extent_xy=half_extent_xy,
            z_min=z_min,
            z_max=z_max,
            frontier_rule=frontier_rule,
            max_range_m=max_range_m,
            log_odds_hit=log_odds_hit,
            log_odds_miss=log_odds_miss,
            log_odds_min=log_odds_min,
            log_odds_max=log_odds_max,
            surface_margin_vox=surface_margin_vox,
        )
        self._setup(cfg)

    @classmethod
    def from_config(cls, cfg: MapConfig) -> VoxelMap:
        """A fresh map with the settings of ``cfg``."""
        if not isinstance(cfg, MapConfig):
            raise InvalidInputError(f"expected a MapConfig, got {type(cfg).__name__}")
        m = cls.__new__(cls)
        m._setup(cfg)
        return m

    def _setup(self, cfg: MapConfig) -> None:
        self.config = cfg
        self.resolution = float(cfg.resolution)
        self.shape: tuple[int, int, int] = cfg.shape
        self._origin_key = np.array(cfg.origin_key, dtype=np.int64)
        self.origin = self._origin_key * self.resolution
        self.origin.flags.writeable = False
        axes = [
            (k + np.arange(n) + 0.5) * self.resolution
            for k, n in zip(cfg.origin_key, self.shape, strict=True)
        ]
        grid = np.meshgrid(*axes, indexing="ij")
        # Flat C-order centres, for centers() and frontier().
        self._centers_flat = np.column_stack([g.ravel() for g in grid])
        self.reset()

    def reset(self) -> None:
        """Forget everything: all voxels back to UNKNOWN."""
        n = math.prod(self.shape)
        self._log_odds = np.zeros(n, dtype=np.float32)
        self._observed = np.zeros(n, dtype=bool)
        self._labels = np.zeros(n, dtype=np.uint8)
        self.n_frames = 0

    def copy(self) -> VoxelMap:
        """An independent copy (same config and evidence)."""
        return self._copy_with(self.config)

    def with_frontier_rule(self, rule: FrontierRule) -> VoxelMap:
        """A copy of this map (same evidence) whose ``frontier()`` uses ``rule``."""
        return self._copy_with(replace(self.config, frontier_rule=rule))

    def _copy_with(self, cfg: MapConfig) -> VoxelMap:
        m = VoxelMap.from_config(cfg)
        m._log_odds = self._log_odds.copy()
        m._observed = self._observed.copy()
        m._labels = self._labels.copy()
        m.n_frames = self.n_frames
        return m

    # ------------------------------------------------------------------ fusion
    def integrate(
        self, depth: np.ndarray, K: np.ndarray, T_obj_cam: np.ndarray, *, pool: int | None = None
    ) -> IntegrateStats:
        """Fuse one depth frame (H, W) z-depth in m, intrinsics K (3, 3), optical pose T_obj_cam (4, 4).

        Depth is a float array (fused as float32); 0, NaN and inf mean no return (free space up to
        ``max_range_m``), and returns beyond ``max_range_m`` only carve. Bad input raises
        ``InvalidInputError`` before anything changes. ``pool``: pixel block of the fusion rule
        (``mapping.fusion.frame_evidence``); None picks it from the voxel footprint, 1 is exact.
        """
        # float32, as on the wire (bridge codec): an in-process caller with float64 depth and a remote
        # one with the decoded float32 frame fuse bit-identical maps.
        depth = check_depth_f32(depth)
        K = check_intrinsics(K)
        T_obj_cam = check_rigid(T_obj_cam, "T_obj_cam")
        cfg = self.config
        b = pool_size(K, self.resolution, cfg.max_range_m) if pool is None else int(pool)
        key, res = self._origin_key, self.resolution
        surface = np.empty(depth.shape, dtype=np.float32) if b == 1 else None  # filled by frame_hits
        hit_mask, n_used, n_total = frame_hits(
            depth, K, T_obj_cam, key, res, self.shape, cfg.z_min, cfg.max_range_m, b, surface
        )
        margin = cfg.surface_margin_vox * res
        setup = carve_setup(depth, K, T_obj_cam, key, res, self.shape, cfg.max_range_m, b, margin, surface)
        hit = np.flatnonzero(hit_mask)
        # hits and misses are disjoint: the hits first, then the misses in the carve pass itself
        new_occ, new_free = self._apply(hit, cfg.log_odds_hit)
        carved = carve_into(
            setup, hit_mask, self._log_odds, self._observed, self._labels, cfg.log_odds_miss, cfg.log_odds_min
        )
        if carved is None:  # numpy fallback: the seen-through indices, then the same update
            miss = carve_misses(setup, hit_mask)
            occ, free = self._apply(miss, cfg.log_odds_miss)
            carved = (len(miss), free, occ)
        self.n_frames += 1
        return IntegrateStats(
            newly_occupied=new_occ + carved[2],
            newly_free=new_free + carved[1],
            points_used=n_used,
            points_total=n_total,
            voxels_hit=len(hit),
            voxels_seen_through=carved[0],
        )

    def _apply(self, index: np.ndarray, step: float) -> tuple[int, int]:
        """One clamped log-odds ``step`` on the flat voxels ``index``; (newly occupied, newly free)."""
        cfg = self.config
        before = self._labels[index]
        lo = self._log_odds
        if step > 0:
            lo[index] = np.minimum(lo[index] + np.float32(step), np.float32(cfg.log_odds_max))
        else:
            lo[index] = np.maximum(lo[index] + np.float32(step), np.float32(cfg.log_odds_min))
        self._observed[index] = True
        after = np.where(lo[index] > 0.0, np.uint8(Label.OCCUPIED), np.uint8(Label.FREE))
        self._labels[index] = after
        changed = before != after
        return (
            int(np.count_nonzero(changed & (after == Label.OCCUPIED))),
            int(np.count_nonzero(changed & (after == Label.FREE))),
        )

    # ------------------------------------------------------------------ queries
    @property
    def labels(self) -> np.ndarray:
        """Read-only (nx, ny, nz) uint8 grid of ``Label`` values (a live view: ``.copy()`` to keep it)."""
        view = self._labels.reshape(self.shape).view()
        view.flags.writeable = False
        return view

    @property
    def log_odds(self) -> np.ndarray:
        """Read-only (nx, ny, nz) float32 evidence grid (0 where never observed)."""
        view = self._log_odds.reshape(self.shape).view()
        view.flags.writeable = False
        return view

    def index_to_center(self, indices: np.ndarray) -> np.ndarray:
        """Voxel centres (M, 3) in the object frame of integer indices (M, 3)."""
        return (self._origin_key + np.asarray(indices, dtype=float) + 0.5) * self.resolution

    def centers(self, label: Label | int) -> np.ndarray:
        """Centres (M, 3) in the object frame of the voxels labelled ``label``, C order of (i, j, k)."""
        if int(label) not in {int(v) for v in Label}:
            raise InvalidInputError(f"unknown label {label!r}")
        return self._centers_flat[self._labels == int(label)].copy()

    def frontier_mask(self) -> np.ndarray:
        """Boolean (nx, ny, nz) frontier mask under the configured rule."""
        return frontier_mask(self.labels, self.config.frontier_rule)

    def frontier(self) -> np.ndarray:
        """Frontier voxel centres (M, 3) in the object frame, C order of (i, j, k)."""
        return self._centers_flat[self.frontier_mask().ravel()].copy()

    def point_to_index(self, points: np.ndarray) -> np.ndarray:
        """Integer voxel indices (M, 3) of object-frame points (M, 3); NOT clipped to the grid.

        Use ``in_bounds`` before indexing ``labels`` (a negative index would silently wrap around).
        """
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
            raise InvalidInputError(f"points must be a finite (M, 3) array, got shape {p.shape}")
        return np.floor(p / self.resolution).astype(np.int64) - self._origin_key

    def in_bounds(self, indices: np.ndarray) -> np.ndarray:
        """(M,) bool: which integer indices (M, 3) lie inside the grid."""
        idx = np.asarray(indices)
        return np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=-1)

    def label_at(self, points: np.ndarray) -> np.ndarray:
        """(M,) uint8 labels of object-frame points (M, 3); UNKNOWN outside the grid."""
        idx = self.point_to_index(points)
        ok = self.in_bounds(idx)
        out = np.zeros(len(idx), dtype=np.uint8)
        out[ok] = self.labels[tuple(idx[ok].T)]
        return out

    def count(self, label: Label | int) -> int:
        """Number of voxels labelled ``label``."""
        return int(np.count_nonzero(self._labels == int(label)))

    def __repr__(self) -> str:
        return (
            f"VoxelMap(shape={self.shape}, resolution={self.resolution}, frames={self.n_frames}, "
            f"occupied={self.count(Label.OCCUPIED)}, free={self.count(Label.FREE)})"
        )
