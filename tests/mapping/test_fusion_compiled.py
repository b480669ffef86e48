"""The compiled free-space carve against the numpy one it replaces: the same seen-through voxels and
the same maps, bit for bit, on rendered frames at every resolution and pixel block."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_render import box_mesh, render_depth, ring_pose

import mapping.fusion_kernels as fusion_kernels
from mapping import Camera, VoxelMap
from mapping.fusion import check_depth_f32, frame_evidence

pytestmark = pytest.mark.skipif(fusion_kernels.get() is None, reason="numba not available")


def scaled_camera(width: int, height: int) -> Camera:
    s = width / 320
    return Camera(width=width, height=height, fx=277.19 * s, fy=277.19 * s, cx=width / 2, cy=height / 2 - 1)


def _frames(cam: Camera, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Ring views of a box at three distances, some with dropped pixels (no return) and one from inside
    the grid close to the box (centres behind the camera, strongly clipped)."""
    rng = np.random.default_rng(seed)
    mesh = box_mesh((0.4, 0.3, 0.5), (0.05, -0.02, 0.3))
    out = []
    for a, r in zip(rng.uniform(0, 2 * np.pi, 6), (0.5, 0.9, 1.7, 1.7, 2.3, 2.45), strict=True):
        T = ring_pose(a, radius_m=r)
        depth = check_depth_f32(render_depth([mesh], T, cam)).copy()
        depth[rng.random(depth.shape) < 0.05] = rng.choice([0.0, np.nan, np.inf])
        out.append((depth, T))
    return out


@pytest.mark.parametrize("size", [(320, 240), (640, 480), (1280, 720)])
@pytest.mark.parametrize("pool", [None, 1, 3])
def test_compiled_carve_equals_numpy(size: tuple[int, int], pool: int | None, monkeypatch) -> None:
    cam = scaled_camera(*size)
    m = VoxelMap()
    for depth, T in _frames(cam, seed=size[0] + (pool or 0)):
        args = (depth, cam.K, T, m._origin_key, m.resolution, m.shape, m.config.z_min, 2.5, 0.015, pool)
        compiled = frame_evidence(*args)
        with monkeypatch.context() as mp:
            mp.setattr(fusion_kernels, "get", lambda: None)
            reference = frame_evidence(*args)
        assert len(reference.miss) > 1000
        np.testing.assert_array_equal(compiled.miss, reference.miss)
        np.testing.assert_array_equal(compiled.hit, reference.hit)


@pytest.mark.parametrize("size", [(320, 240), (1280, 720)])
def test_maps_fused_with_and_without_the_kernel_are_identical(size: tuple[int, int], monkeypatch) -> None:
    cam = scaled_camera(*size)
    frames = _frames(cam, seed=7) * 2  # twice: voxels flip back and forth between the rules' steps
    fast, slow = VoxelMap(), VoxelMap()
    stats_fast = [fast.integrate(d, cam.K, T) for d, T in frames]
    monkeypatch.setattr(fusion_kernels, "get", lambda: None)
    stats_slow = [slow.integrate(d, cam.K, T) for d, T in frames]
    assert stats_fast == stats_slow
    np.testing.assert_array_equal(fast.log_odds, slow.log_odds)
    np.testing.assert_array_equal(fast.labels, slow.labels)
    assert fast.count(1) > 10_000 and fast.count(2) > 100
