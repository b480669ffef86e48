"""Ground truth: 24 views merged in the object frame, cached on disk (hit / miss / key changes)."""

from __future__ import annotations

import dataclasses

import numpy as np

from mapping.camera import Camera
from sim.ground_truth import cache_key, gt_view_poses, load_ground_truth
from sim.meshes import load_target


def test_views_face_the_object_at_the_stand_off() -> None:
    poses = gt_view_poses(24, 1.7)
    assert len(poses) == 24
    for x, y, yaw in poses:
        assert abs(np.hypot(x, y) - 1.7) < 1e-12
        np.testing.assert_allclose([np.cos(yaw), np.sin(yaw)], [-x / 1.7, -y / 1.7], atol=1e-12)


def test_ground_truth_cache_miss_then_hit(tmp_path) -> None:
    target = load_target("bunny", 0.9)
    camera = Camera()
    first, hit1 = load_ground_truth(target, camera, cache_dir=tmp_path)
    second, hit2 = load_ground_truth(target, camera, cache_dir=tmp_path)
    assert (hit1, hit2) == (False, True)
    np.testing.assert_array_equal(first, second)
    assert len(list(tmp_path.glob("gt-*.npz"))) == 1
    # Points surround the object (all 24 sides seen) and lie within its bounding box.
    lo, hi = target.vertices.min(axis=0) - 1e-3, target.vertices.max(axis=0) + 1e-3
    assert np.all((first >= lo) & (first <= hi))
    angles = np.arctan2(first[:, 1], first[:, 0])
    assert len(np.unique(np.floor((angles.astype(float) + np.pi) / (np.pi / 6)) % 12)) == 12
    # Another scale or camera is another cache entry.
    other = load_target("bunny", 0.6)
    assert cache_key(other, camera, 24, 1.7) != cache_key(target, camera, 24, 1.7)
    assert cache_key(target, dataclasses.replace(camera, fx=300.0), 24, 1.7) != cache_key(
        target, camera, 24, 1.7
    )
    _, hit3 = load_ground_truth(other, camera, cache_dir=tmp_path)
    assert not hit3 and len(list(tmp_path.glob("gt-*.npz"))) == 2
