"""PLY export of point clouds and voxel maps (open3d, imported lazily so the core stays light)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mapping.errors import InvalidInputError, MappingError

if TYPE_CHECKING:
    from mapping.voxel_map import VoxelMap

#: Viridis sampled at 9 evenly spaced points (perceptually uniform, colour-blind safe); interpolated.
_VIRIDIS = np.array(
    [
        [0.267004, 0.004874, 0.329415],
        [0.277018, 0.180347, 0.500115],
        [0.229739, 0.322361, 0.545706],
        [0.172719, 0.448791, 0.557885],
        [0.127568, 0.566949, 0.550556],
        [0.157851, 0.683765, 0.501686],
        [0.369214, 0.788888, 0.382914],
        [0.678489, 0.863742, 0.189503],
        [0.993248, 0.906157, 0.143936],
    ]
)

#: Colours of ``write_map_ply``: occupied voxels grey-blue, frontier voxels orange.
OCCUPIED_RGB = (0.35, 0.45, 0.65)
FRONTIER_RGB = (1.0, 0.55, 0.0)


def colors_by_iteration(iteration_index: np.ndarray, n_iterations: int) -> np.ndarray:
    """RGB in [0, 1] (M, 3) for per-point iteration indices (M,) in ``0 .. n_iterations-1`` (viridis)."""
    idx = np.asarray(iteration_index)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise InvalidInputError(f"iteration_index must be a 1-D integer array, got {idx.dtype} {idx.shape}")
    if int(n_iterations) < 1:
        raise InvalidInputError(f"n_iterations must be >= 1, got {n_iterations}")
    if len(idx) and (idx.min() < 0 or idx.max() >= n_iterations):
        raise InvalidInputError(f"iteration_index must lie in [0, {n_iterations - 1}]")
    s = idx / max(int(n_iterations) - 1, 1) * (len(_VIRIDIS) - 1)
    lo = np.clip(np.floor(s).astype(np.int64), 0, len(_VIRIDIS) - 2)
    w = (s - lo)[:, None]
    return (1.0 - w) * _VIRIDIS[lo] + w * _VIRIDIS[lo + 1]


def _check_cloud(points: np.ndarray, colors: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise InvalidInputError(f"points must be a finite (M, 3) array, got shape {p.shape}")
    if colors is None:
        return p, None
    c = np.asarray(colors, dtype=float)
    if c.shape != p.shape or not np.all((c >= 0.0) & (c <= 1.0)):
        raise InvalidInputError(f"colors must be (M, 3) in [0, 1] matching points, got shape {c.shape}")
    return p, c


def write_points_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Write points (M, 3) with optional RGB colours (M, 3) in [0, 1] to a binary PLY; returns the path."""
    import open3d as o3d  # lazy: heavy import, only needed for export

    p, c = _check_cloud(points, colors)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    if c is not None:
        pcd.colors = o3d.utility.Vector3dVector(c)
    if not o3d.io.write_point_cloud(out, pcd, write_ascii=False):
        raise MappingError(f"open3d could not write {out}")
    return out


def read_points_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (M, 3) and colours (M, 3) or None from a PLY file."""
    import open3d as o3d

    p = Path(path)
    if not p.is_file():
        raise InvalidInputError(f"{p}: no such PLY file")
    pcd = o3d.io.read_point_cloud(p)
    pts = np.asarray(pcd.points, dtype=float)
    cols = np.asarray(pcd.colors, dtype=float) if pcd.has_colors() else None
    return pts, cols


def write_map_ply(path: str | Path, voxel_map: VoxelMap) -> Path:
    """Write the occupied and frontier voxel centres of ``voxel_map``, coloured by label, to a PLY."""
    from mapping.voxel_map import Label

    occ = voxel_map.centers(Label.OCCUPIED)
    fr = voxel_map.frontier()
    points = np.vstack((occ, fr))
    colors = np.vstack((np.tile(OCCUPIED_RGB, (len(occ), 1)), np.tile(FRONTIER_RGB, (len(fr), 1))))
    return write_points_ply(path, points, colors)
