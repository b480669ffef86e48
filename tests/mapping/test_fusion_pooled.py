"""The pooled fusion path (camera resolution above the voxel footprint): same oracle as the exact path,
labels within a fraction of a percent of it, and its pooling helpers against naive references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mapping_render import box_mesh, look_at, render_depth, ring_pose

import mapping.carve as carve
from mapping import Camera, InvalidInputError, Label, VoxelMap
from mapping.fusion import check_depth, check_depth_f32, pool_size

HALF_DIAGONAL = 0.03 * np.sqrt(3.0) / 2.0


def scaled_camera(width: int, height: int) -> Camera:
    """The default camera's field of view at another resolution (TinyRenderer principal point)."""
    s = width / 320
    return Camera(width=width, height=height, fx=277.19 * s, fy=277.19 * s, cx=width / 2, cy=height / 2 - 1)


CAM_VGA, CAM_720 = scaled_camera(640, 480), scaled_camera(1280, 720)


def test_pool_size_follows_the_voxel_footprint() -> None:
    assert pool_size(Camera().K, 0.03, 2.5) == 1  # the paper presets' resolution stays exact
    assert pool_size(CAM_VGA.K, 0.03, 2.5) == 2
    assert pool_size(CAM_720.K, 0.03, 2.5) == 4
    assert pool_size(CAM_720.K, 0.06, 2.5) == 8  # coarser voxels, larger blocks
    assert pool_size(CAM_720.K, 0.03, 10.0) == 1  # far range: a voxel spans few pixels


def signed_distance(p: np.ndarray, size: np.ndarray, center: np.ndarray) -> np.ndarray:
    q = np.abs(p - center) - size / 2.0
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_random_box_at_720p_never_carved_and_hits_hug_the_surface(seed: int) -> None:
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.1, 0.6, 3)
    center = np.r_[rng.uniform(-0.2, 0.2, 2), size[2] / 2 + 0.02 + rng.uniform(0.0, 0.2)]
    mesh = box_mesh(tuple(size), tuple(center))
    m = VoxelMap()
    for _ in range(3):
        a, r, h = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.8, 2.2), rng.uniform(0.05, 1.2)
        T = look_at(np.r_[r * np.cos(a), r * np.sin(a), h], center + rng.uniform(-0.15, 0.15, 3))
        m.integrate(render_depth([mesh], T, CAM_720), CAM_720.K, T)
    assert np.all(signed_distance(m.centers(Label.FREE), size, center) > 0.0)
    occ = m.centers(Label.OCCUPIED)
    assert len(occ) > 0 and np.all(np.abs(signed_distance(occ, size, center)) <= HALF_DIAGONAL)


@pytest.mark.parametrize("cam", [CAM_VGA, CAM_720], ids=["640x480", "1280x720"])
def test_pooled_labels_match_the_exact_path(cam: Camera) -> None:
    """Eight ring views of a box: the pooled and the exact rule disagree on <= 0.5 % of observed voxels,
    and only where the pooled rule is the more cautious one (fewer hits, fewer carved voxels)."""
    mesh = box_mesh((0.4, 0.3, 0.5), (0.05, -0.02, 0.3))
    views = [(render_depth([mesh], T, cam), T) for T in (ring_pose(a) for a in np.arange(8) * np.pi / 4)]
    pooled = VoxelMap()
    for depth, T in views:
        pooled.integrate(depth, cam.K, T)
    exact = VoxelMap()
    for depth, T in views:
        exact.integrate(depth, cam.K, T, pool=1)
    a, b = exact.labels, pooled.labels
    observed = (a != Label.UNKNOWN) | (b != Label.UNKNOWN)
    differ = (a != b) & observed
    assert observed.sum() > 50_000
    assert differ.sum() <= 0.005 * observed.sum()
    # per frame the pooled rule carves a subset of what the exact one carves, and strictly less overall
    carved_exact = [VoxelMap().integrate(d, cam.K, T, pool=1).voxels_seen_through for d, T in views]
    carved_pooled = [VoxelMap().integrate(d, cam.K, T).voxels_seen_through for d, T in views]
    assert all(p <= e for p, e in zip(carved_pooled, carved_exact, strict=True))
    assert sum(carved_pooled) < sum(carved_exact)


def naive_block_min(depth: np.ndarray, max_range_m: float, b: int) -> np.ndarray:
    surface = np.where(np.isfinite(depth) & (depth > 0), np.minimum(depth, max_range_m), max_range_m)
    h, w = depth.shape
    padded = np.pad(surface, ((0, -h % b), (0, -w % b)), mode="edge")
    return padded.reshape(padded.shape[0] // b, b, padded.shape[1] // b, b).min(axis=(1, 3))


def random_depth(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    depth = rng.uniform(0.2, 3.5, (h, w)).astype(np.float32)
    specials = np.array([0.0, -0.0, np.nan, np.inf, -np.inf], dtype=np.float32)
    holes = rng.random((h, w)) < 0.3
    depth[holes] = rng.choice(specials, int(holes.sum()))
    depth[: h // 3, : w // 3] = 0.0  # whole blocks without a return
    return depth


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), b=st.integers(2, 6), h=st.integers(1, 40), w=st.integers(1, 40))
def test_block_min_equals_a_naive_pooling(seed: int, b: int, h: int, w: int) -> None:
    depth = random_depth(np.random.default_rng(seed), h, w)
    got = carve._block_min(depth, 2.5, b)
    np.testing.assert_array_equal(got, naive_block_min(depth, 2.5, b).astype(np.float32))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), b=st.integers(2, 6), h=st.integers(2, 40), w=st.integers(2, 40))
def test_pooled_surface_is_the_min_over_the_blocks_covering_the_3x3_neighbourhood(
    seed: int, b: int, h: int, w: int
) -> None:
    depth = random_depth(np.random.default_rng(seed), h, w)
    pv, pu = (g.ravel() for g in np.mgrid[0:h, 0:w])
    got = carve._pooled_surface_at(depth, 2.5, b, pu, pv)
    blocks = naive_block_min(depth, 2.5, b)
    for p, (u, v) in enumerate(zip(pu, pv, strict=True)):
        rows = slice(max(v - 1, 0) // b, min(v + 1, h - 1) // b + 1)
        cols = slice(max(u - 1, 0) // b, min(u + 1, w - 1) // b + 1)
        assert got[p] == np.float32(blocks[rows, cols].min())


@pytest.mark.parametrize(
    "depth",
    [
        np.array([[1.0, -np.inf], [np.nan, 0.0]]),
        np.array([[1.0, -0.5]]),
        np.array([[1.0, -1e-30]]),
        np.zeros((2, 2), dtype=np.int32),
        np.zeros((3,)),
        np.zeros((0, 4)),
    ],
    ids=["no-returns", "negative", "tiny-negative", "integer", "1-d", "empty"],
)
def test_check_depth_f32_accepts_and_refuses_what_check_depth_does(depth: np.ndarray) -> None:
    try:
        expected = check_depth(depth).astype(np.float32)
    except InvalidInputError as exc:
        with pytest.raises(InvalidInputError, match=str(exc).split("(")[0][:20]):
            check_depth_f32(depth)
    else:
        got = check_depth_f32(depth)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, expected)
