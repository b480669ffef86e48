"""Revealed voxels: completeness equals mapping.completeness of all raw points; first-reveal iterations."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping import completeness, voxelize
from sim.metrics import RevealedVoxels, voxel_centers


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_frames=st.integers(1, 5), res=st.sampled_from([0.02, 0.03, 0.05]))
def test_accumulated_voxels_score_like_all_raw_points(seed: int, n_frames: int, res: float) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.uniform(-0.4, 0.4, (800, 3))
    frames = [rng.uniform(-0.5, 0.5, (int(rng.integers(0, 400)), 3)) for _ in range(n_frames)]
    acc = RevealedVoxels(res)
    for k, pts in enumerate(frames):
        acc.add(pts, k)
        seen = np.concatenate(frames[: k + 1])
        expected = completeness(seen, gt, res) if len(seen) else 0.0
        assert acc.completeness(gt) == expected
        assert acc.completeness(voxel_centers(gt, res)) == expected
    # Each voxel carries the first iteration whose points fell in it.
    keys = np.floor(acc.centers() / res).astype(np.int64)
    for key, it in zip(keys[:50], acc.iterations()[:50], strict=False):
        first = min(
            k for k, pts in enumerate(frames) if len(pts) and (np.floor(pts / res) == key).all(1).any()
        )
        assert it == first
    assert len(acc) == len(voxelize(np.concatenate(frames), res)) if sum(map(len, frames)) else len(acc) == 0
