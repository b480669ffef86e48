"""PLY export round trips through open3d; colours by iteration and by label."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mapping_render import box_mesh, render_depth, ring_pose

from mapping import (
    Camera,
    InvalidInputError,
    Label,
    VoxelMap,
    colors_by_iteration,
    read_points_ply,
    write_map_ply,
    write_points_ply,
)
from mapping.io import FRONTIER_RGB, OCCUPIED_RGB


def test_points_and_colours_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1.0, 1.0, size=(500, 3))
    cols = colors_by_iteration(rng.integers(0, 10, size=500), 10)
    path = write_points_ply(tmp_path / "sub" / "cloud.ply", pts, cols)
    back, back_cols = read_points_ply(path)
    np.testing.assert_allclose(back, pts, atol=1e-12)
    assert back_cols is not None
    np.testing.assert_allclose(back_cols, cols, atol=1.0 / 255.0)
    write_points_ply(tmp_path / "plain.ply", pts)
    assert read_points_ply(tmp_path / "plain.ply")[1] is None


def test_map_ply_holds_occupied_and_frontier_coloured_by_label(tmp_path: Path) -> None:
    m = VoxelMap()
    T = ring_pose(0.4)
    m.integrate(render_depth([box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.25))], T), Camera().K, T)
    pts, cols = read_points_ply(write_map_ply(tmp_path / "map.ply", m))
    assert cols is not None
    n_occ, n_fr = m.count(Label.OCCUPIED), len(m.frontier())
    assert len(pts) == n_occ + n_fr and n_occ > 0 and n_fr > 0
    is_occ = np.all(np.abs(cols - OCCUPIED_RGB) < 0.01, axis=1)
    is_fr = np.all(np.abs(cols - FRONTIER_RGB) < 0.01, axis=1)
    assert is_occ.sum() == n_occ and is_fr.sum() == n_fr
    np.testing.assert_allclose(pts[is_occ], m.centers(Label.OCCUPIED), atol=1e-12)


def test_colors_by_iteration_runs_dark_to_bright_through_the_table() -> None:
    c = colors_by_iteration(np.arange(10), 10)
    assert c.shape == (10, 3) and np.all((c >= 0) & (c <= 1))
    luminance = c @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(luminance) > 0)  # perceptual order: later iterations are brighter
    np.testing.assert_allclose(c[0], [0.267004, 0.004874, 0.329415])
    np.testing.assert_allclose(c[-1], [0.993248, 0.906157, 0.143936])
    assert colors_by_iteration(np.zeros(3, dtype=int), 1).shape == (3, 3)


@pytest.mark.parametrize(
    ("index", "n"),
    [
        (np.array([0, 10]), 10),
        (np.array([-1]), 3),
        (np.array([0.5]), 3),
        (np.zeros((2, 2), dtype=int), 3),
        (np.array([0]), 0),
    ],
)
def test_bad_iteration_colour_input_raises(index: np.ndarray, n: int) -> None:
    with pytest.raises(InvalidInputError):
        colors_by_iteration(index, n)


def test_bad_ply_input_raises(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError):
        write_points_ply(tmp_path / "x.ply", np.zeros((3, 2)))
    with pytest.raises(InvalidInputError):
        write_points_ply(tmp_path / "x.ply", np.zeros((3, 3)), np.full((3, 3), 2.0))
    with pytest.raises(InvalidInputError):
        read_points_ply(tmp_path / "missing.ply")
    assert not (tmp_path / "x.ply").exists()
