"""Depth fusion against real ray-cast renders (open3d) of a box and a sphere."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_render import box_mesh, look_at, render_depth, ring_pose, sphere_mesh

from mapping import Camera, Label, VoxelMap, completeness, depth_to_points, voxelize

CAM = Camera()
BOX_SIZE = np.array([0.4, 0.3, 0.5])
BOX_CENTER = np.array([0.05, -0.02, 0.3])
RES = 0.03
Views = list[tuple[np.ndarray, np.ndarray]]
History = tuple[VoxelMap, list[int]]


def box_signed_distance(p: np.ndarray) -> np.ndarray:
    """Signed distance (M,) of points (M, 3) to the test box surface (negative inside)."""
    q = np.abs(p - BOX_CENTER) - BOX_SIZE / 2.0
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@pytest.fixture(scope="module")
def box_views() -> Views:
    mesh = box_mesh(tuple(BOX_SIZE), tuple(BOX_CENTER))
    poses = [ring_pose(a) for a in np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)]
    return [(render_depth([mesh], T), T) for T in poses]


@pytest.fixture(scope="module")
def box_map_history(box_views: Views) -> History:
    """The map after all 8 views, and the frontier size after each view."""
    m = VoxelMap()
    sizes = []
    for depth, T in box_views:
        m.integrate(depth, CAM.K, T)
        sizes.append(len(m.frontier()))
    return m, sizes


def test_no_free_voxel_inside_the_box(box_map_history: History) -> None:
    m, _ = box_map_history
    free = m.centers(Label.FREE)
    assert len(free) > 10_000
    assert np.all(box_signed_distance(free) > 0.0)


def test_occupied_voxels_lie_within_one_voxel_of_the_surface(box_map_history: History) -> None:
    m, _ = box_map_history
    occ = m.centers(Label.OCCUPIED)
    assert len(occ) > 500
    assert np.all(np.abs(box_signed_distance(occ)) <= RES)


def test_every_visible_face_is_occupied(box_map_history: History) -> None:
    """All four side faces were seen: each has occupied voxels within half a voxel of it."""
    m, _ = box_map_history
    occ = m.centers(Label.OCCUPIED)
    for axis in (0, 1):
        for sign in (-1.0, 1.0):
            face = BOX_CENTER[axis] + sign * BOX_SIZE[axis] / 2.0
            assert np.count_nonzero(np.abs(occ[:, axis] - face) <= RES / 2.0) > 50


def test_deep_interior_stays_unknown(box_map_history: History) -> None:
    m, _ = box_map_history
    centers = m.index_to_center(np.argwhere(np.ones(m.shape, dtype=bool)))
    deep = box_signed_distance(centers) < -1.5 * RES
    assert np.count_nonzero(deep) > 100
    assert np.all(m.labels.ravel()[deep] == Label.UNKNOWN)


def test_frontier_is_unknown_next_to_observed_and_shrinks(box_map_history: History) -> None:
    m, sizes = box_map_history
    fr = m.frontier()
    assert len(fr) > 0
    idx = m.point_to_index(fr)
    assert np.all(m.labels[tuple(idx.T)] == Label.UNKNOWN)
    observed = m.labels != Label.UNKNOWN
    touches = np.zeros(len(idx), dtype=bool)
    for axis in range(3):
        for step in (-1, 1):
            nb = idx.copy()
            nb[:, axis] += step
            ok = m.in_bounds(nb)
            touches[ok] |= observed[tuple(nb[ok].T)]
    assert np.all(touches)
    # More views around the object: fewer frontier voxels after 1, 2, 4 and 8 views.
    assert sizes[0] > sizes[1] > sizes[3] > sizes[7] > 0


def test_fusing_the_same_frame_twice_changes_no_label(box_views: Views) -> None:
    depth, T = box_views[1]
    m = VoxelMap()
    m.integrate(depth, CAM.K, T)
    once = m.labels.copy()
    stats = m.integrate(depth, CAM.K, T)
    assert np.array_equal(m.labels, once)
    assert stats.newly_occupied == 0 and stats.newly_free == 0
    assert np.count_nonzero(once == Label.OCCUPIED) > 100


def test_refusing_a_frame_after_many_views_changes_no_label(
    box_map_history: History, box_views: Views
) -> None:
    m = box_map_history[0].copy()
    before = m.labels.copy()
    depth, T = box_views[-1]
    m.integrate(depth, CAM.K, T)
    assert np.array_equal(m.labels, before)


def test_one_contradicting_frame_does_not_erase_a_surface(box_views: Views) -> None:
    """A surface seen once survives a frame that sees through it (a no-return frame from the same pose)."""
    depth, T = box_views[0]
    m = VoxelMap()
    m.integrate(depth, CAM.K, T)
    occupied = m.labels == Label.OCCUPIED
    m.integrate(np.full_like(depth, np.inf), CAM.K, T)
    assert np.all(m.labels[occupied] == Label.OCCUPIED)
    for _ in range(2):
        m.integrate(np.full_like(depth, np.inf), CAM.K, T)
    assert np.count_nonzero(m.labels[occupied] == Label.OCCUPIED) < np.count_nonzero(occupied) // 2


def test_points_outside_the_map_box_are_ignored() -> None:
    inner = box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.25))
    outer = box_mesh((0.1, 0.3, 0.4), (-1.05, 0.5, 0.3))  # beyond the grid's x = -0.81 wall, in view
    T = look_at(np.array([1.2, 0.0, 0.3]), np.array([0.0, 0.0, 0.3]))
    both = render_depth([inner, outer], T)
    alone = render_depth([inner], T)
    assert np.count_nonzero(np.isfinite(both)) > np.count_nonzero(np.isfinite(alone)) + 500
    m_both, m_alone = VoxelMap(), VoxelMap()
    s_both = m_both.integrate(both, CAM.K, T)
    s_alone = m_alone.integrate(alone, CAM.K, T)
    assert s_both.points_total > s_both.points_used == s_alone.points_used
    assert np.array_equal(m_both.labels == Label.OCCUPIED, m_alone.labels == Label.OCCUPIED)
    assert np.all(m_both.centers(Label.OCCUPIED)[:, 0] > -0.2)


def test_a_frame_taken_from_inside_the_box_fuses() -> None:
    """Camera inside the map box (and one inside the object): no crash, nothing behind it is touched."""
    obj = box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.25))
    T = look_at(np.array([0.6, 0.1, 0.3]), np.array([0.0, 0.0, 0.25]))
    m = VoxelMap()
    stats = m.integrate(render_depth([obj], T), CAM.K, T)
    assert stats.newly_occupied > 50 and stats.newly_free > 100
    cam_frame = (m.centers(Label.FREE) - T[:3, 3]) @ T[:3, :3]
    assert np.all(cam_frame[:, 2] > 0.0)
    T_in = look_at(np.array([0.0, 0.0, 0.25]), np.array([1.0, 0.0, 0.25]))
    stats_in = m.integrate(render_depth([obj], T_in), CAM.K, T_in)
    assert stats_in.points_used > 0


@pytest.mark.parametrize("no_return", [0.0, np.nan, np.inf])
def test_no_return_pixels_carve_free_space_up_to_max_range(no_return: float) -> None:
    m = VoxelMap(max_range_m=1.5)
    j, k = 27, 16  # the grid row through voxel centres y = 0.015, z = 0.515
    eye = np.array([-1.49, *m.index_to_center(np.array([[0, j, k]]))[0, 1:]])
    T = look_at(eye, eye + np.array([1.0, 0.0, 0.0]))
    stats = m.integrate(np.full((CAM.height, CAM.width), no_return), CAM.K, T)
    assert stats.points_total == 0 and stats.newly_occupied == 0
    # Voxels on the optical axis: free up to 1.5 m minus the half-voxel margin, unknown beyond.
    dist = (
        m.index_to_center(
            np.column_stack((np.arange(m.shape[0]), np.full(m.shape[0], j), np.full(m.shape[0], k)))
        )[:, 0]
        - eye[0]
    )
    axis_labels = m.labels[:, j, k]
    assert np.count_nonzero(dist < 1.5 - RES / 2) > 10 and np.count_nonzero(dist > 1.5) > 10
    assert np.all(axis_labels[dist < 1.5 - RES / 2] == Label.FREE)
    assert np.all(axis_labels[dist > 1.5] == Label.UNKNOWN)
    assert m.count(Label.OCCUPIED) == 0


def test_returns_beyond_max_range_carve_but_never_occupy() -> None:
    m = VoxelMap(max_range_m=1.5)
    T = ring_pose(0.0)
    stats = m.integrate(np.full((CAM.height, CAM.width), 2.0), CAM.K, T)
    assert stats.points_total == 0 and m.count(Label.OCCUPIED) == 0 and m.count(Label.FREE) > 1000


def test_sphere_reconstruction_matches_its_surface() -> None:
    """Occupied voxels hug a sphere; they cover its visible ground-truth surface voxels."""
    radius, center = 0.25, np.array([0.0, 0.0, 0.4])
    mesh = sphere_mesh(radius, tuple(center))
    m = VoxelMap()
    gt = []
    for a in np.linspace(0.0, 2.0 * np.pi, 6, endpoint=False):
        T = ring_pose(a, target_z_m=0.4)
        depth = render_depth([mesh], T)
        m.integrate(depth, CAM.K, T)
        gt.append(depth_to_points(depth, CAM.K, T))
    gt_points = np.vstack(gt)
    assert np.all(np.abs(np.linalg.norm(gt_points - center, axis=1) - radius) < 2e-3)
    occ = m.centers(Label.OCCUPIED)
    assert np.all(np.abs(np.linalg.norm(occ - center, axis=1) - radius) <= RES * np.sqrt(3) / 2)
    free = m.centers(Label.FREE)
    assert np.all(np.linalg.norm(free - center, axis=1) > radius)
    # Almost every voxel holding a rendered surface point is occupied; the few that later grazing views
    # saw through only clip the surface (centre more than half a voxel outside the sphere).
    gt_idx = np.unique(m.point_to_index(gt_points), axis=0)
    hit = m.labels[tuple(gt_idx.T)] == Label.OCCUPIED
    assert np.count_nonzero(hit) >= 0.97 * len(gt_idx)
    lost = m.index_to_center(gt_idx[~hit])
    assert np.all(np.linalg.norm(lost - center, axis=1) - radius > RES / 2)
    assert completeness(occ, occ, RES) == 100.0


def test_map_voxels_are_completeness_voxels(box_views: Views, box_map_history: History) -> None:
    """The grid sits on the floor(p / res) lattice: re-binning occupied centres gives the map's own
    voxels, so completeness of the centres is exactly the share of ground-truth voxels occupied."""
    m, _ = box_map_history
    occ = m.centers(Label.OCCUPIED)
    keys = np.unique(m.point_to_index(occ) + np.array(m.config.origin_key), axis=0)
    np.testing.assert_array_equal(voxelize(occ, RES), keys)
    gt = np.vstack([depth_to_points(d, CAM.K, T) for d, T in box_views])
    gt_idx = np.unique(m.point_to_index(gt), axis=0)
    share = np.count_nonzero(m.labels[tuple(gt_idx.T)] == Label.OCCUPIED) / len(gt_idx)
    assert completeness(occ, gt, RES) == pytest.approx(100.0 * share)
    assert share > 0.97


def test_ground_returns_below_z_min_are_not_occupied() -> None:
    obj = box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.22))
    ground = box_mesh((4.0, 4.0, 0.01), (0.0, 0.0, -0.005))  # top face at z = 0
    T = look_at(np.array([1.2, 0.3, 0.8]), np.array([0.0, 0.0, 0.1]))  # looking down onto the ground
    depth = render_depth([obj, ground], T)
    m = VoxelMap()
    stats = m.integrate(depth, CAM.K, T)
    z = depth_to_points(depth, CAM.K, T, max_range_m=2.5)[:, 2]
    assert np.count_nonzero(z < 0.001) > 10_000 and np.all((z < 0.001) | (z >= 0.02))
    assert stats.points_total == len(z) and stats.points_used == np.count_nonzero(z >= 0.02)
    occ = m.centers(Label.OCCUPIED)
    assert len(occ) > 100
    assert np.all(
        np.abs(box_signed_distance_of(occ, np.array([0.3, 0.3, 0.4]), np.array([0.0, 0.0, 0.22]))) <= RES
    )


def box_signed_distance_of(p: np.ndarray, size: np.ndarray, center: np.ndarray) -> np.ndarray:
    q = np.abs(p - center) - size / 2.0
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
