"""Bad input: a one-line InvalidInputError and an unchanged map."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_render import box_mesh, render_depth, ring_pose

from mapping import Camera, InvalidInputError, MapConfig, MappingError, VoxelMap, backproject

CAM = Camera()


@pytest.fixture(scope="module")
def frame() -> tuple[np.ndarray, np.ndarray]:
    T = ring_pose(0.7)
    return render_depth([box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.25))], T), T


def bad_K(kind: str) -> np.ndarray:
    K = CAM.K.copy()
    if kind == "lower":
        K[1, 0] = 3.0
    elif kind == "fx":
        K[0, 0] = -277.0
    elif kind == "fy":
        K[1, 1] = 0.0
    elif kind == "nan":
        K[0, 2] = np.nan
    elif kind == "scale":
        K[2, 2] = 2.0
    return K


def non_rigid(kind: str, T: np.ndarray) -> np.ndarray:
    T = T.copy()
    if kind == "scaled":
        T[:3, :3] *= 1.1
    elif kind == "mirror":
        T[:3, 0] *= -1.0
    elif kind == "last_row":
        T[3, 0] = 0.5
    elif kind == "shape":
        return T[:3]
    return T


@pytest.mark.parametrize(
    "case",
    ["depth_1d", "depth_3d", "depth_empty", "depth_negative", "depth_str", "depth_mm_uint16"]
    + [f"K_{k}" for k in ("lower", "fx", "fy", "nan", "scale", "shape")]
    + [f"T_{k}" for k in ("scaled", "mirror", "last_row", "shape")],
)
def test_integrate_rejects_bad_input_and_leaves_the_map_unchanged(
    case: str, frame: tuple[np.ndarray, np.ndarray]
) -> None:
    depth, T = frame
    K = CAM.K
    m = VoxelMap()
    m.integrate(depth, K, T)
    labels, evidence = m.labels.copy(), m.log_odds.copy()
    if case == "depth_1d":
        depth = depth.ravel()
    elif case == "depth_3d":
        depth = depth[..., None]
    elif case == "depth_empty":
        depth = np.zeros((0, 5))
    elif case == "depth_negative":
        depth = depth.copy()
        depth[10, 10] = -1.0
    elif case == "depth_mm_uint16":
        depth = np.where(np.isfinite(depth), depth * 1000.0, 0.0).astype(np.uint16)
    elif case == "depth_str":
        depth = np.full(depth.shape, "1.0")
    elif case == "K_shape":
        K = np.eye(4)
    elif case.startswith("K_"):
        K = bad_K(case[2:])
    else:
        T = non_rigid(case[2:], T)
    with pytest.raises(InvalidInputError) as info:
        m.integrate(depth, K, T)
    assert "\n" not in str(info.value) and len(str(info.value)) > 10
    assert isinstance(info.value, MappingError)
    assert np.array_equal(m.labels, labels) and np.array_equal(m.log_odds, evidence)
    assert m.n_frames == 1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"resolution": 0.0},
        {"resolution": -0.03},
        {"resolution": float("nan")},
        {"half_extent_xy": 0.0},
        {"z_min": 1.0, "z_max": 0.5},
        {"frontier_rule": "nearest"},
        {"max_range_m": 0.0},
        {"log_odds_hit": -0.1},
        {"log_odds_miss": 0.2},
        {"log_odds_min": 0.5},
        {"surface_margin_vox": -1.0},
        {"resolution": 0.0001},  # 10^11 voxels: a unit mistake
    ],
)
def test_bad_map_settings_raise(kwargs: dict[str, float | str]) -> None:
    with pytest.raises(InvalidInputError):
        VoxelMap(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError):
        MapConfig(**kwargs)  # type: ignore[arg-type]


def test_from_config_and_defaults() -> None:
    m = VoxelMap.from_config(MapConfig(resolution=0.05, frontier_rule="free_occupied"))
    assert m.resolution == 0.05 and m.config.frontier_rule == "free_occupied"
    d = VoxelMap()
    assert d.shape == (54, 54, 44) and d.labels.shape == d.shape and d.labels.dtype == np.uint8
    np.testing.assert_allclose(d.origin, [-0.81, -0.81, 0.0])
    assert MapConfig(half_extent_xy=0.75, z_min=0.06, z_max=0.3).shape == (50, 50, 8)
    assert not d.labels.flags.writeable
    with pytest.raises(InvalidInputError):
        VoxelMap.from_config({"resolution": 0.03})  # type: ignore[arg-type]


def test_queries_reject_bad_input() -> None:
    m = VoxelMap()
    with pytest.raises(InvalidInputError):
        m.point_to_index(np.zeros((3, 2)))
    with pytest.raises(InvalidInputError):
        m.point_to_index(np.array([[np.inf, 0.0, 0.0]]))
    with pytest.raises(InvalidInputError):
        m.centers(7)
    with pytest.raises(InvalidInputError):
        backproject(np.ones((4, 4)), np.eye(2))


def test_point_to_index_and_label_at_round_trip() -> None:
    m = VoxelMap()
    rng = np.random.default_rng(0)
    idx = np.column_stack([rng.integers(0, n, 200) for n in m.shape])
    np.testing.assert_array_equal(m.point_to_index(m.index_to_center(idx)), idx)
    outside = np.array([[5.0, 0.0, 0.5], [0.0, 0.0, -1.0]])
    assert not m.in_bounds(m.point_to_index(outside)).any()
    assert np.all(m.label_at(outside) == 0)


def test_float32_and_millimetre_rounded_depth_fuse_like_float64(frame: tuple[np.ndarray, np.ndarray]) -> None:
    depth, T = frame
    m64, m32 = VoxelMap(), VoxelMap()
    m64.integrate(depth, CAM.K, T)
    m32.integrate(depth.astype(np.float32), CAM.K, T)
    assert np.array_equal(m64.labels, m32.labels)  # depth is fused as float32 either way
    assert np.array_equal(m64.log_odds, m32.log_odds)
    millimetres = np.where(np.isfinite(depth), np.round(depth * 1000.0), 0).astype(np.uint16)
    m_int = VoxelMap()
    stats = m_int.integrate(millimetres / 1000.0, CAM.K, T)
    assert stats.points_total == np.count_nonzero(np.isfinite(depth))
